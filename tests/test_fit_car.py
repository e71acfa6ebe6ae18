"""`jetracer-ilc fit-car` and `calibrate` (issue 24 items 1, 2, 5): the MuJoCo car fitted to
camera logs of a stand-in car whose parameters the test sets and the fit does not know.

The stand-in: the MuJoCo car with a steering trim of 0.02 rad, motor gain -13 % and chassis
+35 % (issue 24's car), played through the rig's own replay path (sim.lab.robot_loop.with_schedule
on the scenario with the car's keys) or its plant, and logged through a camera written here
from the true pose with a seeded rng: noise 2 mm / 0.01 rad, 5 % of the frames dropped,
theta wrapped to (-pi, pi]. What is checked against the truth the test set:

- the trim: within 3 mrad of 0.02 rad and within 3 of its reported standard errors;
- the speed lag tau_v = (M r^2 + I_spin) / (2 kv) (docs/scenarios.md "The car"; M the whole
  car, I_spin the wheels' spin inertia): mass and motor gain are seen only through it, so
  the fitted motor_kv (mass held) is judged by the lag it gives, within 10 % of the truth's;
- the twin from one logged trial of ellipse_robot's first schedule predicts a held-out
  trial of another schedule (the file loop's second) within 3 cm RMS (issue 24);
- bad input: one line, exit 2, nothing written.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import run_cli

from ilc.update import FeedforwardController
from sim.lab.calibration import MARGIN, calibration_runs
from sim.lab.fit_car import (
    POOR_FIT,
    SECONDS_EXPONENT,
    TARGET_SHIFT,
    CarModel,
    _at_frames,
    camera_log,
    car_toml,
    fit_car,
    load_trial,
    newey_west_cov,
    predict,
    summary_lines,
    truncated,
)
from sim.lab.robot_loop import (
    learn_scenario,
    played_input,
    replay_overrides,
    with_schedule,
    write_log,
)
from sim.run import build
from sim.run.runner import prepare, run_prepared
from sim.run.schedule import load_schedule
from sim.scenario import config

MODEL_KV, MODEL_CHASSIS = 0.003, 1.0  # sim/models/jetracer.xml
TRUTH = {
    "plant.car.steering_trim": 0.02,
    "plant.car.motor_kv": 0.87 * MODEL_KV,
    "plant.car.chassis_mass": 1.35 * MODEL_CHASSIS,
}


def camera(path, t, pose, seed):
    """A camera log of the true poses: N(0, 2 mm) on x, y, N(0, 0.01 rad) on theta, 5 % of
    frames dropped (never the first), theta wrapped (write_log)."""
    rng = np.random.default_rng(seed)
    keep = rng.random(len(t)) >= 0.05
    keep[0] = True
    noisy = pose + rng.normal(0.0, 1.0, pose.shape) * [0.002, 0.002, 0.01]
    return write_log(path, np.asarray(t)[keep], noisy[keep])


def speed_lag(car: dict[str, float]) -> float:
    """tau_v (s) of the MuJoCo car with these plant.car keys: (M r^2 + sum I_spin) / (2 kv),
    M and the spin inertias read from the compiled model (as validate-model predicts it)."""
    over = {f"plant.car.{k}": v for k, v in car.items()}
    plant = build.true_plant(config.load("ellipse_robot", over))
    m = plant.model
    spin = sum(
        float(m.dof_armature[m.joint(f"spin_{w}").dofadr[0]])
        + float(m.body_inertia[m.joint(f"spin_{w}").bodyid[0], 1])
        for w in ("fl", "fr", "rl", "rr")
    )
    r = plant.wheel_radius
    return (float(np.sum(m.body_mass)) * r * r + spin) / (2.0 * plant.car.motor_kv)


TRUE_CAR = {k.removeprefix("plant.car."): v for k, v in TRUTH.items()}


@pytest.fixture(scope="module")
def calibration_logs(tmp_path_factory):
    """The calibrate schedules (CLI) played on the stand-in car's plant from their start
    poses, each logged by the camera."""
    d = tmp_path_factory.mktemp("cal")
    r = run_cli("calibrate", "--out", str(d / "cal"))
    assert r.returncode == 0, r.stderr
    plant = build.true_plant(config.load("ellipse_robot", TRUTH))
    scenario = config.load("ellipse_robot")
    runs = calibration_runs(scenario.vehicle, 0.06)
    pairs = []
    for i, run in enumerate(runs):
        sched = d / "cal" / f"{run.name}.csv"
        s = load_schedule(sched)
        time = 0.06 * np.arange(len(s.time) + 1)
        u = played_input(s, time, scenario.vehicle.wheelbase, str(sched))
        played = plant.play(FeedforwardController(time, u), time, run.start, 1)
        assert played.failed is None
        pairs.append((camera(d / f"log_{run.name}.csv", time, played.pose, 10 + i), sched))
    return pairs


def test_calibrate_then_fit_finds_trim_and_speed_lag(calibration_logs):
    scenario = config.load("ellipse_robot")
    L = scenario.vehicle.wheelbase
    trials = [load_trial(log, s, 0.06, L) for log, s in calibration_logs]
    res = fit_car(scenario, trials)
    trim = res.estimate("steering_trim")
    assert trim.fitted
    # issue 24: trim within 0.003 rad, inside its reported uncertainty (3 sigma)
    assert abs(trim.value - 0.02) < 0.003
    assert abs(trim.value - 0.02) < 3 * trim.stderr
    kv = res.estimate("motor_kv")
    assert kv.fitted
    tau_true, tau_twin = speed_lag(TRUE_CAR), speed_lag(res.car)
    # issue 24: speed lag within 10 % (mass and kv only as their ratio: the lag is judged)
    assert abs(tau_twin / tau_true - 1.0) < 0.10
    assert "chassis_mass" in res.held_pairs


def test_calibrate_schedules_stay_on_the_floor_and_within_limits():
    scenario = config.load("ellipse_robot")
    veh = scenario.vehicle
    for floor in ((4.0, 3.0), (2.5, 2.0)):
        for run in calibration_runs(veh, 0.06, floor):
            x, y = run.path[:, 0], run.path[:, 1]
            assert x.min() >= MARGIN - 1e-9 and x.max() <= floor[0] - MARGIN + 1e-9
            assert y.min() >= MARGIN - 1e-9 and y.max() <= floor[1] - MARGIN + 1e-9
            assert run.schedule.v.max() <= veh.speed_max
            assert np.abs(run.schedule.delta).max() <= veh.delta_max
            assert run.schedule.v[-1] == 0.0  # ends at rest
    # a circle of radius L / tan(0.6 delta_max) (0.46 m) + 2 x 0.3 m margin needs 1.52 m
    r = run_cli("calibrate", "--out", "/nonexistent-never-written", "--floor", "1.5x1.5")
    assert r.returncode == 2 and "larger --floor" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def ellipse_logs(tmp_path_factory):
    """ellipse_robot's first schedule (learn) and the file loop's second (learn --trial),
    each replayed on the stand-in car and logged."""
    d = tmp_path_factory.mktemp("ell")
    s = config.load("ellipse_robot")
    state = d / "state.npz"
    s1 = d / "s1.csv"
    learn_scenario(s, s1, state_path=state)
    stand_in = config.load(
        "ellipse_robot", {**TRUTH, **replay_overrides(), "measurement.enabled": False}
    )

    def play(sched, seed):
        prep, _ = with_schedule(prepare(stand_in), sched)
        tr = run_prepared(prep).trials[-1]
        return camera(d / f"log_{sched.stem}.csv", tr.time, tr.state, seed)

    log1 = play(s1, 1)
    s2 = d / "s2.csv"
    learn_scenario(s, s2, trial_log=log1, state_path=state)
    return d, (log1, s1), (play(s2, 2), s2)


def test_twin_from_one_ellipse_trial_predicts_another(ellipse_logs):
    d, (log1, s1), (log2, s2) = ellipse_logs
    out = d / "twin.toml"
    r = run_cli(
        "fit-car", str(log1), "--schedule", str(s1), "--holdout", str(log2),
        "--holdout-schedule", str(s2), "--out", str(out), "--target", "steering_trim=1e-5",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    # the seconds for --target: T (se / target)^2 (SECONDS_EXPONENT), T the 28 s logged;
    # within 10 %: the report prints the s.e. to 2 digits (5 % at most, 10 % squared)
    lines = r.stdout.splitlines()
    se = float(next(ln for ln in lines if ln.split()[:1] == ["steering_trim"]).split()[-1])
    need = next(ln for ln in lines if "steering_trim  target 1e-05 (--target)" in ln)
    assert float(need.split("): ")[1].split(" s ")[0]) == pytest.approx(
        28.0 * (se / 1e-5) ** 2, rel=0.1
    )
    assert any("motor_kv" in ln and "(moves these logs 1 cm)" in ln for ln in lines)
    line = next(ln for ln in r.stdout.splitlines() if "held-out trial" in ln)
    held_out_cm = float(line.split(":")[1].split("cm")[0])
    assert held_out_cm < 3.0  # issue 24: within 3 cm RMS
    # the fit explains the log down to the camera: its noise alone leaves
    # sqrt(2) x 2 mm = 2.83 mm RMS position; measured 3.0 mm (the held mass' misfit)
    line = next(ln for ln in r.stdout.splitlines() if "fit residual" in ln)
    residual_cm = float(line.split(":")[1].split("cm")[0])
    assert 0.8 * 0.283 < residual_cm < 1.3 * 0.283
    twin = config.read_car_file(str(out))
    assert abs(twin["steering_trim"] - 0.02) < 0.003
    # the car file is a car any scenario takes
    s = config.load("ellipse_robot", {"plant.car": str(out)})
    assert s.plant.car.steering_trim == twin["steering_trim"]


def test_fit_car_bad_input_one_line_nothing_written(ellipse_logs, tmp_path):
    d, (log1, s1), _ = ellipse_logs
    before = log1.read_bytes()
    cases = [
        (["--schedule", str(s1), "--out", str(log1)], "is an input"),  # would overwrite the log
        (["--out", str(tmp_path / "a.toml")], "--schedule"),  # no schedule
        (["--schedule", str(s1), "--schedule", str(s1), "--out", str(tmp_path / "b.toml")],
         "give each LOG its schedule"),
        (["--schedule", str(tmp_path / "none.csv"), "--out", str(tmp_path / "c.toml")],
         "not found"),
        (["--schedule", str(s1), "--holdout", str(log1), "--out", str(tmp_path / "d.toml")],
         "go together"),
        (["--schedule", str(s1), "--max-gap", "0.01", "--out", str(tmp_path / "e.toml")],
         "--max-gap"),  # frames 60 ms apart or more
        (["--schedule", str(s1), "--target", "servo_kp=0.1", "--out", str(tmp_path / "f.toml")],
         "--target"),  # not a fitted key
        (["--schedule", str(s1), "--target", "steering_trim=-1", "--out",
          str(tmp_path / "g.toml")], "SE > 0"),
    ]  # fmt: skip
    for extra, message in cases:
        r = run_cli("fit-car", str(log1), *extra)
        assert r.returncode == 2, (extra, r.stderr)
        assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert log1.read_bytes() == before
    assert not list(tmp_path.iterdir())


def test_fit_car_warns_when_the_log_is_not_the_schedules(calibration_logs):
    # the left circle's log paired with the right circle's schedule: no car explains it
    # (only the start pose fitted here, candidates=(): the warning reads the residual)
    (left_log, _), (_, right) = calibration_logs[1], calibration_logs[2]
    scenario = config.load("ellipse_robot")
    res = fit_car(scenario, [load_trial(left_log, right, 0.06, 0.15)], candidates=())
    assert res.residuals[0][0] > POOR_FIT
    assert any("WARNING: trial 1's residual" in ln for ln in summary_lines(res))
    assert "# WARNING" in car_toml(res, "test")


#: the camera as [measurement] keys (sim.lab.fit_car.camera_log): 2 mm / 0.01 rad, 5 % lost
CAMERA = {
    "measurement.enabled": True,
    "measurement.noise_xy": 0.002,
    "measurement.noise_theta": 0.01,
    "measurement.drop_rate": 0.05,
}


@pytest.fixture(scope="module")
def first_schedule_logs(tmp_path_factory):
    """ellipse_robot's first schedule (learn) logged twice on the stand-in car through the
    camera of CAMERA (two noise draws: camera_log's trial 1 and 2), as LoggedTrials."""
    d = tmp_path_factory.mktemp("reps")
    s = config.load("ellipse_robot")
    s1 = d / "s1.csv"
    learn_scenario(s, s1, state_path=d / "state.npz")
    prep = prepare(config.load("ellipse_robot", replay_overrides()))
    time = prep.samples.time
    u = played_input(load_schedule(s1), time, s.vehicle.wheelbase, str(s1))
    cam = config.load("ellipse_robot", {**TRUTH, **CAMERA})
    logs = []
    for k in (1, 2):
        t, pose = camera_log(cam, time, u, prep.samples.state[0], trial=k)
        log = write_log(d / f"log{k}.csv", t, pose)
        logs.append(load_trial(log, s1, 0.06, s.vehicle.wheelbase))
    return s, logs


def test_standard_error_falls_as_inverse_root_of_the_logged_seconds(first_schedule_logs):
    """Theory (least squares, independent camera noise): a second log of the same schedule
    adds the same information J'J, so var = s^2 (J'J)^-1 halves and s.e. ~ T^-1/2 in the
    logged seconds T: b = ln(se_10 / se_20) / ln 2 = 0.5 (SECONDS_EXPONENT). Tolerance
    0.1: s, the residual's RMS over the camera's, is estimated from ~480 residuals per
    10 s log (relative s.d. 1 / sqrt(2 x 480) = 3 %), and the two fits' J are taken at
    their own solutions; 3 % on the ratio is 0.045 on b, so 0.1 is 2.2 s.d. Measured
    (seeds as here): motor_kv 0.51, steering_trim 0.48; bench/fit_car_seconds.py gives
    0.50 for both over 28, 56 and 112 s."""
    scenario, (log1, log2) = first_schedule_logs
    one = [truncated(log1, 10.0)]
    two = [*one, truncated(log2, 10.0)]
    keys = ("motor_kv", "steering_trim")
    b = fit_car(scenario, two, candidates=keys)
    a = fit_car(scenario, one, candidates=keys, targets={k: b.estimate(k).stderr for k in keys})
    # whole 60 ms periods: 166 of them, 9.96 s
    assert a.seconds == pytest.approx(9.96) and b.seconds == pytest.approx(2 * a.seconds)
    assert SECONDS_EXPONENT == 0.5
    for key in keys:
        se_a, se_b = a.estimate(key).stderr, b.estimate(key).stderr
        exponent = np.log(se_a / se_b) / np.log(2.0)
        assert abs(exponent - 0.5) < 0.1, (key, exponent)
        # the report's rule: the s.e. the 2 logs gave, from the 1 log's own, takes
        # T_a (se_a / se_b)^2 s: T_b within 2^(2 x 0.1) - 1 = 15 % (the exponent's tolerance)
        assert a.seconds_for(key) == pytest.approx(b.seconds, rel=0.15)
        # the default target (TARGET_SHIFT rule): the key changed by it moves the twin's
        # poses on the log by 1 cm RMS once the start pose is refitted (sim.lab.fit_car.predict
        # on the twin's own frames). It is the linearised shift: at a tenth of the target,
        # 1 mm within 10 % for both (measured 0.95 and 1.00 mm); at the target itself for the
        # trim (a change of 0.0076 rad: measured 0.9993 cm), not for motor_kv, whose target
        # on 10 s of this circle is 42 % of its value (it moves the poses 0.67 cm)
        changes = {k: b.estimate(k).value for k in keys}
        target, source = b.targets[key]
        assert source == "1 cm"
        model = CarModel(scenario)
        own = dataclasses.replace(one[0], pose=_at_frames(one[0], model.play(one[0], changes)))
        for share in (0.1, 1.0) if key == "steering_trim" else (0.1,):
            moved = predict(model, {**changes, key: changes[key] + share * target}, own)
            assert moved["position_rms"] == pytest.approx(share * TARGET_SHIFT, rel=0.1), key


def test_newey_west_widens_the_standard_error_as_an_ar1_residual_says():
    """Newey and West (1987): the mean of an AR(1) series x_t = rho x_{t-1} + e_t has the
    long-run variance gamma_0 (1 + 2 sum_l w_l rho^l) / N with Bartlett weights w_l =
    1 - l / (L + 1), against gamma_0 / N for uncorrelated residuals: a one-column J of
    ones. rho = 0.5, N = 20000 frames in 2 logs of 10000 (L = floor(4 (100)^(2/9)) = 11
    each): ratio 1 + 2 sum_{l<=11} (1 - l/12) 0.5^l = 1 + 2 (0.9995 - 1.9941 / 12) = 2.667
    by hand (the untruncated (1 + rho) / (1 - rho) = 3 less the Bartlett weights' bias).
    Tolerance 10 %: a Bartlett estimate of the long-run variance has the relative variance
    (4/3) L / N (Andrews 1991), 2.7 % s.d. here, so 10 % is 3.7 s.d.; measured 2.759
    (+3.5 %) and, for white residuals, 1.024 (+2.4 %)."""
    rng = np.random.default_rng(7)
    n, rho = 10000, 0.5
    logs = []
    for _ in range(2):
        x = np.zeros(n)
        e = rng.normal(size=n)
        for t in range(1, n):
            x[t] = rho * x[t - 1] + e[t]
        logs.append(x)
    r = np.concatenate(logs)
    J = np.ones((2 * n, 1))
    nw = newey_west_cov(J, r, [n, n], rows_per_frame=1)[0, 0]
    plain = float(r @ r) / (2 * n) / (2 * n)
    L = 11
    assert int(4 * (n / 100) ** (2 / 9)) == L
    expected = 1 + 2 * sum((1 - lag / (L + 1)) * rho**lag for lag in range(1, L + 1))
    assert expected == pytest.approx(2.667, abs=1e-3)
    assert nw / plain == pytest.approx(expected, rel=0.10)
    # white residuals: no widening beyond sampling (the same tolerance)
    white = rng.normal(size=2 * n)
    nw_white = newey_west_cov(J, white, [n, n], rows_per_frame=1)[0, 0]
    assert nw_white / (float(white @ white) / (2 * n) ** 2) == pytest.approx(1.0, rel=0.10)
