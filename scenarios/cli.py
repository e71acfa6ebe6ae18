"""The `jetracer-ilc` command line.

Each subcommand lives in its own module `scenarios/cmd_<name>.py` exposing
`register(subparsers)`, which adds its parser and sets `func(args) -> int`.
User errors (JetracerError) become one line on stderr and exit code 2; bugs are not caught.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ilc.errors import JetracerError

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


class _Parser(argparse.ArgumentParser):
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


if __name__ == "__main__":
    raise SystemExit(main())
