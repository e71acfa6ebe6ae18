"""Open a run's recording in the rerun viewer: native, or the web viewer served on localhost.

The viewer is rerun's own command line, started as `python -m rerun` with this interpreter,
so it works from a venv that was never activated (no `rerun` on PATH needed). Nothing here
imports rerun; the viewer runs in the foreground until it is closed (Ctrl-C for --web).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path
from urllib.parse import quote

from ilc.errors import JetracerError

RECORDING = "recording.rrd"  # the file a run directory holds (sim/runner.py)
WEB_PORT = 9090  # rerun's default port of the web viewer's HTTP server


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


def web_command(path: Path, port: int, grpc_port: int) -> tuple[list[str], str]:
    """(argv, URL) of rerun's web viewer for `path`, bound to 127.0.0.1: the page on `port`,
    the recording served from the gRPC server on `grpc_port`."""
    argv = [
        sys.executable, "-m", "rerun", "--serve-web", str(path), "--bind", "127.0.0.1",
        "--web-viewer-port", str(port), "--port", str(grpc_port),
    ]  # fmt: skip
    source = quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
    return argv, f"http://127.0.0.1:{port}/?url={source}"


def native_command(path: Path) -> list[str]:
    """argv of the native viewer on `path`."""
    return [sys.executable, "-m", "rerun", str(path)]


def view(run: Path, web: bool = False, port: int | None = None) -> int:
    """Open the recording of `run` and wait until the viewer exits; returns its exit code.
    web: serve the web viewer on 127.0.0.1:`port` (default WEB_PORT) and print its URL."""
    path = recording_path(run)
    if web:
        argv, url = web_command(path, port or WEB_PORT, free_port())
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
        return subprocess.call(argv)
    except KeyboardInterrupt:
        return 0
