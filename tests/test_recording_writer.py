"""The recording's writer process (sim/recording/writer.py): the same file as the Recorder in
the run's own process, a failure reported once at close, signals left to the run, and a
pre-started writer that is never used writing nothing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import wait_for_exit
from test_recording import MJCF, PROPERTIES, _canonical, _experiment

from ilc.errors import JetracerError
from sim.recording import Recorder
from sim.recording.writer import RecorderProcess

REPO = Path(__file__).resolve().parents[1]


def _record(cls, path: Path, samples, result) -> None:
    rec = cls(path, "same-run", PROPERTIES, samples, len(result.trials), MJCF)
    for k, (trial, m) in enumerate(zip(result.trials, result.metrics, strict=True), start=1):
        rec.log_trial(k, trial, m)
    rec.close()


def test_the_writer_process_writes_the_file_the_run_would(tmp_path):
    # The writer runs the same Recorder on what it is sent (pickled, so bit-exact arrays):
    # every entity's rows are those of the file written in the run's own process (the
    # MuJoCo car drawn in the run and sent as geometry, the properties, every trial).
    samples, result = _experiment()
    _record(Recorder, tmp_path / "inline.rrd", samples, result)
    _record(RecorderProcess, tmp_path / "process.rrd", samples, result)
    a, b = _canonical(tmp_path / "inline.rrd"), _canonical(tmp_path / "process.rrd")
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == b[key], key


def test_a_failed_writer_is_one_error_at_close(tmp_path):
    # the file's path is a directory: the writer cannot open it. log_trial never raises
    # (the run goes on, its directory keeps every trial); close says what went wrong.
    samples, result = _experiment()
    path = tmp_path / "taken"
    path.mkdir()
    rec = RecorderProcess(path, "failing", {}, samples, 2, MJCF)
    for k, (trial, m) in enumerate(zip(result.trials[:2], result.metrics, strict=False), 1):
        rec.log_trial(k, trial, m)
    with pytest.raises(JetracerError) as exc:
        rec.close()
    message = str(exc.value)
    assert "\n" not in message and str(path) in message and "recording.process" in message
    rec.close()  # a second close is quiet


def test_the_writer_leaves_ctrl_c_to_the_run(tmp_path):
    # Ctrl-C in a terminal goes to the run's process group: the writer is in a session of
    # its own, so it never sees it; SIGINT or SIGTERM sent to it directly are ignored. The
    # run handles them and closes the recording, which then has every trial.
    samples, result = _experiment()
    path = tmp_path / "r.rrd"
    rec = RecorderProcess(path, "sigint", {}, samples, len(result.trials), MJCF)
    assert os.getpgid(rec._proc.pid) != os.getpgid(0)
    deadline = time.monotonic() + 60
    while not path.exists() and time.monotonic() < deadline:  # the writer is running main
        time.sleep(0.01)
    os.kill(rec._proc.pid, signal.SIGINT)
    os.kill(rec._proc.pid, signal.SIGTERM)
    for k, (trial, m) in enumerate(zip(result.trials, result.metrics, strict=True), start=1):
        rec.log_trial(k, trial, m)
    rec.close()
    ents = {key[0] for key in _canonical(path)}
    assert {f"/signals/trial_{k:03d}" for k in range(1, len(result.trials) + 1)} <= ents


UNUSED = textwrap.dedent(
    """
    import sys
    from sim.recording.writer import _prestarted, prestart
    prestart()
    import sim.recording.writer as w
    print(w._prestarted.pid)
    """
)


def test_an_unused_prestarted_writer_exits_with_the_run_writing_nothing(tmp_path):
    # the command line starts the writer before the design; a run refused there (bad
    # input) must leave nothing behind: the writer reads the end of its input and exits
    out = subprocess.run(
        [sys.executable, "-c", UNUSED],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    assert out.returncode == 0, out.stderr
    wait_for_exit([int(out.stdout.strip())])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [({}, RecorderProcess), ({"recording.process": False}, Recorder)],
    ids=["default-writer-process", "in-process"],
)
def test_the_scenario_chooses_who_writes(tmp_path, overrides, expected):
    # recording.process (default true): the writer process; false: the run's own process
    from sim.run import build
    from sim.run.runner import prepare
    from sim.scenario import config

    prep = prepare(config.load("ellipse", {"ilc.trials": 1, **overrides}))
    path = tmp_path / "r.rrd"
    rec = build.recorder(prep.scenario, path, "who", prep.samples, prep.plant, {}, law=prep.law)
    try:
        assert type(rec) is expected
    finally:
        rec.close()
    assert path.exists()


def test_a_writer_that_cannot_start_falls_back_to_the_run_s_process(tmp_path, monkeypatch):
    # no process can be started (an embedded interpreter, a process limit): the run still
    # gets its recording, written in its own process, and says so once
    from sim.recording import writer
    from sim.run import build
    from sim.run.runner import prepare
    from sim.scenario import config

    def refuse():
        raise OSError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(writer, "_take_writer", refuse)
    prep = prepare(config.load("ellipse", {"ilc.trials": 1}))
    path = tmp_path / "r.rrd"
    with pytest.warns(UserWarning, match="cannot start the writer process"):
        rec = build.recorder(prep.scenario, path, "fb", prep.samples, prep.plant, {}, law=prep.law)
    assert type(rec) is Recorder
    rec.close()
    assert path.exists()


def test_a_trial_cut_short_by_ctrl_c_ends_the_recording_cleanly(tmp_path, monkeypatch):
    # Ctrl-C while a full pipe blocks the hand-over cuts that trial's frame: nothing more
    # is sent, the writer takes the cut frame as the end of the run and closes the file
    # with every trial before it (no error at close: the run reports the interrupt)
    from sim.recording import writer

    samples, result = _experiment()
    path = tmp_path / "cut.rrd"
    rec = RecorderProcess(path, "cut", {}, samples, len(result.trials), MJCF)
    rec.log_trial(1, result.trials[0], result.metrics[0])
    real_write = os.write
    calls = []

    def half_then_interrupt(fd, data):  # the pipe takes half, then the write blocks
        calls.append(len(data))
        if len(calls) == 1:
            return real_write(fd, bytes(data[: len(data) // 2]))
        raise KeyboardInterrupt  # the signal arrives while it waits

    monkeypatch.setattr(writer.os, "write", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        rec.log_trial(2, result.trials[1], result.metrics[1])
    monkeypatch.setattr(writer.os, "write", real_write)
    rec.log_trial(3, result.trials[2], result.metrics[2])  # dropped: the stream is cut
    rec.close()
    ents = {key[0] for key in _canonical(path)}
    assert "/signals/trial_001" in ents
    assert not {"/signals/trial_002", "/signals/trial_003"} & ents
