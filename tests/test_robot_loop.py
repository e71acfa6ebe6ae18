"""The real-robot loop through files (sim/lab/robot_loop.py, `jetracer-ilc learn` / `replay`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilc.errors import JetracerError
from sim.lab.robot_loop import (
    FeedforwardPart,
    learn_scenario,
    limited_schedule,
    load_log,
    replay_overrides,
    resample_log,
    with_schedule,
    write_log,
)
from sim.robots.vehicle import VehicleParams
from sim.run.experiment import run_experiment
from sim.run.runner import execute, prepare
from sim.run.schedule import load_schedule
from sim.scenario import config

N_TRIALS = 3


@pytest.mark.slow
def test_file_loop_gives_the_in_loop_trials_of_the_feedforward_part(tmp_path):
    """The MuJoCo car stands in for the robot: each schedule `learn` writes is played open
    loop by `replay` (a run directory), its pose written as the camera's log (theta wrapped
    to (-pi, pi]) and fed back to `learn`. The same law's feedforward part run in the
    simulated loop must give the same trials: both apply u_{k+1} = C_{k+1}(t, x_k(t))."""
    scenario = config.load("ellipse_robot", {"ilc.trials": N_TRIALS})
    prep = prepare(scenario)
    ref = prep.samples
    in_loop = run_experiment(
        prep.plant, FeedforwardPart(prep.law), ref.time, ref.state, prep.first_input, N_TRIALS
    )
    assert in_loop.status != "failed"

    replay_scenario = config.load("ellipse_robot", replay_overrides())
    log, states = None, []
    for k in range(1, N_TRIALS + 1):
        sched = tmp_path / f"schedule_{k}.csv"
        res = learn_scenario(scenario, sched, trial_log=log)
        assert res.next_trial == k and res.saturated == 0
        prep_k, extra = with_schedule(prepare(replay_scenario), sched)
        summary = execute(prep_k, tmp_path / f"run_{k}", recording=False, figures=False,
                          extra=extra)  # fmt: skip
        assert summary["replayed_schedule"]["file"] == str(sched.resolve())
        with np.load(tmp_path / f"run_{k}" / "trials.npz") as z:
            states.append(z["state"][0])
        log = write_log(tmp_path / f"log_{k}.csv", ref.time, states[-1])

    file_loop = np.stack(states)
    in_loop_state = np.stack([t.state for t in in_loop.trials])
    # The loop learns: trial 3 tracks better than trial 1 (else the comparison is empty).
    pos = np.sqrt(np.mean(np.sum((file_loop[:, :, :2] - ref.state[None, :, :2]) ** 2, 2), 1))
    assert pos[-1] < 0.8 * pos[0]
    # Trial 1 plays the same u_1: bit for bit. Later trials differ only by rounding: the
    # schedule is stored as (v, delta) and turned back into omega = v tan(delta) / L, and
    # theta goes through the camera's wrap and learn's unwrap (each about 1e-16 relative).
    np.testing.assert_array_equal(file_loop[0], in_loop_state[0])
    # Measured: largest difference 1.1e-14 m (trial 3; 4.4e-15 in trial 2), so rounding
    # grows through the contact dynamics by about 10x a trial; 1e-13 leaves one more such
    # step and is still 10 orders below the 1 mm that would show a different law.
    np.testing.assert_allclose(file_loop, in_loop_state, rtol=0, atol=1e-13)


def test_log_resampled_from_the_cameras_rate_with_gaps():
    """A circle of radius R = 1 m at omega = 0.5 rad/s logged at 25 Hz with frames missing
    and theta wrapped: linear interpolation errs by at most h^2 / 8 max|f''| per channel
    (h the longest frame spacing; x'' = -R omega^2 cos, so max|x''| = R omega^2; theta is
    linear in t and interpolates exactly)."""
    R, w = 1.0, 0.5
    t_log = np.arange(0.0, 10.01, 0.04)
    keep = np.ones(len(t_log), bool)
    keep[50:54] = False  # a 0.2 s gap
    keep[200] = False
    t_log = t_log[keep]
    theta = math.pi / 2 + w * t_log
    pose = np.column_stack([R * np.cos(w * t_log), R * np.sin(w * t_log), theta])
    pose[:, 2] = np.arctan2(np.sin(theta), np.cos(theta))  # as a camera reports it
    time = np.arange(0.0, 10.0 + 1e-9, 0.06)
    out = resample_log(t_log, pose, time, theta0=math.pi / 2 + 2 * math.pi)
    h = np.max(np.diff(t_log))
    bound = h**2 / 8 * R * w**2
    exact = np.column_stack([R * np.cos(w * time), R * np.sin(w * time)])
    assert np.max(np.abs(out[:, :2] - exact)) <= bound
    # theta on the reference's branch (theta0 = pi/2 + 2 pi), continuous through the wraps.
    np.testing.assert_allclose(out[:, 2], math.pi / 2 + 2 * math.pi + w * time, atol=1e-12)


@pytest.mark.parametrize(
    ("t_log", "match"),
    [
        (np.arange(0.0, 5.0, 0.05), "covers"),  # the log stops 1 s early
        (np.r_[np.arange(0.0, 2.0, 0.05), np.arange(2.5, 6.01, 0.05)], "no frame from"),
    ],
)
def test_log_that_does_not_cover_the_trial_is_refused(t_log, match):
    pose = np.zeros((len(t_log), 3))
    with pytest.raises(JetracerError, match=match):
        resample_log(t_log, pose, np.arange(0.0, 6.0 + 1e-9, 0.06), 0.0, max_gap=0.3)


def test_schedule_for_the_robot_is_within_the_limits():
    """A learned input beyond the limits is clipped: v to v_max, the steering angle
    arctan(omega L / v) to delta_max (eq. 25)."""
    veh = VehicleParams()
    u = np.array([[3.0, 0.0], [1.0, 100.0], [1.0, -100.0], [0.5, 1.0]])
    s = limited_schedule(np.arange(4) * 0.06, u, veh)
    np.testing.assert_array_equal(s.v, [2.5, 1.0, 1.0, 0.5])
    np.testing.assert_allclose(s.delta[1:3], [veh.delta_max, -veh.delta_max], rtol=1e-14)
    # In the limits: unchanged, delta = arctan(1.0 * 0.15 / 0.5).
    np.testing.assert_allclose(s.delta[3], math.atan(0.3), rtol=1e-14)


def _kinematic_loop_start(tmp_path):
    """learn's first turn on ellipse_slow (in process, through the files), and a log of
    trial 1 in which the reference itself stands in for the car's path."""
    from sim.scenario.references import build_reference

    scenario = config.load("ellipse_slow")
    out = tmp_path / "s1.csv"
    learn_scenario(scenario, out)
    sched = load_schedule(out)
    log = tmp_path / "log1.csv"
    write_log(log, sched.time, build_reference(scenario.reference).sample(sched.time).state)
    return out, log


