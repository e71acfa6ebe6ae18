"""The differential-drive robot (sim/robots/diffdrive) against the unicycle of eq. (23)
(docs/theory.md) and the hand numbers of its model file's header."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from sim.robots.diffdrive.limits import geometry, project, wheel_commands
from sim.robots.diffdrive.params import DEFAULT_MODEL_PATH, DiffDriveParams
from sim.robots.diffdrive.plant import DiffDrivePlant
from sim.robots.vehicle import G
from sim.validation.check import check_plant
from sim.validation.diffdrive import (
    DiffDriveGrid,
    driven_share,
    run_circle,
    run_speed_step,
    run_spin,
)

GRID = DiffDriveGrid()


@pytest.fixture(scope="module")
def plant() -> DiffDrivePlant:
    return DiffDrivePlant()


def test_model_geometry_and_weight_split(plant):
    # diffdrive.xml header: b = 0.12 m, r = 0.03 m, m = 0.80 kg, 30 rad/s
    assert plant.track == pytest.approx(0.12, abs=1e-12)
    assert plant.wheel_radius == pytest.approx(0.03, abs=1e-12)
    assert plant.wheel_speed_max == 30.0
    assert float(np.sum(plant.model.body_mass)) == pytest.approx(0.80, abs=1e-12)
    assert plant.control_period == pytest.approx(0.06)
    # statics: the caster 0.075 m ahead carries x_cg / 0.075 of the weight,
    # x_cg = 0.70 * 0.035 / 0.80 = 0.0306 m (header): 59.2 % on the driven wheels. The
    # settled chassis pitches by the contacts' sink (0.2 deg): 0.2 % tolerance.
    share = 1.0 - 0.70 * 0.035 / 0.80 / 0.075
    assert driven_share(plant) == pytest.approx(share, rel=2e-3)
    forces = plant.reset(np.zeros(3), 1).extras["drive_normal_force"]
    assert np.sum(forces) == pytest.approx(0.80 * G, rel=1e-3)  # the whole weight


def test_wheel_map_is_the_unicycle_and_keeps_the_curvature_at_the_limit():
    # (v -+ omega b / 2) / r with b = 0.12, r = 0.03: (0.3 -+ 0.06) / 0.03 = 8, 12 rad/s
    v, w, sat, left, right = wheel_commands(0.3, 1.0, 0.12, 0.03, 30.0)
    assert (v, w, sat) == (0.3, 1.0, False)
    assert (left, right) == pytest.approx((8.0, 12.0), abs=1e-12)
    # turning in place: equal and opposite wheels
    assert wheel_commands(0.0, 2.0, 0.12, 0.03, 30.0)[3:] == pytest.approx((-4.0, 4.0))
    # (0.9, 3): 24 and 36 rad/s, scaled by 30 / 36 to 20 and 30: v = 0.03 * 25 = 0.75,
    # omega = 0.03 * 10 / 0.12 = 2.5, the curvature 3.33 1/m kept
    v, w, sat, left, right = wheel_commands(0.9, 3.0, 0.12, 0.03, 30.0)
    assert sat and (left, right) == pytest.approx((20.0, 30.0), abs=1e-12)
    assert (v, w) == pytest.approx((0.75, 2.5), abs=1e-12)


def test_check_plant_passes(plant):
    check_plant(plant)


def test_packaged_model_is_package_data():
    assert DEFAULT_MODEL_PATH.is_file() and DEFAULT_MODEL_PATH.parent.name == "diffdrive"


def test_turns_in_place(plant):
    # unicycle with v = 0: theta' = omega, the axle midpoint still. Measured (docs/diffdrive.md):
    # yaw rate 0.995 x omega (the contacts' sink), the axle wanders 2 mm at 1 rad/s, 28 mm at 6
    for omega in (1.0, 6.0):
        spin = run_spin(plant, omega, GRID)
        assert spin.yaw_rate == pytest.approx(omega, rel=0.01)
        assert spin.drift < 0.05 * plant.track * omega  # a few mm per rad/s


@pytest.mark.parametrize("v, omega", [(0.1, 3.0), (0.3, 1.0), (0.7, 0.5), (0.5, 3.0)])
def test_circle_radius_within_one_percent_of_v_over_omega(plant, v, omega):
    # eq. (23) with constant (v, omega): a circle of radius v / omega. On the dry floor far
    # below the slip limit (grip use <= 0.26) the fitted radius is within 1 % (the issue's
    # target); measured worst +0.60 % at 0.7 m/s, the contacts' longitudinal creep.
    share = driven_share(plant)
    c = run_circle(plant, v, omega, GRID, share)
    assert c.failed is None and not c.saturated and c.grip_use < 0.5
    assert abs(c.radius_error) < 0.01
    assert c.fit_rms < 1e-3  # a circle


def test_beyond_the_slip_limit_it_slides_at_mu_g_on_the_driven_wheels():
    # mu = 0.1, v = 0.5, omega = 3: demand v omega = 1.5 m/s^2 over the limit mu g s =
    # 0.58 m/s^2 (s = 0.592, the driven wheels' share; the caster has no friction). The
    # robot slides out: its centripetal acceleration R yaw^2 cannot exceed mu g s.
    p = DiffDrivePlant(DiffDriveParams(friction=0.1))
    share = driven_share(p)
    c = run_circle(p, 0.5, 3.0, GRID, share)
    limit = 0.1 * G * share
    assert c.grip_use > 2.5
    assert c.radius > 1.5 * c.radius_kinematic
    assert c.radius * c.yaw_rate**2 <= 1.02 * limit


def test_speed_step_lag_is_the_pi_loops():
    # Per wheel J w' = kv (w_c - w) + ki int(w_c - w), J = m r^2 / 2 + J_w (half the robot
    # on each wheel; header): speed / command = (kv s + ki) / (J s^2 + kv s + ki). Its step
    # response (scipy, independent of the plant) reaches 63 % at 0.1152 s with 14.2 %
    # overshoot; measured 0.1147 s and 13.2 % (the caster and the contacts' creep).
    m, r, jw, kv, ki = 0.80, 0.03, 2.25e-5 + 2e-5, 0.003, 0.006
    t = np.linspace(0.0, 2.0, 20001)
    _, y = signal.step(signal.lti([kv, ki], [m * r * r / 2 + jw, kv, ki]), T=t)
    tau = float(t[np.argmax(y >= 1 - math.exp(-1))])
    step = run_speed_step(DiffDriveParams(), dataclasses.replace(GRID, step_speed=0.3))
    assert step.tau == pytest.approx(tau, rel=0.02)
    assert step.overshoot == pytest.approx(float(y.max() - 1), abs=0.02)
    assert step.steady_speed == pytest.approx(0.3, rel=0.005)


def test_rolling_start_drives_on_at_the_reference_speed(plant):
    # StartMotion(v, omega): the first period covers v dt along the heading (no launch lag)
    from sim.robots.plant import StartMotion

    res = plant.reset(np.array([0.0, 0.0, 0.5]), 1, StartMotion(0.4, 1.0, 0.0))
    nxt = plant.step(np.array([0.4, 1.0]))
    moved = np.hypot(*(nxt.pose[:2] - res.pose[:2]))
    # chord of an arc of radius 0.4 m over 0.06 rad: 2 R sin(0.03) = 0.023996 m
    assert moved == pytest.approx(2 * 0.4 * math.sin(0.03), rel=0.01)
    # the yaw lags a little: the speed loops' integrators start at zero torque, while the
    # turn needs the differential torque of the yaw moment m v omega x_cg (header). Measured
    # 0.945 x omega dt; the proportional part alone would hold 1 - 0.41 (the droop
    # 2 r^2 m v x_cg / (b^2 kv) at 0.4 m/s), so the first period lies between the two.
    turned = (nxt.pose[2] - 0.5) / 0.06
    assert 1 - 2 * 0.03**2 * 0.8 * 0.4 * 0.0306 / (0.12**2 * 0.003) < turned < 1.0
    assert turned == pytest.approx(0.945, abs=0.01)


def test_bad_input_is_a_user_error(tmp_path):
    from ilc.errors import JetracerError

    with pytest.raises(JetracerError, match="not found"):
        DiffDrivePlant(DiffDriveParams(model=str(tmp_path / "none.xml")))
    with pytest.raises(JetracerError, match="integer multiple"):
        DiffDrivePlant(DiffDriveParams(control_period=0.005))
    with pytest.raises(JetracerError, match="friction_per_trial"):
        DiffDriveParams(friction_per_trial=(1.0, -1.0))


# -- the robot in the registry (sim/robots) and in runs ----------------------------------


def test_registry_entry_and_input_map_are_the_plants(plant):
    from sim.robots import robot

    entry = robot("diffdrive")
    assert plant.name == entry.kind and plant.channels == entry.channels
    assert geometry() == (plant.track, plant.wheel_radius, plant.wheel_speed_max)
    # the input map of whole trials (Robot.input_map) is the plant's per-sample map, bit
    # for bit, inside and beyond the wheel limit
    u = np.random.default_rng(1).uniform((-0.2, -8.0), (1.2, 8.0), (400, 2))
    want = np.array([plant.command(float(a), float(b))[:2] for a, b in u])
    assert np.array_equal(entry.input_map(u, None), want)
    assert np.array_equal(project(u), want)


def _position_rms(name, **over):
    from conftest import run_scenario

    _, res = run_scenario(name, over)
    assert not any(m.get("failed") for m in res.metrics)
    return np.array([m["rms_position_error"] for m in res.metrics])


def test_lissajous_on_the_robot_with_the_papers_law_below_1cm_early():
    # Sec. 5.2's figure-eight at T = 40 s from rest, dlrp with the gains designed on the
    # robot's lag model (sim/robots: design_lags): the target is below 1 cm by
    # trial 20 with no later trial above 1.5 x the best; the built-in run (30 trials,
    # docs/diffdrive.md) has 5.4 mm at trial 20, best 5.3 mm, the worst later 1.04 x. This
    # fast variant runs 8 trials: 5.3 mm at trial 8 (deterministic; 5 % covers another BLAS
    # or MuJoCo build, the target holds with margin inside it).
    r = _position_rms("lissajous_diffdrive", **{"ilc.trials": 8})
    assert r[-1] < 0.01
    assert r[-1] == pytest.approx(5.3e-3, rel=0.05)
    assert r[0] > 1.0  # trial 1 from rest on the paper's first input: metres off


def test_ellipse_on_the_robot_with_noilc_box_below_5mm_by_trial_10():
    # the car's default in-loop law on the robot (its lags identified from trial 1): the
    # issue's target below 5 mm by trial 10; measured 1.5 mm (docs/diffdrive.md)
    r = _position_rms("ellipse_diffdrive", **{"ilc.trials": 10, "ilc.law": "noilc_box"})
    assert r[9] < 5e-3
    assert r[9] == pytest.approx(1.5e-3, rel=0.05)


def test_validate_model_checks_the_robot_against_the_unicycle(cli, tmp_path):
    import json

    proc = cli("validate-model", "--plant", "diffdrive", "--json", "--out", str(tmp_path / "v"))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc == json.loads((tmp_path / "v" / "validate_model.json").read_text())
    assert doc["plant"] == "diffdrive" and all(t["passed"] for t in doc["targets"])
    # the speed lag measured (0.115 s, test_speed_step_lag_is_the_pi_loops' transfer)
    assert doc["speed_step"]["tau"] == pytest.approx(0.115, abs=0.003)
    # the yaw-rate lag (docs/diffdrive.md: 0.143 s to 0.5 rad/s at 0.3 m/s), the design's
    # lag box (sim/robots: tau_delta [0.12, 0.17] s) holds it
    yaw = doc["yaw_steps"][0]
    assert (yaw["v"], yaw["omega"]) == (0.3, 0.5)
    assert yaw["tau"] == pytest.approx(0.143, abs=0.003)
    bad = cli("validate-model", "--plant", "diffdrive", "--tyre")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr


def test_export_writes_the_wheel_speeds_the_robot_was_commanded(cli, tmp_path):
    run = tmp_path / "run"
    args = ("--trials", "2", "--no-recording", "--no-figures", "--quiet", "--out", str(run))
    assert cli("run", "ellipse_diffdrive", *args).returncode == 0
    out = tmp_path / "s.csv"
    proc = cli("export", str(run), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    header, *rows = out.read_text().splitlines()
    assert header == "t,v,omega,wheel_left,wheel_right"
    table = np.array([[float(x) for x in r.split(",")] for r in rows])
    z = np.load(run / "trials.npz")
    # at the loop's 60 ms: the applied (v, omega) of the last trial and the wheel speeds
    # (v -+ omega b / 2) / r the plant commanded during each period (drive_command reports
    # the period's command at its end, row j + 1)
    v, w = table[:, 1], table[:, 2]
    np.testing.assert_array_equal(table[:, 1:3], z["extra_applied_input"][-1])
    np.testing.assert_allclose(table[:, 3], (v - 0.06 * w) / 0.03, rtol=1e-12)
    np.testing.assert_allclose(table[:-1, 3:5], z["extra_drive_command"][-1][1:], rtol=1e-12)


def test_replay_refuses_the_cars_schedule_on_the_robot_with_one_line(cli, tmp_path):
    # the file loop plays the robot's own wheel-speed schedule (t, v, omega, wheel_left,
    # wheel_right; tests/test_file_loop.py): the car's (v, delta) CSV given to the diffdrive
    # is refused (exit 2, one line naming the columns, nothing written)
    sched = tmp_path / "car.csv"
    sched.write_text(
        "t,v,delta,delta_left,delta_right,wheel_speed\n0,0.3,0,0,0,10\n0.06,0.3,0,0,0,10\n"
    )
    out = tmp_path / "run"
    proc = cli("replay", str(sched), "--scenario", "ellipse_diffdrive", "--out", str(out))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "needs numeric columns t, v, omega" in proc.stderr
    assert not out.exists()


def test_the_recording_draws_the_robot_from_its_model_and_spins_each_wheel(plant):
    # sim/recording/car.py: the MJCF's deck, caster and two wheels; each wheel spun by its
    # own drive_speed. Turning in place (left -2, right +2 rad/s for 1 s) turns them by
    # -2 and +2 rad (the trapezoid rule is exact for constant rates).
    from scipy.spatial.transform import Rotation

    from ilc.trial import TrialData
    from sim.recording.car import car_geometry, wheels_motion

    car = car_geometry(plant.world())
    assert sorted(s.name for s in car.body) == ["caster", "deck"]
    assert [w.name for w in car.wheels] == ["rl", "rr"]
    time = np.linspace(0.0, 1.0, 11)
    spin = np.tile([-2.0, 2.0], (11, 1))
    trial = TrialData(
        time=time,
        state=np.zeros((11, 3)),
        input=np.zeros((11, 2)),
        error=np.zeros((11, 3)),
        extras={"drive_speed": spin, "applied_input": np.zeros((11, 2))},
    )
    angles = [Rotation.from_quat(q[-1]).as_rotvec()[1] for _, q in wheels_motion(car.wheels, trial)]
    assert angles == pytest.approx([-2.0, 2.0], abs=1e-9)
