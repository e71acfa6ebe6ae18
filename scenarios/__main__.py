"""`python -m scenarios`: the jetracer-ilc command line."""

import os
import signal
import sys


def _starting(signum: int, frame) -> None:
    """SIGINT / SIGTERM before the command line is up: one line, nothing to clean."""
    sys.stderr.write(f"jetracer-ilc: interrupted ({signal.Signals(signum).name}) while starting\n")
    os._exit(128 + signum)


for _sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(_sig, _starting)

from scenarios.cli import main  # noqa: E402  (after the handlers, on purpose)

raise SystemExit(main())