def test_learn_cli_goes_on_from_its_state_and_refuses_mixups(tmp_path, cli):
    s1, log = _kinematic_loop_start(tmp_path)
    proc = cli("learn", "ellipse_slow", "--trial", str(log), "--schedule", str(s1),
               "--out", str(tmp_path / "s2.csv"))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "schedule of trial 2" in proc.stdout
    # Feeding the same log again, claiming another schedule was played, or another
    # scenario's state: errors, nothing written.
    other = tmp_path / "other_log.csv"
    other.write_text(log.read_text() + "\n")  # the same frames, other bytes
    slow = config.load("ellipse_slow")
    for scenario, trial_log, played, match in (
        (slow, log, None, "already learned from"),
        (slow, other, s1, "is not the schedule of trial 2"),
        (config.load("ellipse"), other, None, "another scenario"),
    ):
        with pytest.raises(JetracerError, match=match):
            learn_scenario(scenario, tmp_path / "s3.csv", trial_log=trial_log, played=played)
        assert not (tmp_path / "s3.csv").exists()


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("t,x,y\n0,0,0\n1,0,0\n", "missing theta"),
        ("t,x,y,theta\n0,0,0,0\n0.1,a,0,0\n", "must be a number"),
        ("t,x,y,theta\n0,0,0,0\n0,0,0,0\n", "t must increase"),
        ("t,x,y,theta\n0,0,0,0\n0.1,nan,0,0\n", "non-finite"),
        ("t,x,y,theta\n0,0,0,0\n", "at least two rows"),
        (b"t,x,y,theta\n\xff\xfe\n", "not a UTF-8"),
    ],
)
def test_bad_log_is_refused_before_anything_is_written(tmp_path, content, match):
    _kinematic_loop_start(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    log = tmp_path / "bad.csv"
    log.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(JetracerError, match=match):
        learn_scenario(config.load("ellipse_slow"), tmp_path / "s2.csv", trial_log=log)
    log.unlink()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_bad_log_on_the_cli_is_one_line_and_exit_2(tmp_path, cli):
    _kinematic_loop_start(tmp_path)
    log = tmp_path / "bad.csv"
    log.write_text("t,x,y\n0,0,0\n1,0,0\n")
    proc = cli("learn", "ellipse_slow", "--trial", str(log), "--out", str(tmp_path / "s2.csv"))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "missing theta" in proc.stderr and not (tmp_path / "s2.csv").exists()


def test_load_log_ignores_extra_columns(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text("frame,t,x,y,theta,quality\n1,0,1,2,0.5,9\n2,0.1,1.5,2,0.5,9\n")
    t, pose = load_log(p)
    np.testing.assert_array_equal(t, [0.0, 0.1])
    np.testing.assert_array_equal(pose, [[1, 2, 0.5], [1.5, 2, 0.5]])


def test_replay_cli_writes_a_run_directory(tmp_path, cli):
    s1, _ = _kinematic_loop_start(tmp_path)
    out = tmp_path / "run"
    proc = cli("replay", str(s1), "--scenario", "ellipse_slow", "--plant", "kinematic",
               "--no-recording", "--no-figures", "--out", str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (out / "summary.json").is_file() and (out / "trials.npz").is_file()
    bad = tmp_path / "bad.csv"
    bad.write_text("t,v\n0,1\n")
    with pytest.raises(JetracerError, match="needs numeric columns t, v, delta"):
        with_schedule(prepare(config.load("ellipse_slow", replay_overrides())), bad)


@pytest.mark.slow
def test_replay_log_is_the_trackers_log_through_the_scenarios_camera(tmp_path, cli):
    # Issue 23 item 5: `replay --log` writes the camera log alone, as a lab's tracker
    # writes it. Through ellipse_camera's camera (60 ms frames, 2 mm / 0.01 rad) dropping
    # 5 % of its frames: a row per frame that arrived, stamped at its capture instant m P,
    # about 5 % missing (467 frames: binomial std 1 %, so 2-8 %); the rows' scatter about
    # the true pose at those instants is the declared noise (~440 draws: 3.4 % sampling
    # error on a std, 12 % allowed); theta wrapped into (-pi, pi]. `learn` reads the file.
    from sim.api import read_run

    s1 = tmp_path / "s1.csv"
    learn_scenario(config.load("ellipse_robot"), s1)
    log, out = tmp_path / "log1.csv", tmp_path / "run"
    proc = cli("replay", str(s1), "--scenario", "ellipse_camera", "--set",
               "measurement.drop_rate=0.05", "--no-recording", "--no-figures",
               "--out", str(out), "--log", str(log))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    t, pose = load_log(log)
    run = read_run(out)
    n_frames = len(run.time)  # one frame captured per 60 ms control sample
    assert 0.92 * n_frames <= len(t) <= 0.98 * n_frames, (len(t), n_frames)
    j = np.rint(t / 0.06).astype(int)
    np.testing.assert_allclose(t, j * 0.06, rtol=0, atol=1e-12)
    true = run.extras["true_pose"][-1][j]
    d = pose - true
    d[:, 2] = np.angle(np.exp(1j * d[:, 2]))
    np.testing.assert_allclose(d[:, :2].std(axis=0), [0.002, 0.002], rtol=0.12)
    assert d[:, 2].std() == pytest.approx(0.01, rel=0.12)
    assert np.all(np.abs(pose[:, 2]) <= math.pi) and pose[:, 2].min() < 0 < pose[:, 2].max()
    res = learn_scenario(config.load("ellipse_robot"), tmp_path / "s2.csv", trial_log=log)
    assert res.next_trial == 2
    # an existing log is not overwritten; nothing is run
    again = cli("replay", str(s1), "--scenario", "ellipse_camera", "--out",
                str(tmp_path / "run2"), "--log", str(log))  # fmt: skip
    assert again.returncode == 2 and "exists" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1 and not (tmp_path / "run2").exists()
