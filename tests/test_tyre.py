"""The tyre-force option of the MuJoCo plant (sim/robots/jetracer/tyre.py) and its validation
against the
linear single-track model (sim/validation/validate.py, docs/tyre_model.md)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import drive, mujoco_plant, wavy_inputs

from ilc.errors import JetracerError
from sim.robots.jetracer.plant import (
    DEFAULT_MODEL_PATH,
    MUJOCO_CHANNELS,
    FrictionPatch,
    MujocoPlant,
    Payload,
)
from sim.robots.jetracer.tyre import (
    TyreParams,
    dugoff,
    dugoff_jacobian,
    single_track_steady_state,
    understeer_gradient,
)
from sim.robots.vehicle import G, VehicleParams
from sim.validation import validate
from sim.validation.validate import SingleTrack, TyreGrid, ValidationGrid, run_tyre_circle

VEH = VehicleParams()
DUGOFF = TyreParams(model="dugoff")
GRID = ValidationGrid()
TOL = TyreGrid()


@pytest.fixture(scope="module")
def tyred() -> MujocoPlant:
    return mujoco_plant(VEH, tyre=DUGOFF)


@pytest.fixture(scope="module")
def single_track(tyred) -> SingleTrack:
    return SingleTrack.of(tyred, DUGOFF)


def signature(results) -> list[np.ndarray]:
    out = []
    for r in results:
        out += [r.pose, r.applied]
        out += [np.atleast_1d(np.asarray(r.extras[k], float)) for k in MUJOCO_CHANNELS]
    return out


def speed(plant: MujocoPlant) -> float:
    """m/s, horizontal speed of the chassis origin."""
    return float(np.hypot(plant.data.qvel[0], plant.data.qvel[1]))


# -- native stays what it was ----------------------------------------------------------------


def test_native_default_is_bit_identical():
    # The default tyre ("native") and an empty payload must leave the plant exactly as it
    # was before these options: the same compiled model (every array the options write),
    # no hook, MuJoCo's own mj_step(nstep) on the plant's controls, and the trajectory the
    # plant gave before the options existed (commit 52e5e82; 60 wavy steps, final pose).
    plain = mujoco_plant(VEH)
    explicit = mujoco_plant(VEH, tyre=TyreParams(model="native"), payload=Payload())
    assert plain.tyre is None and explicit.tyre is None
    ref = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL_PATH))
    for name in ("geom_condim", "body_mass", "body_ipos", "body_inertia", "body_iquat",
                 "site_pos", "actuator_biasprm", "dof_damping"):  # fmt: skip
        np.testing.assert_array_equal(getattr(plain.model, name), getattr(ref, name), name)
    assert plain.model.nu == ref.nu == 4

    inputs = wavy_inputs(60)
    a, b = signature(drive(plain, inputs)), signature(drive(explicit, inputs))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    # golden numbers of the plant before the tyre option (same machine class: 1e-9 m)
    pose = drive(plain, inputs)[-1].pose
    np.testing.assert_allclose(
        pose, [1.8343243524242812, 0.9310274990792184, -0.03562575768334364], rtol=0, atol=1e-9
    )

    # and it is bare MuJoCo: replaying the plant's controls with mj_step(nstep) from the
    # same state reproduces its qpos bit for bit
    plain.reset(np.zeros(3), 1)
    m = plain.model
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, plain.data)
    for u in inputs[:10]:
        plain.step(u)
        d.ctrl[:] = plain.data.ctrl
        mujoco.mj_step(m, d, nstep=plain.nstep)
        np.testing.assert_array_equal(d.qpos, plain.data.qpos)


# -- the tyre as a function ------------------------------------------------------------------


def test_dugoff_is_linear_up_to_half_the_limit():
    # Dugoff (1970): f(lambda) = 1 for lambda = mu Fz / (2 |F0|) >= 1, i.e. the force is the
    # linear C_kappa kappa, -C_alpha tan(alpha) exactly while |F0| <= mu Fz / 2.
    kappa = np.array([0.0, 0.01, -0.02, 0.015])
    tan_a = np.array([0.03, 0.0, -0.01, 0.04])
    fz, mu, ck, ca = 3.0, 1.0, 30.0, 20.0
    fx, fy = dugoff(kappa, tan_a, fz, mu, ck, ca)
    assert np.all(np.hypot(ck * kappa, ca * tan_a) <= 0.5 * mu * fz)
    np.testing.assert_array_equal(fx, ck * kappa)
    np.testing.assert_array_equal(fy, -ca * tan_a)


def test_dugoff_saturates_on_the_friction_circle():
    # |F| <= mu Fz for any slip, |F| -> mu Fz as slip grows (mu Fz (1 - lambda / 2) beyond
    # the break), the direction of F is that of the linear force (friction circle), and
    # a tyre off the floor (Fz = 0) gives nothing.
    rng = np.random.default_rng(0)
    kappa = rng.normal(0.0, 1.0, 1000)
    tan_a = rng.normal(0.0, 1.0, 1000)
    fz, mu = rng.uniform(0.0, 5.0, 1000), rng.uniform(0.1, 1.2, 1000)
    fx, fy = dugoff(kappa, tan_a, fz, mu, 30.0, 20.0)
    assert np.all(np.hypot(fx, fy) <= mu * fz * (1 + 1e-12))
    cross = fx * (-20.0 * tan_a) - fy * (30.0 * kappa)
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    big = dugoff(1e6, 0.0, 3.0, 0.8, 30.0, 20.0)[0]
    assert big == pytest.approx(0.8 * 3.0, rel=1e-6)
    assert dugoff(0.5, 0.5, 0.0, 1.0, 30.0, 20.0) == (0.0, 0.0)


def test_dugoff_jacobian_is_the_derivative():
    # dFx/dkappa and dFy/dtan(alpha) against central differences, on both sides of the
    # break (C^1 there), in the saturated range and across it.
    for kappa, tan_a in ((0.02, 0.01), (0.049, 0.0), (0.2, 0.1), (1.5, -0.8), (0.0, 0.3)):
        _, _, dfx, dfy = dugoff_jacobian(kappa, tan_a, 3.0, 1.0, 30.0, 20.0)
        h = 1e-7
        num_x = (dugoff(kappa + h, tan_a, 3.0, 1.0, 30.0, 20.0)[0]
                 - dugoff(kappa - h, tan_a, 3.0, 1.0, 30.0, 20.0)[0]) / (2 * h)  # fmt: skip
        num_y = (dugoff(kappa, tan_a + h, 3.0, 1.0, 30.0, 20.0)[1]
                 - dugoff(kappa, tan_a - h, 3.0, 1.0, 30.0, 20.0)[1]) / (2 * h)  # fmt: skip
        assert float(dfx) == pytest.approx(num_x, rel=1e-5, abs=1e-6)
        assert float(dfy) == pytest.approx(num_y, rel=1e-5, abs=1e-6)


def test_single_track_textbook_formulas():
    # Rajamani (2012) ch. 3: r = v delta / (L + K_us v^2) and
    # beta = (l_r - l_f m v^2 / (C_r L)) delta / (L + K_us v^2), K_us = m (l_r/C_f - l_f/C_r)/L
    # (per-axle C). With a drive yaw damping c_d the solution must satisfy the force and
    # moment balances it was solved from.
    m, lf, lr, cf, cr, v, delta = 1.2, 0.09, 0.06, 24.0, 40.0, 1.7, 0.08
    big_l = lf + lr
    k = understeer_gradient(m, lf, lr, cf, cr)
    assert k == pytest.approx(m * (lr / cf - lf / cr) / big_l, rel=1e-15)
    r, beta = single_track_steady_state(v, delta, m, lf, lr, cf, cr)
    assert r == pytest.approx(v * delta / (big_l + k * v * v), rel=1e-14)
    assert beta == pytest.approx((lr - lf * m * v * v / (cr * big_l)) * delta
                                 / (big_l + k * v * v), rel=1e-12)  # fmt: skip
    # neutral steer (l_r / C_f = l_f / C_r) turns at the kinematic v delta / L
    assert single_track_steady_state(v, delta, m, lf, lr, 36.0, 54.0)[0] == pytest.approx(
        v * delta / big_l, rel=1e-14
    )
    c_d = 0.03
    r, beta = single_track_steady_state(v, delta, m, lf, lr, cf, cr, c_d)
    fyf = cf * (delta - beta - lf * r / v)
    fyr = cr * (-beta + lr * r / v)
    assert fyf + fyr == pytest.approx(m * v * r, rel=1e-12)
    assert lf * fyf - lr * fyr == pytest.approx(c_d * r, rel=1e-10)


def test_bad_tyre_parameters():
    with pytest.raises(JetracerError, match="tyre.model 'pacejka' is unknown"):
        TyreParams(model="pacejka")
    with pytest.raises(JetracerError, match="tyre.cornering_stiffness_rear must be > 0"):
        TyreParams(model="dugoff", cornering_stiffness_rear=0.0)
    with pytest.raises(JetracerError, match="tyre.low_speed must be "):
        TyreParams(low_speed=math.nan)


def test_model_without_wheels_is_a_user_error(tmp_path):
    path = tmp_path / "ball.xml"
    path.write_text(
        "<mujoco><worldbody><body name='chassis'><freejoint name='root'/>"
        "<geom size='0.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(JetracerError, match="lacks an element the tyre model needs: 'wheel_fl'"):
        mujoco_plant(VEH, model_path=path, tyre=DUGOFF)


def test_config_section_builds_the_tyre_plant():
    # [tyre] of a scenario is the plant's TyreParams (one class: one set of defaults).
    from sim.run.build import true_plant
    from sim.scenario.config import parse

    s = parse({"plant": {"kind": "mujoco"},
               "tyre": {"model": "dugoff", "cornering_stiffness_front": 10.0}})  # fmt: skip
    assert s.tyre == TyreParams("dugoff", 10.0)
    p = true_plant(s)
    assert p.tyre is not None and p.tyre_params == TyreParams("dugoff", 10.0)
    with pytest.raises(JetracerError, match="tyre.model applies to the mujoco plant"):
        parse({"tyre": {"model": "dugoff"}})
    with pytest.raises(JetracerError, match="tyre.longitudinal_stiffness must lie in"):
        parse({"plant": {"kind": "mujoco"}, "tyre": {"longitudinal_stiffness": -1.0}})


# -- the tyre car: low speed, standstill, determinism ----------------------------------------


def test_at_rest_stays_at_rest(tyred):
    # Frictionless contacts plus the tyre model must hold a car at rest: zero input for
    # 3 s leaves it where it was (1 um, no creep) and still (1 um/s).
    res = drive(tyred, [[0.0, 0.0]] * 50, pose0=(1.0, 2.0, 0.5))
    assert res[-1].failed is None
    np.testing.assert_allclose(res[-1].pose, [1.0, 2.0, 0.5], atol=1e-6)
    assert np.max(np.abs(tyred.data.qvel[:6])) < 1e-6


def test_starts_stops_and_launches(tyred):
    # From rest at 1 m/s: the motor torque reaches the floor through the tyre's slip ratio.
    # The native car's step (tests/test_validate.py) rises in 0.35..0.7 s (motor tau
    # 0.22 s) to within 2 percent of the command; the tyre car must too (the slip ratio in
    # steady running is C_kappa-small). Then a stop through the low-speed band, and a full
    # launch that spins the rear wheels (4.5 N per wheel > mu Fz = 3.5 N) without diverging.
    res = drive(tyred, [[1.0, 0.0]] * 50)
    assert res[-1].failed is None
    assert speed(tyred) == pytest.approx(1.0, rel=2e-2)
    assert abs(res[-1].pose[1]) < 1e-9 and abs(res[-1].pose[2]) < 1e-9  # straight by symmetry
    assert np.all(np.abs(res[-1].extras["slip_ratio"]) < 0.02)
    stop = [tyred.step(np.zeros(2)) for _ in range(50)]
    assert stop[-1].failed is None and speed(tyred) < 1e-3
    launch = drive(tyred, [[VEH.v_max, 0.0]] * 10)
    assert launch[-1].failed is None
    assert max(r.extras["slip_ratio"][2:].min() for r in launch[1:4]) > 0.1


def test_trials_are_bit_identical(tyred):
    a = signature(drive(tyred, wavy_inputs(30)))
    b = signature(drive(tyred, wavy_inputs(30)))
    c = signature(drive(mujoco_plant(VEH, tyre=DUGOFF), wavy_inputs(30)))
    for x, y, z in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z)


def test_patch_friction_reaches_the_tyre_model():
    # The tyre model reads mu from the tyre geoms, which the plant sets per surface: a full
    # launch on a mu = 0.1 patch spins the rear wheels and gains less ground than on mu = 1.
    launch = [[VEH.v_max, 0.0]] * 5
    wet = FrictionPatch(-1.0, 5.0, -1.0, 1.0, 0.1)
    dry = drive(mujoco_plant(VEH, tyre=DUGOFF), launch)[-1]
    slick = drive(mujoco_plant(VEH, tyre=DUGOFF, patches=(wet,)), launch)[-1]
    assert slick.failed is None
    assert slick.extras["slip_ratio"][2:].min() > 0.5
    assert slick.pose[0] < 0.5 * dry.pose[0]


# -- against the linear single-track model ---------------------------------------------------


def hand_single_track(st: SingleTrack, v: float, delta: float) -> tuple[float, float]:
    """Yaw rate (rad/s) and CoG sideslip (rad) of the linear single-track model at CoG speed
    v and axle steer delta, solved here as the 2 x 2 linear system of its balances
    (Rajamani 2012 sec. 3.2, plus the drive's yaw moment -c_d r of
    sim/validation/validate.SingleTrack):
        Fyf + Fyr = m v r,  l_f Fyf - l_r Fyr = c_d r,
        Fyf = C_f (delta - beta - l_f r / v),  Fyr = C_r (-beta + l_r r / v),
    with c_d = sum over the axles of k t^2 / (2 (r_w^2 + k v / C_kappa)). Only the
    parameters come from the model; the algebra is not sim.robots.jetracer.tyre's closed form."""
    c_d = sum(
        k * st.track**2 / (2.0 * (st.wheel_radius**2 + k * v / st.c_kappa))
        for k in (st.k_rear, st.k_front)
    )
    cf, cr, lf, lr = st.c_front, st.c_rear, st.l_f, st.l_r
    # unknowns (r, beta): rows are the force and the moment balance
    a = np.array(
        [
            [cf * (-lf / v) + cr * (lr / v) - st.mass * v, -cf - cr],
            [lf * cf * (-lf / v) - lr * cr * (lr / v) - c_d, -lf * cf + lr * cr],
        ]
    )
    b = np.array([-cf * delta, -lf * cf * delta])
    r, beta = np.linalg.solve(a, b)
    return float(r), float(beta)


