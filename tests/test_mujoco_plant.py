"""The MuJoCo JetRacer plant (sim/robots/jetracer/plant.py, sim/models/jetracer.xml)."""

from __future__ import annotations

import dataclasses
import math
import re

import mujoco
import numpy as np
import pytest
from conftest import drive, mujoco_plant, wavy_inputs

from ilc.errors import JetracerError
from sim.robots.channels import SIGNALS
from sim.robots.jetracer.plant import (
    DEFAULT_MODEL_PATH,
    MUJOCO_CHANNELS,
    WHEELS,
    FrictionPatch,
    MujocoPlant,
)
from sim.robots.params import PlantParams
from sim.robots.plant import Plant, StepResult
from sim.robots.vehicle import G, VehicleParams, ackermann_angles

VEH = VehicleParams()


@pytest.fixture(scope="module")
def plant() -> MujocoPlant:
    return mujoco_plant(VEH)


def tyre_contact_friction(plant: MujocoPlant) -> dict[str, float]:
    """Sliding mu of each tyre's floor contact in d.contact, looked up by geom name."""
    m, d = plant.model, plant.data
    ids = {m.geom(f"tyre_{w}").id: w for w in WHEELS}
    out = {}
    for i in range(d.ncon):
        c = d.contact[i]
        for g in c.geom:
            if g in ids:
                out[ids[g]] = float(c.friction[0])
    return out


# -- the model ---------------------------------------------------------------------------


def test_model_geometry_is_the_vehicle(plant):
    # sim/models/jetracer.xml header: L = 0.15 m (paper), track 0.16 m (vehicle.py),
    # r = 0.033 m, 1.2 kg, CoG 0.06 m ahead of the rear axle and 0.063 m above ground.
    # Exact to rounding (1e-12): numbers typed into the file, read back by name.
    assert plant.wheelbase == pytest.approx(VEH.wheelbase, abs=1e-12)
    assert plant.track == pytest.approx(VEH.track, abs=1e-12)
    assert plant.wheel_radius == pytest.approx(0.033, abs=1e-12)
    assert plant.cog_distance == pytest.approx(0.06, abs=1e-12)
    m = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL_PATH))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    chassis = m.body("chassis").id
    assert m.body_subtreemass[chassis] == pytest.approx(1.2, abs=1e-12)
    np.testing.assert_allclose(d.subtree_com[chassis], d.site_xpos[m.site("cog").id], atol=1e-12)
    # docs/theory.md §9's solver settings
    assert m.opt.timestep == 0.002
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert m.opt.impratio == 10
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    for w in WHEELS:
        assert m.geom(f"tyre_{w}").type[0] == mujoco.mjtGeom.mjGEOM_SPHERE


def test_conformance(plant):
    # sim/robots/plant.py: the Protocol, the first sample at pose0 with zero `applied`, and the
    # same extras names and shapes on every step (Gymnasium env_checker style).
    assert isinstance(plant, Plant)
    assert plant.name == "mujoco"
    assert plant.control_period == pytest.approx(0.06, abs=1e-15) and plant.nstep == 30
    pose0 = np.array([1.0, -2.0, 7.0])  # theta beyond 2 pi stays as given (unwrapped)
    res = drive(plant, wavy_inputs(10), pose0)
    first = res[0]
    np.testing.assert_allclose(first.pose, pose0, atol=1e-12)
    np.testing.assert_array_equal(first.applied, [0.0, 0.0])
    for r in res:
        assert r.failed is None
        # every step reports exactly the channels the plant declares, in their registered
        # shapes (sim/robots/channels.py)
        assert tuple(r.extras) == plant.channels == MUJOCO_CHANNELS
        for name in plant.channels:
            value = np.asarray(r.extras[name])
            assert value.shape == SIGNALS[name].shape, name
            assert np.all(np.isfinite(value)), name
        assert r.pose.shape == (3,) and r.applied.shape == (2,)


