"""The recording written by a process of its own beside the run (the command line's default).

Why: the Recorder's work per trial -- building Arrow columns, rerun's encoding, and above
all the blocking flush after every trial, which waits for three of rerun's threads to wake
on another core -- is small next to the physics but was 10 % of a short-trial MuJoCo run.
MuJoCo's `mj_step` holds the GIL, so a thread of the run's own process cannot do that work
while the physics runs; a second process can. The run then only pickles each finished trial
and writes it into the writer's stdin, a pipe the kernel buffers (1 MiB); the writer,
`python -m sim.recording.writer`, runs the same Recorder (sim/recording/recorder.py) on
what it receives, in order, so the file holds the same data as one written in the run's
own process (tests/test_recording_writer.py compares the two).

Protocol on the writer's stdin: frames of an 8-byte little-endian length and a pickle of
("init", kwargs of Recorder), ("trial", k, trial, metrics) or ("close",). On the writer's
stdout: "ready" once its imports are done, and when it is done one line, "ok" or
"error: <what went wrong>".

What a kill does: the writer runs in a session of its own, so a Ctrl-C in the terminal (sent
to the run's process group) reaches only the run, which handles it and closes the recording;
the writer also ignores SIGINT and SIGTERM sent to it directly. When the run
dies (kill -9, a crash), the writer reads the end of its stdin, writes every trial it
received, closes the file with its footer and exits: a killed run's recording holds every
trial the run finished and handed over, complete and verifiable. Only a kill of the writer
itself leaves the file without a footer (every trial it had flushed is still readable).

`prestart()` starts the writer early (the command line does so before the design), so its
imports (rerun, pyarrow: most of a second on a slow core) overlap the run's own set-up; a
writer that is never given a recording exits when the run does, having written nothing.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import signal
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

from ilc.errors import JetracerError

_HEADER = struct.Struct("<Q")  # the length of the pickle that follows
_PROTOCOL = 5
_ROOT = Path(__file__).resolve().parents[2]  # the directory holding the `sim` package
_prestarted: subprocess.Popen | None = None
#: bytes the pipe to the writer may hold (a 105-sample MuJoCo trial pickles to ~45 kB, a
#: 466-sample one to ~200 kB): the run blocks only when the writer is this far behind
PIPE_BYTES = 1 << 20
NICE = 10  # the writer's scheduling priority below the run's (os.nice increment)


def _spawn() -> subprocess.Popen:
    """A writer process (python -m sim.recording.writer), importing while it waits."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_ROOT), env.get("PYTHONPATH")) if p)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.recording.writer"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=env,
        # a session of its own: a Ctrl-C in the terminal (sent to the run's process group)
        # does not reach it, from its first instruction on
        start_new_session=True,
        bufsize=0,
    )
    _widen(proc.stdin.fileno())
    return proc


def _widen(fd: int) -> None:
    """Let the pipe hold PIPE_BYTES (Linux; elsewhere its default, 64 KiB): the trials
    handed over sit in the kernel until the writer reads them, so the run's write returns
    at once and a kill of the run loses none of them."""
    try:
        import fcntl

        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except (ImportError, AttributeError, OSError):
        pass


def wanted(scenario: Any, connect: str | None = None) -> bool:
    """Whether a run of `scenario` (sim.scenario.config.Scenario) has its recording written by a
    writer process: unless recording.process is false or the run streams live (`connect`:
    the viewer's address is checked when the recording starts, in the run's process).
    sim.run.build.recorder and the callers of `prestart` ask this; it imports nothing, so a
    caller can ask before the design."""
    return connect is None and bool(scenario.recording.process)


def prestart(ready: bool = False) -> None:
    """Start the next RecorderProcess's writer now, so its imports overlap the caller's own
    work (the command line calls this before the design). Idempotent. ready=True also
    waits until the writer has imported what it needs (its "ready" line: benchmarks)."""
    global _prestarted
    if _prestarted is None or _prestarted.poll() is not None:
        _prestarted = _spawn()
    if ready and _prestarted.stdout is not None:
        _prestarted.stdout.readline()


def _take_writer() -> subprocess.Popen:
    global _prestarted
    proc, _prestarted = _prestarted, None
    if proc is None or proc.poll() is not None:
        proc = _spawn()
    return proc