def tyre_doc_rows() -> dict[tuple[float, float, float], list[str]]:
    """docs/tyre_model.md's circle table, {(v, delta, mu): its cells}."""
    text = (Path(__file__).resolve().parent.parent / "docs" / "tyre_model.md").read_text()
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 10 and cells[0].replace(".", "").isdigit():
            rows[(float(cells[0]), float(cells[1]), float(cells[2]))] = cells
    return rows


# (v, delta): the car's yaw rate and sideslip against the hand single-track model, measured
# (yaw rate / r_hand - 1, (beta - beta_hand) / (l_r tan(delta) / L)). Below 0.3 mu g the
# linear model misses only second-order geometry (TyreGrid's docstring: the cos(delta)
# projection of the front forces, the hubs' yaw velocity t r / 2, tan vs angle): 0.3 %
# at most. Pinned to 2e-4 absolute: the circle fit and the one-step Fz lag agree to far
# less on one build (deterministic), and a 5 % change of a cornering stiffness moves the
# yaw-rate error by about 1 % at 2 m/s, so it fails.
LINEAR_CIRCLES = {
    (0.5, 0.2): (1.2534e-4, -1.2420e-3),
    (1.0, 0.1): (-3.8902e-4, -1.4043e-3),
    (2.0, 0.05): (-1.2833e-3, -7.7857e-4),
    (2.5, 0.1): (-2.6368e-3, -1.5776e-3),
}