def test_rest_on_the_tyres(plant):
    # Settled at rest: the four normal forces carry m g, split 60/40 rear/front by the CoG
    # 0.06 m ahead of the rear axle (0.06 / 0.15). 0.2 percent: the settle leaves the
    # chassis moving vertically by ~1e-5 m/s, the soft contacts still slightly off static.
    res = plant.reset(np.zeros(3), 1)
    f = res.extras["normal_force"]
    weight = 1.2 * G
    assert f.sum() == pytest.approx(weight, rel=2e-3)
    assert f[2] + f[3] == pytest.approx(0.6 * weight, rel=2e-3)
    assert f[0] == pytest.approx(f[1], rel=1e-9)  # left-right symmetric
    z = plant.data.qpos[2]
    assert 0.0 < plant.wheel_radius - z < 1e-3  # sinks < 1 mm into the floor


def test_normal_force_is_the_contact_force(plant):
    # The extras come from the model's contact sensors; check them against the contact
    # list looked up by the tyre geoms' ids (mj_contactForce, normal component first).
    res = drive(plant, wavy_inputs(25))[-1]
    m, d = plant.model, plant.data
    ids = [m.geom(f"tyre_{w}").id for w in WHEELS]
    ref = np.zeros(4)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        g1, g2 = d.contact[i].geom
        for k, g in enumerate(ids):
            if g in (g1, g2):
                mujoco.mj_contactForce(m, d, i, f6)
                ref[k] += f6[0]
    np.testing.assert_allclose(res.extras["normal_force"], ref, rtol=1e-12)
    assert np.all(ref > 0)


def test_servo_tracks_the_ackermann_angles(plant):
    # Knuckle servos (model: ~13 Hz small-signal, 8.75 rad/s slew): two control periods
    # (120 ms) after a steering step the wheel angles are within 1 percent of the eq. 21
    # targets, and inner > outer.
    v, delta = 0.5, 0.3
    w = v * math.tan(delta) / VEH.wheelbase
    res = drive(plant, [[v, w]] * 2)[-1]
    left, right = ackermann_angles(delta, VEH.wheelbase, VEH.track)
    assert res.extras["delta_cmd_left"] == pytest.approx(left, abs=1e-15)
    assert res.extras["delta_cmd_right"] == pytest.approx(right, abs=1e-15)
    assert res.extras["delta_left"] == pytest.approx(left, rel=1e-2)
    assert res.extras["delta_right"] == pytest.approx(right, rel=1e-2)
    assert res.extras["delta_left"] > res.extras["delta_right"]
    assert res.extras["delta"] == pytest.approx(delta, abs=1e-12)
    # the no-slip bicycle's CoG sideslip atan(l_r tan(delta) / L), l_r = 0.06 m (header)
    beta_kin = math.atan(0.06 * math.tan(delta) / VEH.wheelbase)
    assert res.extras["sideslip_kinematic"] == pytest.approx(beta_kin, abs=1e-12)


def test_straight_line_rolls_without_slip(plant):
    # 3 s straight at 1 m/s: the wheels spin at about v / r (1.5 percent: the back-EMF motors
    # droop ~1 percent under rolling drag), slip angles and sideslip vanish by symmetry.
    res = drive(plant, [[1.0, 0.0]] * 50)[-1]
    np.testing.assert_allclose(res.extras["wheel_speed"], 1.0 / 0.033, rtol=1.5e-2)
    np.testing.assert_allclose(res.extras["slip_angle"], 0.0, atol=1e-9)
    assert abs(res.extras["sideslip"]) < 1e-9
    assert np.all(np.abs(res.extras["slip_ratio"]) < 1e-2)
    assert abs(res.pose[1]) < 1e-9 and abs(res.pose[2]) < 1e-9


def test_theta_is_unwrapped(plant):
    # A tight circle (v = 1 m/s, delta = 0.4 rad: about 2.6 rad/s) for 6 s turns > 2 pi
    # twice; theta must grow continuously instead of wrapping at pi.
    w = 1.0 * math.tan(0.4) / VEH.wheelbase
    theta = np.array([r.pose[2] for r in drive(plant, [[1.0, w]] * 100)])
    assert np.all(np.diff(theta) > 0)
    assert theta[-1] > 4 * math.pi


