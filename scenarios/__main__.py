"""`python -m scenarios`: the jetracer-ilc command line."""

import _signal  # built in: importing it takes no time (signal.py builds enums first)
import os
import sys


def _starting(signum: int, frame) -> None:
    """SIGINT / SIGTERM before the command line is up: one line, nothing to clean."""
    name = {_signal.SIGINT: "SIGINT", _signal.SIGTERM: "SIGTERM"}.get(signum, str(signum))
    sys.stderr.write(f"jetracer-ilc: interrupted ({name}) while starting\n")
    os._exit(128 + signum)


for _sig in (_signal.SIGINT, _signal.SIGTERM):
    _signal.signal(_sig, _starting)

from scenarios.cli import main  # noqa: E402  (after the handlers, on purpose)

raise SystemExit(main())