@pytest.mark.parametrize("v, delta", list(LINEAR_CIRCLES))
def test_linear_range_matches_single_track(tyred, single_track, v, delta):
    c = run_tyre_circle(tyred, single_track, v, delta, GRID)
    assert c.steady and c.lateral_accel_mu_g < 0.32
    speed, steer = c.circle.cog_speed, c.delta_axle
    r_hand, beta_hand = hand_single_track(single_track, speed, steer)
    # the rig's closed form is the same model (exact algebra: 1e-12)
    assert c.yaw_rate_single_track == pytest.approx(r_hand, rel=1e-12)
    assert math.radians(c.sideslip_single_track_deg) == pytest.approx(beta_hand, rel=1e-12)
    scale = single_track.l_r * math.tan(delta) / (single_track.l_f + single_track.l_r)
    yaw_err = c.circle.yaw_rate / r_hand - 1.0
    beta_err = (math.radians(c.circle.sideslip_deg) - beta_hand) / scale
    want_r, want_b = LINEAR_CIRCLES[(v, delta)]
    assert abs(yaw_err) < 3e-3 and abs(beta_err) < 3e-3
    assert yaw_err == pytest.approx(want_r, abs=2e-4), yaw_err
    assert beta_err == pytest.approx(want_b, abs=2e-4), beta_err
    # docs/tyre_model.md's table holds the same circles, as printed (4 and 3 decimals)
    row = tyre_doc_rows().get((v, delta, 1.0))
    if row is not None:
        assert row[4] == f"{c.circle.yaw_rate:.4f}" and row[5] == f"{r_hand:.4f}"
        assert row[8] == f"{c.circle.sideslip_deg:.3f}"
        assert row[9] == f"{math.degrees(beta_hand):.3f}"
    # slip below the friction limit is what the option is for: at 1 m/s the car turns
    # measurably less than the kinematic bicycle (native: within 3 percent)
    if v >= 1.0:
        assert c.circle.yaw_rate_ratio < 0.92


