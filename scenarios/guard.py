"""What every entry point of the command line shares: the argument parser that reports bad
arguments as one line with exit code 2, and `run_guarded`, which turns a user error
(JetracerError) into one line on stderr and exit code 2 (bugs are not caught). The
dispatcher (scenarios/cli.py) and the subcommands import it from here, so no subcommand
imports the dispatcher."""

from __future__ import annotations

import argparse
import sys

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


def run_guarded(fn) -> int:
    """Run a command: user errors become one line on stderr and exit code 2."""
    try:
        return int(fn() or 0)
    except JetracerError as exc:
        sys.stderr.write(f"jetracer-ilc: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("jetracer-ilc: interrupted; finished trials are kept\n")
        return 130
