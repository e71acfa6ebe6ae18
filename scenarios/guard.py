"""What every entry point of the command line shares: the argument parser that reports bad
arguments as one line with exit code 2, the SIGINT/SIGTERM handlers, and `run_guarded`,
which turns a user error (JetracerError) into one line on stderr and exit code 2 (bugs are
not caught). The dispatcher (scenarios/cli.py) and the subcommands import it from here, so
no subcommand imports the dispatcher."""

from __future__ import annotations

import argparse
import errno
import signal
import sys
import threading

from ilc.errors import JetracerError


class Parser(argparse.ArgumentParser):
    """argparse that reports bad arguments as one line and exit code 2.

    `description` may be a callable returning the text, called only when help is printed,
    so that building the parser imports nothing heavy: `--help`, `--version` and bad
    arguments answer at interpreter start-up speed (bench/bench_cli.py).
    """

    def format_help(self) -> str:
        if callable(self.description):
            self.description = self.description()
        return super().format_help()

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"jetracer-ilc: error: {message} (see 'jetracer-ilc --help')\n")
        raise SystemExit(2)


# Failures of the machine, not of the program: one line and exit code 1.
_MACHINE_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EIO}


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised where the program is (the run ends as on Ctrl-C)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class Signals:
    """The handlers of SIGINT and SIGTERM while a command runs: the first signal raises
    Interrupted, later ones are ignored (the cleanup the first started must finish)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.previous: dict[int, object] = {}

    def __call__(self, signum: int, frame) -> None:
        if self.received is None:
            self.received = signum
            raise Interrupted(signum)

    def __enter__(self) -> Signals:
        if threading.current_thread() is threading.main_thread():  # where Python allows it
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def run_guarded(fn) -> int:
    """Run a command: user errors become one line on stderr and exit code 2; an interrupt
    one line and 128 + its signal number; a failure of the machine (disk full, read-only)
    one line and exit code 1."""
    try:
        return int(fn() or 0)
    except JetracerError as exc:
        sys.stderr.write(f"jetracer-ilc: error: {exc}\n")
        return 2
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        name = signal.Signals(signum).name
        sys.stderr.write(f"jetracer-ilc: interrupted ({name}); finished trials are kept\n")
        return 128 + int(signum)
    except OSError as exc:
        if exc.errno not in _MACHINE_ERRORS:
            raise
        where = f": {exc.filename}" if exc.filename else ""
        sys.stderr.write(f"jetracer-ilc: error: {exc.strerror or exc}{where}\n")
        return 1