def test_limits_are_applied(plant):
    res = drive(plant, [[10.0, 100.0]])[-1]
    assert res.saturated
    assert res.applied[0] == VEH.v_max
    assert res.applied[1] == pytest.approx(VEH.v_max * math.tan(VEH.delta_max) / VEH.wheelbase)
    assert res.extras["delta"] == pytest.approx(VEH.delta_max, abs=1e-12)


def test_wrong_input_shape_is_a_bug(plant):
    plant.reset(np.zeros(3), 1)
    with pytest.raises(ValueError, match="shape"):
        plant.step(np.zeros(3))


# -- determinism ---------------------------------------------------------------------------


def _signature(results: list[StepResult]) -> list[np.ndarray]:
    out = []
    for r in results:
        out.append(r.pose)
        out.append(r.applied)
        out.extend(np.atleast_1d(np.asarray(r.extras[k], float)) for k in MUJOCO_CHANNELS)
    return out


def test_trials_are_bit_identical(plant):
    # Same inputs -> the same trial, bit for bit: twice on one plant, and on a fresh one.
    a = _signature(drive(plant, wavy_inputs()))
    b = _signature(drive(plant, wavy_inputs()))
    c = _signature(drive(mujoco_plant(VEH), wavy_inputs()))
    for x, y, z in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)


def test_fine_stepping_changes_nothing():
    # A patch with the floor's own mu forces the one-step-at-a-time path near its edges;
    # mj_step(nstep=n) and n single steps are the same computation, so the trial must be
    # bit-identical to the plant without patches.
    inputs = wavy_inputs()
    plain = _signature(drive(mujoco_plant(VEH), inputs))
    same_mu = PlantParams(kind="mujoco", patches=(FrictionPatch(0.2, 0.5, -1.0, 1.0, 1.0),))
    patched = _signature(drive(MujocoPlant(VEH, same_mu), inputs))
    for x, y in zip(plain, patched, strict=True):
        np.testing.assert_array_equal(x, y)


def test_sensors_on_the_sampled_step_alone_change_nothing(monkeypatch):
    # MuJoCo's sensor stage feeds nothing back into the dynamics, and the plant reads the
    # sensors only after a period's last physics step (the module docstring's timing). So
    # computing them on that step alone must give every pose and channel that a plain
    # mj_step(nstep) with the sensors on every step gives, bit for bit, and leave the
    # model's own flags as they were.
    inputs = wavy_inputs()
    coarse = mujoco_plant(VEH)
    fast = _signature(drive(coarse, inputs))
    assert coarse.model.opt.disableflags == 0
    full = mujoco_plant(VEH)
    monkeypatch.setattr(
        full, "_coarse", lambda: mujoco.mj_step(full.model, full.data, nstep=full.nstep)
    )
    for x, y in zip(fast, _signature(drive(full, inputs)), strict=True):
        np.testing.assert_array_equal(x, y)
    # a model with the sensors off already keeps them off (its sensordata stays zero)
    off = mujoco_plant(VEH)
    off.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    drive(off, inputs[:3])
    assert off.model.opt.disableflags == int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    assert not off.data.sensordata.any()


def test_a_model_with_engine_plugins_gets_its_sensors_on_every_step(tmp_path, monkeypatch):
    # An engine plugin (here MuJoCo's PID actuator, at zero gain) may read the sensors
    # inside the dynamics, so the sensor stage may be skipped only on a model without
    # plugins: the calls a period makes, with the sensor bit each runs under.
    xml = DEFAULT_MODEL_PATH.read_text()
    xml = xml.replace(
        '<mujoco model="jetracer">',
        '<mujoco model="jetracer"><extension><plugin plugin="mujoco.pid"><instance name="p">'
        '<config key="kp" value="0"/></instance></plugin></extension>',
        1,
    )
    xml = xml.replace(
        "</actuator>", '<plugin joint="spin_fl" plugin="mujoco.pid" instance="p"/></actuator>'
    )
    (tmp_path / "plugged.xml").write_text(xml)
    off = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    calls: list[tuple[int, bool]] = []
    real = mujoco.mj_step

    def counted(m, d, nstep=1):
        calls.append((nstep, bool(m.opt.disableflags & off)))
        real(m, d, nstep=nstep)

    plain = mujoco_plant(VEH)
    plugged = mujoco_plant(VEH, model_path=tmp_path / "plugged.xml")
    assert plugged.model.nplugin == 1 and plain.model.nplugin == 0
    u = np.array([0.5, 0.3])
    for p, expect in ((plain, [(29, True), (1, False)]), (plugged, [(30, False)])):
        p.reset(np.zeros(3), 1)
        calls.clear()
        monkeypatch.setattr(mujoco, "mj_step", counted)
        p.step(u)
        monkeypatch.setattr(mujoco, "mj_step", real)
        assert p.nstep == 30 and calls == expect


