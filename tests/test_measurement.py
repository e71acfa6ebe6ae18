"""The camera measurement (issue 6, sim/robots/measurement.py): frames every period, latency,
zero-order hold of frames, seeded noise; the wrapped plant's pose exactly when all is off."""

import math

import numpy as np
import pytest
from scipy.stats import chi2

from ilc.errors import JetracerError
from ilc.update import DLRPLaw, FeedforwardController, GainSchedule
from sim.robots.kinematic import KinematicPlant
from sim.robots.measurement import MeasuredPlant, MeasurementParams
from sim.robots.params import PlantParams
from sim.run import build
from sim.run.experiment import run_experiment, run_trial
from sim.scenario import config

DT = 0.02


def _kinematic(**kw) -> KinematicPlant:
    return KinematicPlant(params=PlantParams(control_period=DT, integrator="fixed", **kw))


def _drive(plant, u, n: int, pose0=(0.0, 0.0, 0.0), trial: int = 1):
    """Measured poses (n+1, 3), true poses (n+1, 3), extras of every step."""
    res = [plant.reset(np.array(pose0), trial)]
    res += [plant.step(np.asarray(u(j * DT), float)) for j in range(n)]
    meas = np.array([r.pose for r in res])
    true = np.array([r.extras.get("true_pose", r.pose) for r in res])
    return meas, true, [r.extras for r in res]