def test_textbook_model_misses_the_drive_yaw_damping(tyred, single_track):
    # Sign and size check of the drive term: the two rear motors share one speed command,
    # so in a turn they act as a damped differential (yaw moment -c_d r). At 2 m/s the
    # textbook single-track without it overestimates the yaw rate by more than 10 percent;
    # with it the car is within 2 percent.
    c = run_tyre_circle(tyred, single_track, 2.0, 0.05, GRID)
    assert c.circle.yaw_rate / c.yaw_rate_textbook - 1.0 < -0.10
    assert abs(c.yaw_rate_error) <= TOL.yaw_rate_tol


def test_saturates_below_mu_g():
    # Beyond the linear range: v = 2 m/s, delta = 0.3 on mu = 0.5 demands 1.7 mu g without
    # slip. The most used tyre is within 15 percent of mu Fz, the steady lateral
    # acceleration stays below mu g (2 percent: the implicit force's one-step term) and
    # the yaw rate falls far (> 20 percent) below the linear model: saturation.
    plant = mujoco_plant(VEH, tyre=DUGOFF, friction=0.5)
    c = run_tyre_circle(plant, SingleTrack.of(plant, DUGOFF), 2.0, 0.3, GRID)
    assert c.steady and c.circle.grip_use > 1.5
    assert c.grip_use > 0.85
    assert c.lateral_accel_mu_g < 1.02
    assert c.lateral_accel < 1.02 * 0.5 * G
    assert c.yaw_rate_error < -0.2


