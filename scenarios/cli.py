"""The `jetracer-ilc` command line.

Each subcommand lives in its own module `scenarios/cmd_<name>.py` exposing
`register(subparsers)`, which adds its parser and sets `func(args) -> int`.
User errors (JetracerError) become one line on stderr and exit code 2; bugs are not caught.
SIGINT and SIGTERM end a command at any point with one line and exit code 128 + signal
(130, 143): a run then writes summary.json as "interrupted" and closes its recording; a
second signal while that happens is ignored, so the run directory is always left whole.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import signal
import sys
import threading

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
    "scenarios.cmd_identify",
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


# Failures of the machine, not of the program: one line and exit code 1.
_MACHINE_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EIO}


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised where the program is (the run ends as on Ctrl-C)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Signals:
    """The handlers of SIGINT and SIGTERM while a command runs: the first signal raises
    Interrupted, later ones are ignored (the cleanup the first started must finish)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.previous: dict[int, object] = {}

    def __call__(self, signum: int, frame) -> None:
        if self.received is None:
            self.received = signum
            raise Interrupted(signum)

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():  # where Python allows it
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    with _Signals():
        return run_guarded(lambda: _dispatch(argv))


def _dispatch(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


def run_guarded(fn) -> int:
    """Run a command: user errors become one line on stderr and exit code 2; an interrupt
    one line and 128 + its signal number."""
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


if __name__ == "__main__":
    raise SystemExit(main())
