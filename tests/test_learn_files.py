"""`learn`'s files under faults and mistakes (issue 28: an output path equal to an input,
a kill at any point of the file loop), a learner that settles on its best trial (issue 28),
and a schedule played on a plant with another control period (issue 23 item 4)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ilc.errors import JetracerError
from sim.lab.robot_loop import (
    LoopState,
    learn_scenario,
    played_input,
    replay_overrides,
    with_schedule,
    write_log,
)
from sim.run.runner import prepare, run_prepared
from sim.run.schedule import Schedule, load_schedule
from sim.scenario import config


def _start(folder):
    """learn's first turn on ellipse_slow and a log of trial 1 in which the reference
    stands in for the car's path (as tests/test_robot_loop.py does)."""
    from sim.scenario.references import build_reference

    scenario = config.load("ellipse_slow")
    learn_scenario(scenario, folder / "s1.csv")
    sched = load_schedule(folder / "s1.csv")
    log = folder / "log1.csv"
    write_log(log, sched.time, build_reference(scenario.reference).sample(sched.time).state)
    return folder / "s1.csv", log


def _snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_output_equal_to_an_input_is_refused_on_the_cli(tmp_path, cli):
    """`learn ... --trial log.csv --out log.csv` (issue 28): the lab's logged trial is
    not overwritten by the next schedule: one line, exit 2, every file as it was."""
    _start(tmp_path)
    before = _snapshot(tmp_path)
    log = str(tmp_path / "log1.csv")
    proc = cli("learn", "ellipse_slow", "--trial", log, "--out", log)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "would overwrite that input" in proc.stderr
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize(
    ("out", "state", "played", "match"),
    [
        ("s1.csv", None, "s1.csv", "--out .* is the --schedule input"),
        ("s2.csv", "log1.csv", None, "the state file .* is the --trial input"),
        ("learn_state.npz", None, None, "is the state file"),
        ("sub/../log1.csv", None, None, "--out .* is the --trial input"),  # spelt otherwise
    ],
)
def test_output_equal_to_an_input_is_refused(tmp_path, out, state, played, match):
    """The schedule that was played and the state are inputs too; nothing is written."""
    _start(tmp_path)
    (tmp_path / "sub").mkdir()
    before = _snapshot(tmp_path)
    with pytest.raises(JetracerError, match=match):
        learn_scenario(
            config.load("ellipse_slow"),
            tmp_path / out,
            trial_log=tmp_path / "log1.csv",
            played=None if played is None else tmp_path / played,
            state_path=None if state is None else tmp_path / state,
        )
    assert _snapshot(tmp_path) == before


def test_output_over_the_played_schedule_is_refused(tmp_path, cli):
    """Without --schedule, --out naming the schedule the state says was played (the lab's
    record of trial 1) is refused too: the state knows its SHA-256."""
    _start(tmp_path)
    before = _snapshot(tmp_path)
    proc = cli("learn", "ellipse_slow", "--trial", str(tmp_path / "log1.csv"),
               "--out", str(tmp_path / "s1.csv"))  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "holds the schedule of trial 1" in proc.stderr
    assert _snapshot(tmp_path) == before


def _state_of(folder):
    s = LoopState.load(folder / "learn_state.npz")
    return s.trial, s.learned.tobytes(), s.schedule_sha, s.logs


def _turn(folder):
    return [sys.executable, "-m", "scenarios", "learn", "ellipse_slow",
            "--trial", str(folder / "log1.csv"), "--out", str(folder / "s2.csv")]  # fmt: skip


