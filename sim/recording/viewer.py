"""Open a run's recording in the rerun viewer: native, or the web viewer served on localhost.

The viewer is rerun's own binary, the one the installed rerun-sdk bundles (found without
importing rerun, so it works from a venv that was never activated; `python -m rerun` where
there is none). It is started directly: `python -m rerun` is a Python wrapper that starts the
binary as a child of its own, and a signal that ended the wrapper left the server running.
The viewer runs in the foreground until it is closed (Ctrl-C for --web) and ends with the
command whatever ends it: a SIGINT or SIGTERM to the command stops it (terminate, then kill
after STOP_GRACE s), and on Linux a kill -9 of the command kills it too (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import importlib.util
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from urllib.parse import quote

from ilc.errors import JetracerError

RECORDING = "recording.rrd"  # the file a run directory holds (sim/run/runner.py)
WEB_PORT = 9090  # rerun's default port of the web viewer's HTTP server
STOP_GRACE = 3.0  # s the viewer has to exit on SIGTERM before it is killed
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def recording_path(run: Path) -> Path:
    """The recording of a run directory (or a .rrd file given directly)."""
    run = Path(run)
    if run.is_file() and run.suffix == ".rrd":
        return run
    if not run.is_dir():
        raise JetracerError(f"view: {run} is not a run directory; give the folder a run wrote")
    path = run / RECORDING
    if not path.is_file():
        raise JetracerError(
            f"view: {run} holds no {RECORDING} (was it run with --no-recording?); "
            "run the scenario again with the recording on"
        )
    return path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rerun_command() -> list[str]:
    """argv prefix that starts rerun's viewer binary itself: RERUN_CLI_PATH if set (as
    rerun's own wrapper honours it), else the binary bundled in the rerun_cli package;
    `python -m rerun` (a wrapper process) only where neither is found."""
    if os.environ.get("RERUN_CLI_PATH"):
        return [os.environ["RERUN_CLI_PATH"]]
    spec = importlib.util.find_spec("rerun_cli")
    name = "rerun.exe" if sys.platform.startswith("win") else "rerun"
    for folder in (spec.submodule_search_locations or []) if spec else []:
        exe = Path(folder) / name
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    return [sys.executable, "-m", "rerun"]


def web_command(path: Path, port: int, grpc_port: int) -> tuple[list[str], str]:
    """(argv, URL) of rerun's web viewer for `path`, bound to 127.0.0.1: the page on `port`,
    the recording served from the gRPC server on `grpc_port`."""
    argv = [
        *rerun_command(), "--serve-web", str(path), "--bind", "127.0.0.1",
        "--web-viewer-port", str(port), "--port", str(grpc_port),
    ]  # fmt: skip
    source = quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
    return argv, f"http://127.0.0.1:{port}/?url={source}"


def native_command(path: Path) -> list[str]:
    """argv of the native viewer on `path`."""
    return [*rerun_command(), str(path)]


def check_port(port: int) -> None:
    """Refuse a web viewer port that is not a TCP port or is taken on 127.0.0.1, before the
    viewer starts (rerun would answer with its own two-line error)."""
    if not 1 <= port <= 65535:
        raise JetracerError(f"view: --port {port} is not a TCP port; give one in 1..65535")
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as a server binds
        try:
            s.bind(("127.0.0.1", port))
        except OSError as exc:
            raise JetracerError(
                f"view: --port {port} on 127.0.0.1 is not free ({exc.strerror or exc}); "
                "choose another --port"
            ) from None


def _dies_with_parent() -> Callable[[], None] | None:
    """A preexec_fn (Linux) that has the kernel kill the child when this process dies, by
    any signal, kill -9 included (prctl PR_SET_PDEATHSIG); None elsewhere. libc is looked
    up here, in the parent: the child between fork and exec only calls it."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    parent = os.getpid()

    def preexec() -> None:
        prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent:  # the parent died before the line above: follow it
            os.kill(os.getpid(), signal.SIGKILL)

    return preexec


def run_child(argv: list[str]) -> int:
    """Run argv in the foreground until it exits; it never outlives this process. An
    interrupt of this process (SIGINT, SIGTERM: scenarios.guard) stops the child first and
    is then raised on."""
    proc = subprocess.Popen(argv, preexec_fn=_dies_with_parent())
    try:
        return proc.wait()
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=STOP_GRACE)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def view(run: Path, web: bool = False, port: int | None = None) -> int:
    """Open the recording of `run` and wait until the viewer exits; returns its exit code.
    web: serve the web viewer on 127.0.0.1:`port` (default WEB_PORT) and print its URL."""
    path = recording_path(run)
    if web:
        port = WEB_PORT if port is None else port
        check_port(port)
        argv, url = web_command(path, port, free_port())
        print(f"web viewer of {path} at {url}  (Ctrl-C to stop)", flush=True)
    else:
        if sys.platform.startswith("linux") and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        ):
            raise JetracerError(
                "view: no display for the native viewer; use `jetracer-ilc view RUN --web` "
                "and open the printed URL in a browser"
            )
        argv = native_command(path)
    try:
        return run_child(argv)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the way to stop it; it has stopped
        return 0
