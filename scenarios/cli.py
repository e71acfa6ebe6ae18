"""The `jetracer-ilc` command line.

Each subcommand lives in its own module `scenarios/cmd_<name>.py` exposing
`register(subparsers)`, which adds its parser and sets `func(args) -> int`.
User errors (JetracerError) become one line on stderr and exit code 2; bugs are not caught
(scenarios/guard.py, which the subcommands' own entry points share).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from scenarios.guard import Parser as _Parser
from scenarios.guard import run_guarded

COMMANDS = (
    "scenarios.cmd_design",
    "scenarios.cmd_run",
    "scenarios.cmd_compare",
    "scenarios.cmd_export",
    "scenarios.cmd_view",
    "scenarios.cmd_learn",
    "scenarios.cmd_replay",
    "scenarios.cmd_validate",
    "scenarios.cmd_sweep",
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
    args = build_parser().parse_args(argv)
    return run_guarded(lambda: args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