def test_a_kill_at_random_points_loses_at_most_the_turn(tmp_path):
    """SIGKILL to `learn` at seeded random times over its run: afterwards the schedule is
    absent or the finished turn's, the state the old one or the finished turn's (each file
    whole), and a rerun of the turn (if the state is old) gives the finished turn's files."""
    base = tmp_path / "base"
    base.mkdir()
    _start(base)
    old = _state_of(base)
    done = tmp_path / "done"
    shutil.copytree(base, done)
    t0 = time.monotonic()
    subprocess.run(_turn(done), check=True, capture_output=True)
    wall = time.monotonic() - t0
    new, new_sched = _state_of(done), (done / "s2.csv").read_bytes()
    rng = np.random.default_rng(23)
    for i, delay in enumerate(rng.uniform(0.0, wall, 4)):
        work = tmp_path / f"kill{i}"
        shutil.copytree(base, work)
        proc = subprocess.Popen(_turn(work), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        state = _state_of(work)  # loads: whole, hash intact
        assert state in (old, new)
        sched = work / "s2.csv"
        assert not sched.exists() or sched.read_bytes() == new_sched
        if state == old:
            subprocess.run(_turn(work), check=True, capture_output=True)
        assert _state_of(work) == new and sched.read_bytes() == new_sched


@pytest.mark.parametrize("crash_at", [1, 2, 3])
def test_a_crash_between_the_writes_loses_at_most_the_turn(tmp_path, monkeypatch, crash_at):
    """Every point where the turn's files change (the renames: the schedule's temporary,
    the schedule, the state) interrupted in turn: the state is old or new, never torn, and
    a rerun finishes the turn with the same files as an uninterrupted one."""
    ref = tmp_path / "ref"
    ref.mkdir()
    _start(ref)
    learn_scenario(config.load("ellipse_slow"), ref / "s2.csv", trial_log=ref / "log1.csv")
    work = tmp_path / "work"
    work.mkdir()
    _start(work)
    old = _state_of(work)
    calls = {"n": 0}
    real = os.replace

    def replace(src, dst):
        calls["n"] += 1
        if calls["n"] == crash_at:
            raise KeyboardInterrupt  # as a kill: nothing after this point runs
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        learn_scenario(config.load("ellipse_slow"), work / "s2.csv", trial_log=work / "log1.csv")
    monkeypatch.setattr(os, "replace", real)
    assert _state_of(work) == old  # the state renames last: it is the commit
    assert sorted(p.name for p in work.iterdir()) in (
        ["learn_state.npz", "log1.csv", "s1.csv"],
        ["learn_state.npz", "log1.csv", "s1.csv", "s2.csv"],
    )  # no temporary left behind
    learn_scenario(config.load("ellipse_slow"), work / "s2.csv", trial_log=work / "log1.csv")
    assert _state_of(work) == _state_of(ref)
    assert (work / "s2.csv").read_bytes() == (ref / "s2.csv").read_bytes()


# ---------------------------------------------------------------------------------------
# A learner that cannot improve settles on its best trial (issue 28)

# docs/learning_at_speed.md's "run-up, wet tip (mu = 0.1)" row at paper speed: noilc_box's
# trust region returned to the best trial with half the step, was accepted, doubled back
# and was rejected again, forever (82.35 / 120.47 cm from trial 9 on).
WET_TIP = {
    "plant.kind": "mujoco",
    "reference.run_up": 1.0,
    "plant.patches": [{"x_min": -2.4, "x_max": -1.3, "y_min": -1.4, "y_max": -0.3,
                       "friction": 0.1}],
}  # fmt: skip


def test_wet_tip_at_paper_speed_settles_on_its_best_trial():
    """The trust region (ilc.model_ilc): a rejection halves the step and the step may not
    grow back past that until a new best; a rejection at the smallest step (1/16) leaves
    no step to try, so the law replays its best trial's commands from then on. On the
    deterministic car that trial comes back bit for bit, and the run says why it stopped."""
    prep, res = _run("ellipse", {**WET_TIP, "ilc.trials": 20})
    pos = np.array([m["rms_position_error"] for m in res.metrics])
    best = int(np.argmin(pos[:17]))  # 0-based
    assert res.status == "stalled"
    assert f"settled on trial {best + 1}" in res.reason, res.reason
    assert "smallest step 0.0625" in res.reason
    assert prep.law.settled is not None and prep.law.rejected_trials[-1] == 17
    for k in (17, 18, 19):  # trials 18-20 replay the best trial's commands: its trial
        # again, to the rounding of the commands' (v, delta) -> (v, omega) round trip
        # (measured 5.3e-15 m)
        np.testing.assert_allclose(res.trials[k].state, res.trials[best].state, atol=1e-12)
    # The cycle of the old rule is gone (it alternated 82.35 / 120.47 cm for ever). Measured:
    # best 12.02 cm at trial 12 (whole-trial RMS), from 109.7 cm at trial 1; the model's
    # restart at trial 2 (its own commands once identified) and the steps after it.
    np.testing.assert_allclose(pos[best], 0.1202, atol=5e-5)
    assert best + 1 == 12


def test_learn_says_the_law_settled(tmp_path):
    """The same wet tip through files: turn by turn the state carries the best trial and
    the step, so the file loop settles too and `learn` reports it (the trust region never
    acted when every turn built a fresh law)."""
    over = {**WET_TIP, "ilc.trials": 18}
    scenario = config.load("ellipse", over)
    replay = config.load("ellipse", {**over, **replay_overrides()})
    prep = prepare(replay)
    log, res = None, None
    for k in range(1, 19):
        sched = tmp_path / f"s{k}.csv"
        res = learn_scenario(scenario, sched, trial_log=log)
        trial = run_prepared(with_schedule(prep, sched)[0], keep_trials=True).trials[0]
        log = write_log(tmp_path / f"log{k}.csv", trial.time, trial.state)
    assert res.settled is not None and "settled on trial 12" in res.settled, res.settled


def _run(name, overrides):
    prep = prepare(config.load(name, overrides))
    return prep, run_prepared(prep)


# ---------------------------------------------------------------------------------------
# A schedule plays on any plant (issue 23 item 4)


def test_60ms_schedule_covers_a_finer_trial_grid():
    """Each row is held until the next, the last for the schedule's own period: a 60 ms
    schedule with rows at 0 .. T - 0.06 covers [0, T] and plays on a 20 ms grid, each row
    at the three grid samples of its period; one row fewer leaves 60 ms uncovered."""
    T = 1.2
    t = np.arange(0.0, T - 0.06 + 1e-9, 0.06)  # 0 .. 1.14 s, 20 rows
    sched = Schedule(t, 0.1 + np.arange(len(t)), np.zeros(len(t)))
    grid = np.arange(0.0, T + 1e-9, 0.02)  # 61 samples
    u = played_input(sched, grid, 0.15, "s.csv")  # L = 0.15 m
    np.testing.assert_array_equal(u[:-1, 0], np.repeat(sched.v, 3))
    assert u[-1, 0] == sched.v[-1]  # t = T (never applied under ZOH)
    short = Schedule(t[:-1], sched.v[:-1], sched.delta[:-1])
    with pytest.raises(Exception, match=r"covers 0.000..1.140 s .* lasts 0..1.200 s"):
        played_input(short, grid, 0.15, "s.csv")


def test_replay_of_a_60ms_schedule_on_the_kinematic_plant(tmp_path, cli):
    """The issue's case: learn's 60 ms schedule of ellipse_robot (T = 28 s, rows to
    27.96 s) replayed on the kinematic plant (20 ms control period) was refused."""
    learn_scenario(config.load("ellipse_robot"), tmp_path / "s1.csv")
    proc = cli("replay", str(tmp_path / "s1.csv"), "--plant", "kinematic", "--no-recording",
               "--no-figures", "--out", str(tmp_path / "run"))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with np.load(tmp_path / "run" / "trials.npz") as z:
        u, t = z["input"][0], z["time"]
    assert t[1] - t[0] == pytest.approx(0.02) and t[-1] == pytest.approx(28.0)
    rows = load_schedule(tmp_path / "s1.csv").inputs(config.load("ellipse_robot").vehicle.wheelbase)
    # 467 rows x 3 grid samples = 1401 = the grid's 1400 periods and its end sample
    np.testing.assert_array_equal(u, np.repeat(rows, 3, axis=0))


# ---------------------------------------------------------------------------------------
# Rehearsal before the lab (issue 23 item 5)


def test_rehearse_equals_the_turns_done_by_hand(tmp_path):
    """`rehearse` on the nominal car (ellipse_robot's own car as the robot, T = 12 s) is
    the turns a user does with `learn` and `replay`, the camera's log written from each
    replay's measured pose: the same schedules, logs and trials, bit for bit."""
    from scenarios.cli import main

    robot = tmp_path / "robot.toml"
    robot.write_text('base = "ellipse_robot"\nname = "robot"\n[reference]\nduration = 12.0\n')
    short = ["--set", "reference.duration=12"]
    off = ["--no-recording", "--no-figures"]
    assert main(["rehearse", "ellipse_robot", *short, "--robot", str(robot), "--trials", "3",
                 "--out", str(tmp_path / "reh"), *off]) == 0  # fmt: skip
    hand = tmp_path / "hand"
    hand.mkdir()
    log: list[str] = []
    for k in range(1, 4):
        sched = hand / f"schedule_{k}.csv"
        assert main(["learn", "ellipse_robot", *short, *log, "--out", str(sched)]) == 0
        run = hand / f"run_{k}"
        assert main(["replay", str(sched), "--scenario", str(robot), "--out", str(run), *off]) == 0
        with np.load(run / "trials.npz") as z:
            state, time_ = z["state"][0], z["time"]
        with np.load(tmp_path / "reh" / "trials.npz") as z:
            np.testing.assert_array_equal(z["state"][k - 1], state)
        loop = tmp_path / "reh" / "loop"
        assert (loop / sched.name).read_bytes() == sched.read_bytes()
        if k < 3:
            write_log(hand / f"log_{k}.csv", time_, state)
            assert (loop / f"log_{k}.csv").read_bytes() == (hand / f"log_{k}.csv").read_bytes()
            log = ["--trial", str(hand / f"log_{k}.csv")]


def test_rehearse_refuses_a_robot_with_another_trial(tmp_path, cli):
    """A robot scenario whose trial lasts otherwise cannot play the schedules: one line,
    exit 2, no run directory."""
    robot = tmp_path / "robot.toml"
    robot.write_text('base = "ellipse_robot"\nname = "robot"\n[reference]\nduration = 12.0\n')
    proc = cli("rehearse", "ellipse_robot", "--robot", str(robot), "--trials", "2",
               "--out", str(tmp_path / "reh"))  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "lasts 12 s, the scenario's 28 s" in proc.stderr
    assert not (tmp_path / "reh").exists()