# -- friction ------------------------------------------------------------------------------


def test_friction_per_trial():
    # Trial k uses entry k-1; the last one repeats.
    p = mujoco_plant(VEH, friction=0.9, friction_per_trial=(0.8, 0.5))
    for trial, mu in ((1, 0.8), (2, 0.5), (7, 0.5)):
        p.reset(np.zeros(3), trial)
        assert tyre_contact_friction(p) == {w: mu for w in WHEELS}
    p = mujoco_plant(VEH, friction=0.7)
    p.reset(np.zeros(3), 3)
    assert tyre_contact_friction(p) == {w: 0.7 for w in WHEELS}


def test_patch_sets_the_contact_friction_under_each_wheel():
    # A wet patch x in [0.3, 3] m: driving straight onto it at 0.5 m/s, each tyre contact
    # carries the patch mu exactly when its contact point is on the patch. The surface is
    # chosen from the wheel position one physics step earlier (0.5 m/s * 2 ms = 1 mm), so
    # contacts within 2 mm of the edge are not judged.
    patch = FrictionPatch(0.3, 3.0, -1.0, 1.0, 0.2)
    p = mujoco_plant(VEH, friction=1.0, patches=(patch,))
    p.reset(np.zeros(3), 1)
    assert tyre_contact_friction(p) == {w: 1.0 for w in WHEELS}
    m, d = p.model, p.data
    ids = {m.geom(f"tyre_{w}").id: w for w in WHEELS}
    seen_on = set()
    for _ in range(20):  # 1.2 s: the front wheels cross x = 0.3 m, the rear ones too
        assert p.step(np.array([0.5, 0.0])).failed is None
        for i in range(d.ncon):
            c = d.contact[i]
            wheel = next((ids[g] for g in c.geom if g in ids), None)
            if wheel is None or abs(c.pos[0] - patch.x_min) < 2e-3:
                continue
            on = patch.contains(c.pos[0], c.pos[1])
            assert c.friction[0] == (0.2 if on else 1.0), (wheel, c.pos)
            if on:
                seen_on.add(wheel)
    assert seen_on == set(WHEELS)


def test_patch_changes_the_dynamics():
    # The same launch at full command for 5 periods (0.3 s): on mu = 1 the rear motors'
    # torque limits it (0.290 m measured); on a mu = 0.1 patch under the whole car the rear
    # wheels spin (slip ratio 12.3 measured, far past the tyre's peak near 0.1) and the
    # drive force is capped by friction. By hand: a = mu g F_rear / (m g) with the rear
    # axle's static share l_f / L (CoG l_r ahead of the rear axle), x = a t^2 / 2 = 26.5 mm
    # for t = 0.3 s; measured 27.3 mm (+3 %: the load moves rearwards by h a / (g L) when
    # accelerating, and the first step starts from rest), so 5 %.
    launch = [[VEH.v_max, 0.0]] * 5
    dry_run = drive(mujoco_plant(VEH), launch)
    wet = PlantParams(kind="mujoco", patches=(FrictionPatch(-1.0, 5.0, -1.0, 1.0, 0.1),))
    plant = MujocoPlant(VEH, wet)
    slick_run = drive(plant, launch)
    # both trials ran to the end: a failed trial (stopped early) would also cover less ground
    assert len(dry_run) == len(slick_run) == 6
    assert all(r.failed is None for r in dry_run + slick_run)
    dry, slick = dry_run[-1], slick_run[-1]
    assert slick.extras["slip_ratio"][2:].min() > 10.0
    rear_share = (plant.wheelbase - plant.cog_distance) / plant.wheelbase
    t = 5 * plant.control_period
    assert slick.pose[0] == pytest.approx(0.5 * 0.1 * 9.81 * rear_share * t**2, rel=0.05)
    assert dry.extras["slip_ratio"][2:].max() < 0.01  # the dry tyres grip (2.6e-3 measured)
    assert slick.pose[0] < 0.1 * dry.pose[0]  # measured 0.094


