"""Faults a run must survive (issue 16): SIGTERM and SIGINT at any point, a second signal,
kill -9, a full disk, a read-only or file-shaped output folder and two runs into one
folder. What must hold: one line on stderr, exit 130 / 143 for a signal, summary.json
stating "interrupted", the recording closed (`rerun rrd verify` passes), nothing lost that
had finished, no temporaries left, and a killed recording never holding a trial that the
trial store lacks. Subprocesses only where a real signal is the point (two of them)."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import child_pids, wait_for_exit
from rerun.chunk import RrdReader

from scenarios import cli
from sim.recording import trial_path
from sim.run import rundir
from sim.run.rundir import LOCK_FILE, RunLock, load_summary, load_trials

REPO = Path(__file__).resolve().parent.parent
RERUN = Path(sys.executable).with_name("rerun")
# a small run: the paper's ellipse on the fixed-step kinematic plant, 0.05 s periods
SMALL = ["--set", "plant.integrator='fixed'", "--set", "plant.control_period=0.05"]


def _start(out: Path, *extra: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "scenarios", "run", "ellipse", "--trials", "400"]
    argv += [*SMALL, "--no-figures", "--out", str(out), *extra]
    return subprocess.Popen(argv, cwd=REPO, stderr=subprocess.PIPE, text=True)


def _wait_for_trials(out: Path, proc: subprocess.Popen, n: int, timeout: float = 120) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.stderr.read()}")
        try:
            if len(load_summary(out)["trials"]) >= n:
                return
        except Exception:  # noqa: BLE001 - not written yet
            pass
        time.sleep(0.05)
    raise AssertionError("run did not reach its trials in time")


def _recorded_trials(path: Path) -> set[int]:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*footer")
        ents = {str(c.entity_path) for c in RrdReader(path).stream().to_chunks()}
    return {k for k in range(1, 1000) if f"/signals/{trial_path(k)}" in ents}


def test_sigterm_mid_run_closes_everything(tmp_path):
    out = tmp_path / "run"
    proc = _start(out)
    _wait_for_trials(out, proc, 3)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 143, err
    assert err.splitlines()[-1] == (
        "jetracer-ilc: interrupted (SIGTERM); finished trials are kept"
    ), err
    assert "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    k = len(summary["trials"])
    assert k >= 3 and load_trials(out)["state"].shape[0] == k  # nothing finished is lost
    verify = subprocess.run(
        [RERUN, "rrd", "verify", str(out / "recording.rrd")], capture_output=True
    )
    assert verify.returncode == 0, verify.stderr  # the recording got its footer
    assert _recorded_trials(out / "recording.rrd") == set(range(1, k + 1))
    assert not list(out.rglob("*.tmp")) and not (out / LOCK_FILE).exists()


def test_sigkill_never_leaves_a_recorded_trial_the_store_lacks(tmp_path):
    # kill -9 of the run at a seeded random moment after trial 2: the store (what
    # summary.json and trials.npz report) is written before a trial is handed to the
    # recording's writer process, so whatever the recording holds, the store holds too.
    # The writer outlives the run: it reads the end of its input, writes every trial it
    # was handed and closes the file with its footer (`rrd verify` passes).
    out = tmp_path / "run"
    proc = _start(out)
    _wait_for_trials(out, proc, 2)
    time.sleep(float(np.random.default_rng(16).uniform(0.0, 0.5)))
    writers = child_pids(proc.pid)
    assert len(writers) == 1  # the recording's writer process
    proc.kill()
    proc.communicate(timeout=60)
    wait_for_exit(writers)
    stored = len(load_summary(out)["trials"])
    assert load_trials(out)["state"].shape[0] == stored >= 2
    verify = subprocess.run(
        [RERUN, "rrd", "verify", str(out / "recording.rrd")], capture_output=True
    )
    assert verify.returncode == 0, verify.stderr  # complete, footer included
    recorded = _recorded_trials(out / "recording.rrd")
    assert recorded <= set(range(1, stored + 1))
    # at most the trial the run was handing over when it died is missing
    assert recorded >= set(range(1, stored))


def test_second_signal_during_cleanup_is_ignored():
    handler = cli._Signals()
    with pytest.raises(cli.Interrupted) as exc:
        handler(signal.SIGINT, None)
    assert exc.value.signum == signal.SIGINT
    assert handler(signal.SIGINT, None) is None  # the second one: cleanup goes on
    assert handler(signal.SIGTERM, None) is None


def _run(out: Path, *extra: str) -> int:
    argv = ["run", "ellipse", "--trials", "3", "--quiet", "--no-figures", "--no-recording"]
    return cli.main([*argv, *SMALL, "--out", str(out), *extra])


def test_interrupt_in_process_is_one_line_and_130(tmp_path, monkeypatch, capsys):
    # Ctrl-C while trial 2 is written: summary "interrupted" with trial 1 kept
    real = rundir.TrialStore.append

    def append(self, k, trial, metrics):
        if k == 2:
            raise KeyboardInterrupt
        return real(self, k, trial, metrics)

    monkeypatch.setattr(rundir.TrialStore, "append", append)
    assert _run(tmp_path / "r") == 130
    err = capsys.readouterr().err.splitlines()  # (a run's first line says what it runs)
    assert err[-1] == "jetracer-ilc: interrupted (SIGINT); finished trials are kept"
    assert [line for line in err if line.startswith("jetracer-ilc:")] == err[-1:]
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "interrupted" and len(s["trials"]) == 1
    assert not list((tmp_path / "r").rglob("*.tmp"))


def test_disk_full_is_one_line_and_cleans_temporaries(tmp_path, monkeypatch, capsys):
    real = rundir.atomic_write

    def full(path, write, mode="w", durable=False):
        def failing(fh):
            write(fh)
            if Path(path).name == "trials.npz":  # the disk fills while consolidating
                raise OSError(errno.ENOSPC, "No space left on device", str(path))

        return real(path, failing, mode, durable)

    monkeypatch.setattr(rundir, "atomic_write", full)
    assert _run(tmp_path / "r") == 1
    err = capsys.readouterr().err.splitlines()
    assert [line for line in err if line.startswith("jetracer-ilc:")] == err[-1:], err
    assert "No space left on device" in err[-1] and "Traceback" not in "".join(err)
    assert not list((tmp_path / "r").rglob("*.tmp"))
    assert not (tmp_path / "r" / LOCK_FILE).exists()
    # every finished trial is still readable from the store
    assert load_trials(tmp_path / "r")["state"].shape[0] == 3


def test_two_runs_into_one_folder(tmp_path, capsys):
    out = tmp_path / "r"
    held = RunLock(out).acquire()  # another run owns the folder
    try:
        assert _run(out) == 2
        # refused before the run is prepared: the one line is all of stderr
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and f"pid {os.getpid()}" in err[0] and "in use" in err[0]
        assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]  # nothing written
    finally:
        held.release()
    assert _run(out) == 0  # free again


def test_read_only_or_file_shaped_out(tmp_path, monkeypatch, capsys):
    (tmp_path / "file").write_text("x")
    assert _run(tmp_path / "file") == 2
    assert _run(tmp_path / "file" / "below") == 2
    real_open = os.open

    def read_only(path, flags, *args):
        if str(path).endswith(LOCK_FILE):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real_open(path, flags, *args)

    monkeypatch.setattr(rundir.os, "open", read_only)
    assert _run(tmp_path / "ro") == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("jetracer")]
    assert len(err) == 3 and all(line.startswith("jetracer-ilc: error: ") for line in err)
    assert "Read-only file system" in err[2]
    assert not (tmp_path / "ro").exists()  # the folder it created is removed again


def test_ctrl_c_while_importing_is_one_line(tmp_path):
    # The first 0.3 s of a run are imports (numpy, scipy, the scenario; a Ctrl-C there
    # printed a 57-line traceback). Signal as soon as numpy is mapped into the process:
    # before that the interpreter itself is starting, which no program can handle.
    proc = _start(tmp_path / "run", "--quiet")
    maps = Path(f"/proc/{proc.pid}/maps")
    t0 = time.monotonic()
    while "_multiarray_umath" not in maps.read_text() and time.monotonic() - t0 < 60:
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130, err
    assert len(err.splitlines()) == 1 and "interrupted (SIGINT)" in err, err
    assert not (tmp_path / "run").exists() or not list((tmp_path / "run").rglob("*.tmp"))


def test_an_interrupt_waits_for_the_trial_to_reach_store_and_recording():
    """sim.run.runner.interrupts_deferred: a SIGTERM that comes while a finished trial goes to
    the store and to the recording is handed to the run's handler after both have it (the
    suite's SIGTERM test found a trial stored but missing from the recording); the handler
    then raises as it would have, once."""
    from sim.run.runner import interrupts_deferred

    seen: list[str] = []

    class Stop(Exception):
        pass

    def handler(signum, _frame):
        seen.append(f"handler {signum}")
        raise Stop

    old = signal.signal(signal.SIGTERM, handler)
    try:
        with pytest.raises(Stop):
            with interrupts_deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                os.kill(os.getpid(), signal.SIGTERM)  # a second one is not delivered twice
                time.sleep(0.01)  # the signal has arrived by now
                seen.append("store")
                seen.append("recording")
        assert seen == ["store", "recording", f"handler {int(signal.SIGTERM)}"]
        assert signal.getsignal(signal.SIGTERM) is handler  # the run's handler is back
    finally:
        signal.signal(signal.SIGTERM, old)
