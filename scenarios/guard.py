"""What every entry point of the command line shares: the argument parser that reports bad
arguments as one line with exit code 2, the SIGINT/SIGTERM handlers, and `run_guarded`,
which turns a user error (JetracerError) into one line on stderr and exit code 2 (bugs are
not caught). The dispatcher (scenarios/cli.py) and the subcommands import it from here, so
no subcommand imports the dispatcher."""

from __future__ import annotations

import argparse
import errno
import os
import signal
import sys
import threading
from pathlib import Path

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


# Failures of the machine, not of the program: one line and exit code 1, with what to do.
# EFBIG: a file past the file-size limit (RLIMIT_FSIZE, `ulimit -f`; Python ignores SIGXFSZ).
_MACHINE_ERRORS = {
    errno.ENOSPC: "free space on the disk, or choose another --out",
    errno.EDQUOT: "free space (disk quota exceeded), or choose another --out",
    errno.EFBIG: "a file reached the size limit (ulimit -f): raise it, or choose another --out",
    errno.EROFS: "the file system is read-only: choose a writable --out",
    errno.EACCES: "make the folder writable, or choose another --out",
    errno.EPERM: "make the folder writable, or choose another --out",
    errno.EIO: "the disk reported an I/O error: check it",
}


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
        return report_interrupt(exc)
    except OSError as exc:
        if exc.errno not in _MACHINE_ERRORS:
            interrupt = _interrupt_behind(exc)
            if interrupt is None:
                raise
            return report_interrupt(interrupt)
        where = f": {exc.filename}" if exc.filename else ""
        hint = _MACHINE_ERRORS[exc.errno]
        sys.stderr.write(f"jetracer-ilc: error: {exc.strerror or exc}{where}; {hint}\n")
        return 1
    except Exception as exc:
        # Python re-raises some exceptions wrapped: an interrupt while a class body runs
        # (a dataclass field's __set_name__ during an import) arrives as RuntimeError("Error
        # calling __set_name__") caused by it. It is the interrupt, not a bug.
        interrupt = _interrupt_behind(exc)
        if interrupt is None:
            raise
        return report_interrupt(interrupt)


def report_interrupt(exc: KeyboardInterrupt) -> int:
    signum = getattr(exc, "signum", signal.SIGINT)
    name = signal.Signals(signum).name
    sys.stderr.write(f"jetracer-ilc: interrupted ({name}); finished trials are kept\n")
    return 128 + int(signum)


def _interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The interrupt an exception was raised from (its chain of __cause__), if any."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__
    return None


def check_creatable(out: Path, what: str = "--out") -> Path:
    """Refuse an output folder this process cannot create or write into, before any work:
    sim.run.rundir.check_writable's checks (a file, a path under a file, no permission by
    os.access), then the folders that are missing are created and removed again, and a
    folder that exists gets a probe file made and removed: os.access answers yes for root
    on /proc and on file systems that refuse anyway (FUSE, NFS root squash), where only
    trying tells."""
    import tempfile

    from sim.run.rundir import check_writable

    out = Path(out)
    check_writable(out, what)
    made: list[Path] = []
    try:
        missing = [p for p in (out, *out.parents) if not p.exists()]
        for folder in reversed(missing):
            os.mkdir(folder)
            made.append(folder)
        if not made:
            fd, probe = tempfile.mkstemp(prefix=".jetracer-ilc-probe-", dir=out)
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        raise JetracerError(
            f"{what} {out}: cannot write there ({exc.strerror or exc}); choose a folder on a "
            "writable disk"
        ) from None
    finally:
        for folder in reversed(made):
            try:
                os.rmdir(folder)
            except OSError:
                pass
    return out


def check_not_inside(out: Path, inputs: list[Path], what: str) -> None:
    """Refuse an output folder that holds one of the command's input files: --force empties
    it before the run writes, so the input would be lost (the lab's data)."""
    out = Path(out).resolve()
    for path in inputs:
        path = Path(path).resolve()
        if path == out or out in path.parents:
            raise JetracerError(
                f"{what} {path} lies inside the output directory {out}, which the run "
                "empties; copy it elsewhere or choose another --out"
            )


def add_backend_options(p: argparse.ArgumentParser) -> None:
    """--workers N | --scheduler ADDRESS: where many runs go (sim.sweeps.sweep_exec.make_backend),
    for the commands that run many (sweep, robustness)."""
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, help="local worker processes (default: every usable core)"
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask scheduler: tcp://host:port, a scheduler file (.json), or "
        "local:N to start a LocalCluster of N worker processes",
    )