# -- user errors ---------------------------------------------------------------------------


def test_missing_model_file(tmp_path):
    path = tmp_path / "nope.xml"
    with pytest.raises(JetracerError, match=r"model file .*nope\.xml not found") as err:
        mujoco_plant(VEH, model_path=path)
    assert "\n" not in str(err.value)


def test_malformed_model_file(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text("<mujoco><worldbody><body></mujoco>\n")
    with pytest.raises(JetracerError, match=r"model file .*bad\.xml is not valid MJCF: ") as err:
        mujoco_plant(VEH, model_path=path)
    assert "\n" not in str(err.value)
    # tinyxml's error and its line, not only the header "XML parse error 14:"
    assert "MISMATCHED_ELEMENT" in str(err.value) and "Line number=1" in str(err.value)
    # a schema error keeps MuJoCo's element and line
    path.write_text("<mujoco>\n<worldbody>\n<geom type='sphre' size='0.1'/>\n</worldbody></mujoco>")
    with pytest.raises(JetracerError, match=r"invalid keyword: 'sphre'; Element 'geom', line 3"):
        mujoco_plant(VEH, model_path=path)


def test_model_without_the_cars_elements(tmp_path):
    path = tmp_path / "ball.xml"
    path.write_text(
        "<mujoco><worldbody><body name='chassis'><freejoint name='root'/>"
        "<geom size='0.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(JetracerError, match="lacks an element"):
        mujoco_plant(VEH, model_path=path)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"control_period": 0.061}, "integer multiple"),
        ({"control_period": 0.0}, "control_period must be > 0"),
        ({"friction": 0.0}, r"plant.friction must be > 0, got 0.0"),
        ({"friction": -1.0}, r"plant.friction must be > 0, got -1.0"),
        ({"friction": math.nan}, "plant.friction must be a finite number"),
        ({"friction_per_trial": ()}, "must not be empty"),
        ({"friction_per_trial": (1.0, 0.0)}, r"friction_per_trial\[1\] must be > 0"),
        ({"patches": ({"x_min": 0, "x_max": 1, "y_min": 0, "y_max": 1},)}, "missing"),
        ({"patches": (FrictionPatch(0, 1, 0, 1, 0.5), "wet")}, "friction patch must be"),
    ],
)
def test_bad_parameters(kwargs, message):
    with pytest.raises(JetracerError, match=message):
        mujoco_plant(VEH, **kwargs)


def test_bad_patch():
    with pytest.raises(JetracerError, match="x_min < x_max"):
        FrictionPatch(1.0, 0.0, 0.0, 1.0, 0.5)
    with pytest.raises(JetracerError, match="friction must be > 0"):
        FrictionPatch(0.0, 1.0, 0.0, 1.0, 0.0)
    p = PlantParams(
        kind="mujoco", patches=[{"x_min": 0, "x_max": 1, "y_min": 0, "y_max": 1, "friction": 0.4}]
    )
    assert p.patches == (FrictionPatch(0, 1, 0, 1, 0.4),)


def test_vehicle_must_agree_with_the_model():
    with pytest.raises(JetracerError, match="track 0.18 m disagrees with the model's 0.16"):
        MujocoPlant(dataclasses.replace(VEH, track=0.18), PlantParams(kind="mujoco"))
    with pytest.raises(JetracerError, match="cannot reach the inner wheel"):
        MujocoPlant(dataclasses.replace(VEH, steering_limit_deg=40.0), PlantParams(kind="mujoco"))


