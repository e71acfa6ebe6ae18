"""The `jetracer-ilc` command line.

Each subcommand lives in its own module `scenarios/cmd_<name>.py` exposing
`register(subparsers)`, which adds its parser and sets `func(args) -> int`.
User errors (JetracerError) become one line on stderr and exit code 2; bugs are not caught.
SIGINT and SIGTERM end a command at any point with one line and exit code 128 + signal
(130, 143): a run then writes summary.json as "interrupted" and closes its recording; a
second signal while that happens is ignored, so the run directory is always left whole.
All of it is in scenarios/guard.py, which the subcommands' own entry points share.
"""

from __future__ import annotations

import _signal  # built in: importing it takes no time (signal.py builds enums first)
import os
import sys


def _starting(signum: int, frame) -> None:
    """SIGINT / SIGTERM before the command line is up: one line, nothing to clean (exit
    128 + signal, as later in a run)."""
    name = {_signal.SIGINT: "SIGINT", _signal.SIGTERM: "SIGTERM"}.get(signum, str(signum))
    sys.stderr.write(f"jetracer-ilc: interrupted ({name}) while starting\n")
    os._exit(128 + signum)


# The installed `jetracer-ilc` script imports this module first, so a Ctrl-C during the
# imports below (argparse, the guard: ~20 ms) printed a traceback; the handler holds from
# here until main() installs the command's own. Only in that process: a program that
# imports the module (the tests) keeps its own handlers.
if os.path.basename(sys.argv[0]).removesuffix(".exe") == "jetracer-ilc":
    for _sig in (_signal.SIGINT, _signal.SIGTERM):
        _signal.signal(_sig, _starting)

import argparse  # noqa: E402  (after the handlers, on purpose)
import importlib  # noqa: E402

from scenarios.guard import Interrupted, report_interrupt, run_guarded  # noqa: E402
from scenarios.guard import Parser as _Parser  # noqa: E402
from scenarios.guard import Signals as _Signals  # noqa: E402

__all__ = ["Interrupted", "build_parser", "main"]

COMMANDS = (
    "scenarios.cmd_design",
    "scenarios.cmd_run",
    "scenarios.cmd_compare",
    "scenarios.cmd_export",
    "scenarios.cmd_view",
    "scenarios.cmd_learn",
    "scenarios.cmd_replay",
    "scenarios.cmd_rehearse",
    "scenarios.cmd_validate",
    "scenarios.cmd_sweep",
    "scenarios.cmd_identify",
    "scenarios.cmd_robustness",
    "scenarios.cmd_fit_car",
    "scenarios.cmd_calibrate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jetracer-ilc", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


class _VersionAction(argparse.Action):
    """--version: print the version and exit; the package metadata is read only then."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS):
        super().__init__(
            option_strings,
            dest=dest,
            default=default,
            nargs=0,
            help="show program's version number and exit",
        )

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        sys.stdout.write(f"jetracer-ilc {_version()}\n")
        parser.exit()


def _version() -> str:
    """The installed distribution's version (importlib.metadata: no heavy import)."""
    from importlib import metadata

    try:
        return metadata.version("jetracer-ilc")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def main(argv: list[str] | None = None) -> int:
    try:
        with _Signals():
            return run_guarded(lambda: _dispatch(argv))
    except KeyboardInterrupt as exc:  # a signal between the handler and run_guarded
        return report_interrupt(exc)


def _dispatch(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