def test_validate_model_tyre_json(monkeypatch, capsys, tmp_path):
    # validate-model --tyre: the "tyre_understeer" entries with the keys, the
    # single-track parameters, the tyre targets, and validate_tyre.png; on a small grid.
    from scenarios import cmd_validate

    small = ValidationGrid(speeds=(0.3,), deltas=(0.3,), frictions=(1.0,), step_time=1.0)
    monkeypatch.setattr(validate, "ValidationGrid", lambda: small)
    monkeypatch.setattr(
        validate,
        "TyreGrid",
        lambda: TyreGrid(speeds=(1.0, 2.0), deltas=(0.1, 0.3), frictions=(0.5,)),
    )
    parser = argparse.ArgumentParser()
    cmd_validate.register(parser.add_subparsers())
    args = parser.parse_args(["validate-model", "--tyre", "--json", "--out", str(tmp_path)])
    rc = args.func(args)
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    entries = doc["tyre_understeer"]
    assert len(entries) == 4
    keys = {"v", "delta", "yaw_rate", "yaw_rate_single_track", "sideslip_deg",
            "sideslip_single_track_deg", "lateral_accel_mu_g", "grip_use"}  # fmt: skip
    assert keys <= set(entries[0])
    assert doc["tyre_model"]["model"] == "dugoff"
    assert doc["tyre_single_track"]["c_front"] == 2 * DUGOFF.cornering_stiffness_front
    # The verdicts against the test's own: the single-track values are the hand model's
    # (1e-12), and issue 6's targets recomputed here from the entries: below 0.3 mu g the
    # yaw rate within 2 % of the hand model, the sideslip within 2 % of l_r tan(delta) / L;
    # no steady circle above 1.02 mu g. On this grid (mu = 0.5) only (1, 0.1) is linear
    # (0.12 mu g, measured); (2, 0.3) is the saturated one (0.665 mu g, 1.77 against 3.12).
    fields = {k: doc["tyre_single_track"][k] for k in SingleTrack.__dataclass_fields__}
    st = SingleTrack(**fields)
    linear = []
    for e in entries:
        r_hand, beta_hand = hand_single_track(st, e["speed"], e["delta_axle"])
        assert e["yaw_rate_single_track"] == pytest.approx(r_hand, rel=1e-12)
        assert math.radians(e["sideslip_single_track_deg"]) == pytest.approx(beta_hand, rel=1e-12)
        if e["steady"] and e["lateral_accel_mu_g"] < 0.3:
            scale = st.l_r * math.tan(e["delta"]) / (st.l_f + st.l_r)
            linear.append(
                abs(e["yaw_rate"] / r_hand - 1.0) <= 0.02
                and abs(math.radians(e["sideslip_deg"]) - beta_hand) <= 0.02 * scale
            )
    assert [(e["v"], e["delta"]) for e in entries if e["lateral_accel_mu_g"] < 0.3] == [(1.0, 0.1)]
    verdicts = {
        t["name"].split(":")[1].split(" within")[0].strip(): t["passed"]
        for t in doc["targets"]
        if t["name"].startswith("tyre model:")
    }
    assert len(verdicts) == 4
    assert verdicts["yaw rate"] == verdicts["sideslip"] == all(linear) is True
    top = max(e["lateral_accel_mu_g"] for e in entries if e["steady"])
    assert verdicts["steady lateral acceleration at most mu g"] == (top <= 1.02) is True
    hard = max(entries, key=lambda e: e["lateral_accel_mu_g"])
    assert (hard["v"], hard["delta"]) == (2.0, 0.3)
    saturated = hard["grip_use"] >= 0.85 and hard["yaw_rate"] <= 0.8 * hard["yaw_rate_single_track"]
    assert verdicts["saturates beyond the linear range"] == saturated is True
    assert (tmp_path / "validate_tyre.png").stat().st_size > 10_000