def test_scenario_factory():
    from sim.run.build import true_plant
    from sim.scenario.config import parse

    raw = {"plant": {"kind": "mujoco", "patches": [dict(x_min=0, x_max=1, y_min=0, y_max=1,
                                                        friction=0.3)]}}  # fmt: skip
    s = parse(raw)
    p = true_plant(s)
    assert p.params.patches == (FrictionPatch(0, 1, 0, 1, 0.3),)
    assert p.control_period == pytest.approx(0.06)
    s = parse({"plant": {"kind": "mujoco"}, "vehicle": {"wheel_radius": 0.05}})
    with pytest.raises(JetracerError, match="wheel_radius"):
        true_plant(s)


# -- failures are reasons, not exceptions ----------------------------------------------------


def test_non_finite_input_fails_cleanly(plant):
    plant.reset(np.zeros(3), 1)
    res = plant.step(np.array([math.nan, 0.0]))
    assert res.failed is not None and "non-finite input" in res.failed
    assert np.all(np.isfinite(res.pose))
    assert tuple(res.extras) == MUJOCO_CHANNELS
    for name in MUJOCO_CHANNELS:  # NaN of the registered shape
        assert np.shape(res.extras[name]) == SIGNALS[name].shape, name
    again = plant.step(np.array([0.5, 0.0]))
    assert again.failed == res.failed  # sticky until the next reset
    assert plant.reset(np.zeros(3), 2).failed is None


def test_flipped_car_fails_cleanly(plant):
    plant.reset(np.zeros(3), 1)
    d = plant.data
    d.qpos[2] = 0.15
    d.qpos[3:7] = (0.0, 1.0, 0.0, 0.0)  # 180 deg about x: wheels up
    mujoco.mj_forward(plant.model, d)
    res = plant.step(np.array([0.0, 0.0]))
    assert res.failed is not None and "flipped" in res.failed


def test_divergence_fails_cleanly(tmp_path, monkeypatch, capfd):
    # A hook that pushes a non-finite force: MuJoCo flags a bad state, resets the data and
    # counts a warning; the plant reports it instead of carrying on from the reset state.
    # Which of its divergence checks fires first is the release's choice (4.0/4.1: qacc,
    # 4.2: qpos), so the test asserts the behaviour: one of the three (MuJoCo's
    # mjWARN_BADQPOS / BADQVEL / BADQACC, checked every step) is named, and the trial failed.
    # MuJoCo's own message is collected (one summary line), not printed to stderr or
    # appended to MUJOCO_LOG.TXT in the working folder.
    from sim.robots.jetracer.plant import MUJOCO_WARNINGS

    monkeypatch.chdir(tmp_path)
    MUJOCO_WARNINGS.clear()
    p = mujoco_plant(VEH)
    chassis = p.model.body("chassis").id

    def poison(m, d):
        if d.time > 0.1:
            d.xfrc_applied[chassis, 0] = math.inf

    p.add_physics_hook(poison)
    res = drive(p, [[0.5, 0.0]] * 5)
    assert res[-1].failed is not None and "MuJoCo warning" in res[-1].failed
    named = re.findall(r"mjWARN_(\w+) x(\d+)", res[-1].failed)
    assert named and {w for w, _ in named} <= {"BADQPOS", "BADQVEL", "BADQACC"}
    assert MUJOCO_WARNINGS.count == sum(int(n) for _, n in named)
    assert re.search(r"\bQ(POS|VEL|ACC)\b", MUJOCO_WARNINGS.first)
    assert "mujoco: " in MUJOCO_WARNINGS.summary_line()
    assert "WARNING" not in capfd.readouterr().err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_leaving_the_floor_fails_cleanly(plant):
    # The floor is +-10 m: start 0.1 m before its edge and drive off it.
    res = drive(plant, [[1.0, 0.0]] * 10, pose0=(9.9, 0.0, 0.0))
    assert res[-1].failed is not None and "left the floor" in res[-1].failed
    assert len(res) < 11


def test_cli_reports_a_missing_model_on_one_line(tmp_path, capsys):
    # STYLE.md habit 9: a user error is one line on stderr and exit code 2; the message names
    # the key that exists (plant.model). No skip: an import failure here is a failure.
    from scenarios import cli

    argv = ["run", "ellipse", "--plant", "mujoco", "--trials", "1", "--out", str(tmp_path / "r"),
            "--no-recording", "--no-figures", "--quiet",
            "--set", f"plant.model='{tmp_path}/no.xml'"]  # fmt: skip
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "no.xml not found" in err
    assert "plant.model" in err and "model_path" not in err
    assert not (tmp_path / "r").exists()