@pytest.mark.parametrize("latency", [0.1, 0.07, 0.0])
@pytest.mark.parametrize("period", [0.06, 0.05])
def test_latency_shifts_the_pose_by_v_tau_within_the_frame_hold(latency, period):
    v = 0.8  # m/s along x: x_true(t) = v t exactly (straight arcs)
    cam = MeasuredPlant(_kinematic(), MeasurementParams(period=period, latency=latency))
    meas, true, _ = _drive(cam, lambda t: (v, 0.0), 150)
    t = np.arange(151) * DT
    np.testing.assert_allclose(true[:, 0], v * t, rtol=0, atol=1e-12)
    # The frame seen at t_j was captured at c_j = P floor((t_j - tau) / P), shown from 0 on
    # (the car stands at pose0 before the trial): x_meas = v max(c_j, 0). A capture between
    # control samples (P = 0.05 s on a 0.02 s grid) is interpolated, exact on a line.
    capture = period * np.floor((t - latency) / period + 1e-9)
    np.testing.assert_allclose(meas[:, 0], v * np.maximum(capture, 0.0), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(meas[:, 1:], 0.0)
    # So once the first frame has arrived the lag is v tau plus the age of the held frame,
    # in [0, P): true - measured in [v tau, v (tau + P)).
    on = t >= latency
    lag = true[on, 0] - meas[on, 0]
    assert np.all(lag >= v * latency - 1e-12) and np.all(lag < v * (latency + period) - 1e-12)
    # The hold age (t_j - tau) mod P runs over the grid's residues: with P = 3 dt and tau a
    # whole number of samples, 0, dt, 2 dt in turn, mean dt = (P - dt) / 2.
    if abs(period - 3 * DT) < 1e-12 and abs(latency / DT - round(latency / DT)) < 1e-9:
        full = t >= latency + period
        ages = (true[full, 0] - meas[full, 0]) / v - latency
        n3 = 3 * (len(ages) // 3)  # whole hold cycles only
        assert np.mean(ages[:n3]) == pytest.approx((period - DT) / 2, abs=1e-12)


def _still_noise(n: int, trial: int = 1, seed: int = 0, **kw) -> np.ndarray:
    """Measured minus true pose of a car standing still for n control periods."""
    cam = MeasuredPlant(_kinematic(), MeasurementParams(**kw), seed=seed)
    meas, true, _ = _drive(cam, lambda t: (0.0, 0.0), n, pose0=(1.0, -2.0, 0.5), trial=trial)
    return meas - true


def _assert_std(samples: np.ndarray, sigma: float) -> None:
    """Sample std against sigma: (N-1) s^2 / sigma^2 ~ chi-square(N-1) for N iid normal
    draws; the bounds leave a 1e-6 chance each side for a correct generator (the draw is
    seeded, so the test is deterministic; the bounds say how close is close), which for
    N = 3000 is about +-9 percent on s^2. The mean within 5 sigma / sqrt(N)."""
    n = len(samples)
    stat = (n - 1) * np.var(samples, ddof=1) / sigma**2
    assert chi2.ppf(1e-6, n - 1) < stat < chi2.isf(1e-6, n - 1), (stat, n)
    assert abs(np.mean(samples)) < 5 * sigma / math.sqrt(n)


def test_noise_has_the_stated_std():
    sx, st = 0.004, 0.02  # m, rad: a few pixels of an overhead camera, ~1 deg
    d = _still_noise(3000, period=DT, noise_xy=sx, noise_theta=st)[1:]
    _assert_std(d[:, 0], sx)
    _assert_std(d[:, 1], sx)
    _assert_std(d[:, 2], st)
    # x and y independent: correlation within 5 / sqrt(N) of 0.
    assert abs(np.corrcoef(d[:, 0], d[:, 1])[0, 1]) < 5 / math.sqrt(len(d))


def test_noise_is_per_frame_and_held_with_it():
    # P = 3 dt: each frame (and its noise) is seen for three control periods.
    d = _still_noise(3000, period=3 * DT, noise_xy=0.004, noise_theta=0.02)
    frames = np.arange(len(d)) // 3
    for m in range(len(d) // 3):
        block = d[frames == m]
        np.testing.assert_array_equal(block, np.broadcast_to(block[0], block.shape))
    per_frame = d[::3]
    _assert_std(per_frame[:, 0], 0.004)
    _assert_std(per_frame[:, 2], 0.02)


def test_noise_is_deterministic_per_seed_and_differs_between_trials():
    kw = {"period": DT, "noise_xy": 0.01, "noise_theta": 0.01}
    a = _still_noise(200, trial=1, seed=7, **kw)
    np.testing.assert_array_equal(a, _still_noise(200, trial=1, seed=7, **kw))
    assert not np.any(a == _still_noise(200, trial=2, seed=7, **kw))
    assert not np.any(a == _still_noise(200, trial=1, seed=8, **kw))
    # Resetting the same plant to the same trial replays the same noise.
    cam = MeasuredPlant(_kinematic(), MeasurementParams(**kw), seed=7)
    first = _drive(cam, lambda t: (0.0, 0.0), 50, trial=3)[0]
    _drive(cam, lambda t: (0.0, 0.0), 50, trial=4)
    np.testing.assert_array_equal(first, _drive(cam, lambda t: (0.0, 0.0), 50, trial=3)[0])


def test_all_off_gives_the_wrapped_plants_pose_exactly():
    def u(t):  # the ellipse's first trial turning into a sharper, limited turn
        return (1.0, 1.0 + 3.0 * math.sin(t))

    plain = _kinematic(limits=True)
    cam = MeasuredPlant(_kinematic(limits=True), MeasurementParams(period=DT))
    meas, true, extras = _drive(cam, u, 300, pose0=(2.0, 0.5, 1.0))
    ref, _, ref_extras = _drive(plain, u, 300, pose0=(2.0, 0.5, 1.0))
    np.testing.assert_array_equal(meas, ref)
    np.testing.assert_array_equal(true, ref)
    # The wrapped plant's extras are kept, "true_pose", "seen_pose" and the tracker's log
    # "camera_pose" added, the same names every step.
    names = {"delta", "true_pose", "seen_pose", "camera_pose", "camera_frame"}
    assert all(set(e) == names for e in extras)
    np.testing.assert_array_equal([e["delta"] for e in extras], [e["delta"] for e in ref_extras])


def test_run_trial_uses_the_camera_even_on_an_rk45_plant():
    # The wrapper hides `simulate`, so the loop steps it (the robot's sampled loop).
    time = np.arange(100) * DT
    ref = np.column_stack([time, np.zeros_like(time), np.zeros_like(time)])
    cam = MeasuredPlant(KinematicPlant(), MeasurementParams(latency=0.1))
    assert cam.params.integrator == "rk45" and not hasattr(cam, "simulate")
    straight = FeedforwardController(time, np.tile([1.0, 0.0], (100, 1)))
    trial = run_trial(cam, straight, time, ref)
    np.testing.assert_allclose(trial.extras["true_pose"][:, 0], time, atol=1e-12)
    # The state the loop stored (and the error it learns from) is the camera's: x of the
    # frame captured at 0.06 floor((t - 0.1) / 0.06).
    capture = np.maximum(0.06 * np.floor((time - 0.1) / 0.06 + 1e-9), 0.0)
    np.testing.assert_allclose(trial.state[:, 0], capture, atol=1e-12)
    np.testing.assert_allclose(trial.error[:, 0], time - capture, atol=1e-12)


def test_experiment_learns_from_the_time_aligned_log_and_reports_both_poses():
    # Trial 1 drives the reference exactly (x = t at 1 m/s). The controller saw the pose
    # 0.1 s late and held over 0.06 s frames (kept as seen_pose); the trial the law learns
    # from and the measured metrics are the tracker's log at the capture times, frames every
    # third sample, linearly interpolated between them: exact on a line, so the measured
    # error is 0 like the true one, and the late pose's lag v (t - c_j) stays out of it.
    time = np.arange(100) * DT
    ref = np.column_stack([time, np.zeros_like(time), np.zeros_like(time)])
    cam = MeasuredPlant(_kinematic(), MeasurementParams(latency=0.1))
    law = DLRPLaw(GainSchedule(np.zeros((2, 3)), np.zeros((2, 3))))
    res = run_experiment(cam, law, time, ref, np.tile([1.0, 0.0], (100, 1)), n_trials=1)
    m, trial = res.metrics[0], res.trials[0]
    assert m["rms_position_error_true"] < 1e-12 and m["rms_error_true"] < 1e-12
    assert m["rms_position_error"] < 1e-12
    capture = np.maximum(0.06 * np.floor((time - 0.1) / 0.06 + 1e-9), 0.0)
    np.testing.assert_allclose(trial.extras["seen_pose"][:, 0], capture, atol=1e-12)
    np.testing.assert_allclose(trial.state[:, 0], time, atol=1e-12)
    # the log has a frame at every third sample only (P = 3 dt)
    logged = trial.extras["camera_frame"] == 1.0
    np.testing.assert_array_equal(logged, np.arange(100) % 3 == 0)
    assert res.extras["status_metric"] == "rms_error_true"
    assert "learning_rms_error" not in m  # in the loop the learned trial is the reported one
    plain = run_experiment(_kinematic(), law, time, ref, np.tile([1.0, 0.0], (100, 1)), 1)
    assert "rms_position_error_true" not in plain.metrics[0]
    assert plain.extras["status_metric"] == "rms_error"


def test_scenario_measurement_section():
    s = config.load(
        "ellipse",
        {
            "seed": 3,
            "plant.integrator": "fixed",
            "measurement.enabled": True,
            "measurement.noise_xy": 0.002,
            "measurement.latency": 0.1,
        },
    )
    plant = build.plant(s)
    assert isinstance(plant, MeasuredPlant)
    assert plant.measurement == MeasurementParams(True, 0.06, 0.002, 0.0, 0.1)
    assert plant.seed == 3
    off = config.load("ellipse")
    assert not isinstance(build.plant(off), MeasuredPlant)


@pytest.mark.parametrize(
    "over, match",
    [
        ({"measurement.noise_xy": -0.1}, "measurement.noise_xy must lie in"),
        ({"measurement.latency": -0.01}, "measurement.latency must be >= 0"),
        (
            {"measurement.enabled": True, "measurement.period": 0.01},
            "measurement.period must be >= plant.control_period",
        ),
        ({"measurement.enabled": True}, "plant.integrator = 'fixed'"),
        ({"measurement.enabled": "yes"}, "measurement.enabled must be true or false"),
        ({"measurement.perod": 0.05}, "unknown key 'measurement.perod'"),
    ],
)
def test_bad_measurement_values_name_the_key(over, match):
    with pytest.raises(JetracerError, match=match):
        config.load("ellipse", over)


def test_lost_frames_are_seeded_per_frame_and_the_rig_holds_the_last_one():
    # A car standing still at pose0, a frame every sample, 30 % of them lost. Each frame is
    # lost on its own draw: over N = 3000 frames the count of lost ones is binomial(N, 0.3),
    # within 5 standard deviations of N p (a 6e-7 chance each side for a correct draw).
    kw = {"period": DT, "noise_xy": 0.004, "noise_theta": 0.02}
    n = 3000
    cam = MeasuredPlant(_kinematic(), MeasurementParams(**kw, drop_rate=0.3), seed=5)
    meas, true, extras = _drive(cam, lambda t: (0.0, 0.0), n, pose0=(1.0, -2.0, 0.5))
    log = np.array([e["camera_pose"] for e in extras])
    lost = np.array([e["camera_frame"] for e in extras]) == 0.0
    sd = math.sqrt(n * 0.3 * 0.7)
    assert abs(lost.sum() - 0.3 * (n + 1)) < 5 * sd, lost.sum()
    # The frames that arrive carry the same noise as without losses (their own stream).
    full = MeasuredPlant(_kinematic(), MeasurementParams(**kw), seed=5)
    meas_full, _, extras_full = _drive(full, lambda t: (0.0, 0.0), n, pose0=(1.0, -2.0, 0.5))
    log_full = np.array([e["camera_pose"] for e in extras_full])
    np.testing.assert_array_equal(log[~lost], log_full[~lost])
    # With latency 0 the controller sees frame j at t_j, or the newest frame before it that
    # arrived (before any, the start pose the rig placed the car at): the log filled forward.
    idx = np.where(~lost, np.arange(n + 1), -1)
    last = np.maximum.accumulate(idx)
    start = np.array([1.0, -2.0, 0.5])
    filled = np.where((last >= 0)[:, None], log[np.maximum(last, 0)], start)
    np.testing.assert_array_equal(meas, filled)
    # The same seed gives the same losses; another trial others.
    again = MeasuredPlant(_kinematic(), MeasurementParams(**kw, drop_rate=0.3), seed=5)
    np.testing.assert_array_equal(
        _drive(again, lambda t: (0.0, 0.0), n, pose0=(1.0, -2.0, 0.5))[0], meas
    )
    other = _drive(again, lambda t: (0.0, 0.0), n, pose0=(1.0, -2.0, 0.5), trial=2)[2]
    lost2 = np.array([e["camera_frame"] for e in other]) == 0.0
    assert (lost2 != lost).sum() > 0.3 * n  # independent draws: 42 % differ on average


def test_theta_is_reported_wrapped_and_the_rig_unwraps_it():
    # Three turns on a circle (omega = 2 rad/s for 9.4 s): the tracker's theta stays in
    # (-pi, pi]; the pose the controller sees and the log the law learns from are the true
    # heading, continuous, to the arcs' rounding (noise off, latency 0, a frame per sample).
    n = 470
    cam = MeasuredPlant(_kinematic(), MeasurementParams(period=DT))
    meas, true, extras = _drive(cam, lambda t: (0.5, 2.0), n, pose0=(0.0, 0.0, 3.0))
    log = np.array([e["camera_pose"] for e in extras])
    assert np.all(log[:, 2] > -math.pi) and np.all(log[:, 2] <= math.pi)
    assert true[-1, 2] > 3.0 + 6 * math.pi - 0.5  # three whole turns
    np.testing.assert_allclose(meas, true, rtol=0, atol=1e-12)
    from sim.robots.measurement import camera_log_pose

    frames = np.array([e["camera_frame"] for e in extras])
    assert np.all(frames == 1.0)
    np.testing.assert_allclose(camera_log_pose(log, frames, true[0]), true, rtol=0, atol=1e-12)
    # theta = "continuous" reports it as it is
    plain = MeasuredPlant(_kinematic(), MeasurementParams(period=DT, theta="continuous"))
    _, _, ex = _drive(plain, lambda t: (0.5, 2.0), n, pose0=(0.0, 0.0, 3.0))
    np.testing.assert_array_equal(np.array([e["camera_pose"] for e in ex]), true)


def test_summary_names_the_poses_and_what_dlrp_derived_from_the_camera():
    # summary.json's and the recording's `setup` (sim.run.runner.setup): which pose each metric
    # family is on, the status metric, and the Q-filter cutoff 1 / (8 P) = 1 / 0.48 Hz
    # (ilc/options.py eq. C) for 60 ms frames with noise.
    from sim.run.runner import prepare, setup

    over = {
        "plant.integrator": "fixed",
        "plant.control_period": 0.06,
        "ilc.gains": "paper",
        "measurement.enabled": True,
        "measurement.noise_xy": 0.002,
    }
    su = setup(prepare(config.load("ellipse", over)))
    assert su["metrics"]["status"] == "rms_error_true" and "true" in su["metrics"]
    assert su["camera_law"]["q_filter_cutoff_hz"] == pytest.approx(1 / 0.48, rel=1e-15)
    assert su["camera_law"]["noise_variance"] == pytest.approx([8e-6, 0.0], rel=1e-12)
    plain = setup(prepare(config.load("ellipse", {"ilc.gains": "paper"})))
    assert plain["metrics"]["status"] == "rms_error" and plain["camera_law"] is None
    # without noise the camera asks for no filter: the paper's law
    quiet = prepare(config.load("ellipse", {**over, "measurement.noise_xy": 0.0}))
    assert quiet.law.options.q_filter_cutoff_hz is None