class RecorderProcess:
    """A Recorder (same arguments, same calls, same file) run by a writer process.

    log_trial only pickles the trial and writes it into the pipe: it never waits for the
    file (only for the writer to catch up, if it falls 1 MiB behind). close()
    asks the writer to finish and, with wait=True (default), waits until the file is
    complete; close(wait=False) then wait() lets the caller do other work meanwhile. A
    writer that failed is reported by close()/wait() as one JetracerError; the run goes on
    without it until then (the run directory keeps every trial either way).
    """

    def __init__(
        self,
        path: Path,
        run_id: str,
        properties: dict,
        reference: Any,
        n_trials: int,
        world: Any,
        *,
        channels: Any = None,
        world_every: int = 10,
    ) -> None:
        from sim.recording.car import car_geometry

        self.path = Path(path)
        self._closed = False
        self._waited = False
        self._torn = False  # a frame was cut short (see _send)
        self._error: str | None = None
        # the car is drawn here, from the plant's compiled model, which stays in this process
        car = car_geometry(world)
        init = {
            "path": self.path,
            "run_id": run_id,
            "properties": properties,
            "reference": reference,
            "n_trials": n_trials,
            "world": dataclasses.replace(world, model=None),
            "channels": tuple(channels) if channels is not None else None,
            "world_every": world_every,
            "car": car,
        }
        try:
            blob = pickle.dumps(("init", init), protocol=_PROTOCOL)
        except (pickle.PicklingError, TypeError, AttributeError):
            # a property object that does not pickle: send its flat values instead (what
            # the Recorder would log of it)
            from sim.recording.recorder import flatten_properties

            init["properties"] = {
                str(name): flatten_properties(value) for name, value in properties.items()
            }
            blob = pickle.dumps(("init", init), protocol=_PROTOCOL)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._proc = _take_writer()
        self._send(blob)

    def _send(self, blob: bytes) -> None:
        """Write one frame to the writer's stdin: into the kernel's pipe buffer, so it
        returns at once unless the writer is PIPE_BYTES behind (then it waits for it)."""
        if self._error is not None or self._torn:
            return  # the writer is gone (or the stream was cut): the run goes on without it
        frame = memoryview(_HEADER.pack(len(blob)) + blob)
        fd = self._proc.stdin.fileno()
        written = 0
        try:
            while written < len(frame):
                written += os.write(fd, frame[written:])
        except OSError as exc:  # BrokenPipeError: the writer stopped
            self._error = f"the writer process stopped taking trials ({exc})"
        except BaseException:
            # a signal (Ctrl-C) while a full pipe blocked the rest of the frame: it is cut,
            # so nothing more is sent; the writer reads a cut frame as the end of the run
            # and closes the file with the trials before it
            self._torn = written > 0
            raise

    def log_trial(self, k: int, trial: Any, metrics: dict) -> None:
        """Hand trial k (1-based) to the writer; returns once it is in the pipe."""
        if self._closed:
            raise RuntimeError("RecorderProcess.log_trial after close()")
        self._send(pickle.dumps(("trial", k, trial, metrics), protocol=_PROTOCOL))

    def close(self, wait: bool = True) -> None:
        """Ask the writer to finish the file (and, with wait, wait for it). Safe to call
        twice."""
        if not self._closed:
            self._closed = True
            self._send(pickle.dumps(("close",), protocol=_PROTOCOL))
            try:
                self._proc.stdin.close()
            except OSError:
                pass
        if wait:
            self.wait()

    def wait(self) -> None:
        """Wait until the writer has finished the file; raise JetracerError if it failed."""
        if self._waited:
            return
        self._waited = True
        out = self._proc.stdout
        lines = []
        if out is not None:
            with out:
                lines = out.read().decode(errors="replace").split("\n")
        lines = [line.strip() for line in lines if line.strip() and line.strip() != "ready"]
        status = lines[-1] if lines else ""
        code = self._proc.wait()
        if status == "ok" and code == 0 and self._error is None:
            return
        what = status.removeprefix("error: ") if status.startswith("error: ") else None
        what = what or self._error or f"it exited with code {code}"
        raise JetracerError(
            f"recording: {self.path} is incomplete: {what} (the run directory has every "
            "trial; set recording.process = false to write the recording in the run's own "
            "process)"
        )

    def __enter__(self) -> RecorderProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read_frame(stream) -> Any:
    """The next message, or None at the end of the stream (or a frame cut short by it)."""
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        return None
    (n,) = _HEADER.unpack(head)
    blob = stream.read(n)
    if len(blob) < n:
        return None
    return pickle.loads(blob)


def _hurry() -> None:
    """Leave the idle scheduling policy (Linux allows it without privilege at nice 0): on a
    busy machine an idle-policy process may wait for seconds before it runs, and a killed
    run's writer must write its last trials and exit within a few."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass


def main() -> int:
    """The writer: Recorder calls from stdin until ("close",) or the end of stdin."""
    # a Ctrl-C or SIGTERM is the run's to handle: it closes us
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # background work: on a busy machine the run's physics keeps its core (a trial handed
    # over wakes this process, and a woken process may take the run's core ahead of it:
    # measured 2 ms of the run's time a trial with every core busy); the pipe holds what
    # this process has not read yet, and the run waits for it only at the end
    try:  # Linux: the idle policy never preempts a normal task; elsewhere a lower nice
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        try:
            os.nice(NICE)
        except (AttributeError, OSError):
            pass
    from sim.recording.recorder import Recorder  # the import the pre-start overlaps

    try:
        sys.stdout.write("ready\n")
        sys.stdout.flush()
    except OSError:
        pass
    stdin = sys.stdin.buffer
    recorder = None
    status, code = "ok", 0
    try:
        while (msg := _read_frame(stdin)) is not None and msg[0] != "close":
            if msg[0] == "init":
                recorder = Recorder(**msg[1])
            elif msg[0] == "trial" and recorder is not None:
                recorder.log_trial(*msg[1:])
        if msg is None:
            _hurry()  # the run is gone (killed): finish its file now, not when a core idles
    except JetracerError as exc:
        status, code = f"error: {exc}", 1
    except Exception as exc:  # noqa: BLE001 - reported to the run as one line
        status, code = f"error: {type(exc).__name__}: {exc}", 1
    finally:
        if recorder is not None:
            try:
                recorder.close()  # the footer, also when the run died
            except Exception as exc:  # noqa: BLE001
                if code == 0:
                    status, code = f"error: closing the file: {type(exc).__name__}: {exc}", 1
    try:
        sys.stdout.write(status + "\n")
        sys.stdout.flush()
    except OSError:  # the run is gone: nobody reads the status
        pass
    return code


if __name__ == "__main__":
    # os._exit: skip the interpreter's module teardown (tens of ms the run would wait for)
    os._exit(main())