def test_servo_bandwidth_is_as_stated():
    # sim/models/jetracer.xml, knuckle comment: I s^2 + b s + kp with poles at -85 and
    # -235 rad/s (equivalent time constant 1/85 + 1/235 = 16 ms) and a slew limit of
    # 0.28 N m / 0.032 N m s/rad = 8.75 rad/s. Small step: 63 percent within 12..25 ms
    # (one-timestep resolution around 16 ms); large step: peak rate 8.75 rad/s to 1 percent.
    p = mujoco_plant(VEH)
    m, d = p.model, p.data
    q = m.joint("steer_fl").qposadr[0]
    servo = m.actuator("servo_fl").id
    for amp in (0.02, 0.5):
        p.reset(np.zeros(3), 1)
        d.ctrl[servo] = amp
        angle = np.empty(100)
        for k in range(100):
            mujoco.mj_step(m, d)
            angle[k] = d.qpos[q]
        t63 = m.opt.timestep * (1 + np.argmax(angle >= 0.632 * amp))
        rate = np.max(np.diff(angle)) / m.opt.timestep
        if amp == 0.02:
            assert 0.012 <= t63 <= 0.025
        else:
            assert rate == pytest.approx(8.75, rel=1e-2)
        assert angle.max() <= amp * 1.001  # overdamped: no overshoot


def test_a_played_trial_is_the_stepped_trial_bit_for_bit():
    """sim.robots.plant.TrialPlayer: the trial loop lets the car run a trial in one call
    (`play`); its arrays must be those stepping the plant period by period gives
    (sim.run.experiment's stepped loop, the reference implementation), bit for bit: poses,
    inputs, every channel, the failure. Checked with the default law's first schedule
    (open loop), one that saturates (the limits' general path), one with a non-finite
    input midway, and the paper's law with its current-trial feedback (closed loop)."""
    from ilc.update import FeedforwardController, OpenLoop
    from sim.run.experiment import run_trial, step_trial
    from sim.run.runner import prepare
    from sim.scenario import config

    prep = prepare(config.load("ellipse", {"plant.kind": "mujoco", "ilc.trials": 2}))
    t, ref = prep.samples.time, prep.samples.state
    first = prep.law.first_controller(t, prep.first_input, ref)
    assert isinstance(first, OpenLoop) and prep.plant.plays_trials
    u = first.open_loop_inputs(t)
    fast = u.copy()
    fast[20:40] = [4.0, 9.0]  # beyond v_max and the steering limit
    broken = u.copy()
    broken[30] = np.nan
    robot = prepare(config.load("ellipse_robot", {"ilc.trials": 2}))
    rt, rref = robot.samples.time, robot.samples.state
    c1 = robot.law.first_controller(rt, robot.first_input, rref)
    trial1 = run_trial(robot.plant, c1, rt, rref)
    dlrp = robot.law.controller(trial1, rref)
    assert not isinstance(dlrp, OpenLoop)
    cases = [(prep, FeedforwardController(t, x)) for x in (u, fast, broken)] + [(robot, dlrp)]
    for p, c in cases:
        tt, rr = p.samples.time, p.samples.state
        a = run_trial(p.plant, c, tt, rr)
        stepped = step_trial(p.plant, c, tt, rr[0])
        n, done = len(tt), len(stepped.pose)
        assert (a.failed is None) == (stepped.failed is None)
        np.testing.assert_array_equal(a.state[:done], stepped.pose)
        assert np.isnan(a.state[done:]).all()
        np.testing.assert_array_equal(a.input[: len(stepped.command)], stepped.command)
        for key, rows in stepped.extras.items():
            np.testing.assert_array_equal(a.extras[key][:done], rows, err_msg=key)
        assert n == done or a.failed is not None
    # u_30 is held over [t_30, t_31): the step that takes it reports sample 31, 31 x 60 ms
    assert run_trial(prep.plant, cases[2][1], t, ref).failed == (
        "non-finite input u = [nan, nan] at t = 1.860 s"
    )
