"""`jetracer-ilc run SCENARIO`: run the ILC experiment of a built-in or TOML scenario."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _description() -> str:
    from sim.scenario import config

    return (
        f"Run the ILC experiment of a scenario: a built-in name "
        f"({', '.join(config.BUILTINS)}) or a TOML file. Writes scenario.toml, summary.json, "
        "trials.npz, recording.rrd and figures/ into the run directory."
    )


def register(sub: argparse._SubParsersAction) -> None:
    # The description names the built-ins, so it is built when help is printed: building
    # the parser imports nothing heavy (scenarios.cli: start-up time).
    p = sub.add_parser("run", help="run an ILC experiment", description=_description)
    p.add_argument("scenario", nargs="?", help="built-in name or path to a .toml scenario")
    add_run_options(p)
    p.set_defaults(func=main)


def add_run_options(p: argparse.ArgumentParser) -> None:
    from sim.robots import kinds  # the registry: data only, no numerics

    p.add_argument("--plant", choices=kinds(), help="override plant.kind")
    p.add_argument("--trials", type=int, help="override ilc.trials")
    p.add_argument("--seed", type=int, help="override seed")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override any scenario key by dotted name, value in TOML syntax "
        "(e.g. --set plant.friction=0.5 --set ilc.gains='\"paper\"'; bare words are strings)",
    )
    p.add_argument("--out", type=Path, help="run directory (default runs/<name>-<plant>)")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an earlier run in the run directory (everything in it is removed)",
    )
    p.add_argument("--no-recording", action="store_true", help="do not write recording.rrd")
    p.add_argument("--no-figures", action="store_true", help="do not render figures")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="solve the design even if the design cache has it, and do not store it",
    )
    p.add_argument(
        "--connect",
        nargs="?",
        const="rerun+http://127.0.0.1:9876/proxy",
        default=None,
        metavar="URL",
        help="also stream live to a running rerun viewer (default URL %(const)s)",
    )
    p.add_argument("--quiet", action="store_true", help="no per-trial progress lines")
    p.add_argument(
        "--keys", action="store_true", help="print every scenario key (markdown table) and exit"
    )


def main(args: argparse.Namespace) -> int:
    from ilc.errors import JetracerError
    from sim.scenario import config

    if args.keys:
        print(config.key_table_markdown())
        return 0
    check_connect_url(args.connect)
    source = args.scenario
    if source is None:
        raise JetracerError("name a scenario: a built-in name or a .toml file")
    overrides = dict(config.parse_assignment(item) for item in args.set)
    if args.plant:
        overrides["plant.kind"] = args.plant
    if args.trials is not None:
        overrides["ilc.trials"] = args.trials
    if args.seed is not None:
        overrides["seed"] = args.seed
    scenario = config.load(source, overrides)
    out = args.out or Path("runs") / f"{scenario.name}-{scenario.plant.kind}"
    from sim.run.rundir import check_out_dir

    check_out_dir(out, args.force)  # before the design and the plant are built
    from scenarios.guard import check_creatable

    check_creatable(out)  # /proc/x passes os.access as root: try it, leave nothing
    check_viewer_reachable(args.connect)
    from sim.recording import writer

    if not args.no_recording and writer.wanted(scenario, args.connect):
        writer.prestart()  # its imports overlap the design (sim/recording/writer.py)
    from sim.run.runner import describe, execute, prepare, progress_printer

    prep = prepare(scenario, cache=not args.no_cache)
    sys.stderr.write(describe(prep) + "\n")
    if prep.design_cache is not None:
        sys.stderr.write(prep.design_cache.line() + "\n")
    for problem in prep.feasibility.problems():
        sys.stderr.write(f"feasibility: {problem}\n")
    summary = execute(
        prep,
        out,
        recording=not args.no_recording,
        figures=not args.no_figures,
        connect=args.connect,
        progress=None if args.quiet else progress_printer(),
        force=args.force,
    )
    from sim.robots import robot

    if robot(scenario.plant.kind).dynamics:  # a MuJoCo plant: MuJoCo's warnings
        from sim.robots.jetracer.plant import MUJOCO_WARNINGS

        line = MUJOCO_WARNINGS.summary_line()
        if line:
            sys.stderr.write(line + "\n")
    if not summary["trials"]:
        print(f"{summary['status']}: {summary['status_reason']} -> {out}")
        return 0
    last = summary["trials"][-1]
    print(
        f"{summary['status']}: {summary['status_reason']}; trial {last['trial']} "
        f"rms_error {_num(last['rms_error'])}, rms_position_error "
        f"{_num(last['rms_position_error'])} m -> {out}"
    )
    return 0


def _num(value: float | None) -> str:
    """A metric of summary.json: None there is a non-finite value (a diverged trial)."""
    return "non-finite (diverged)" if value is None else f"{value:.3e}"


def check_connect_url(url: str | None) -> None:
    """--connect takes a rerun gRPC URL, rerun+http(s)://host:port/proxy."""
    if url is None:
        return
    from urllib.parse import urlsplit

    from ilc.errors import JetracerError

    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        parts, port = None, None
    if parts is None or parts.scheme not in ("rerun+http", "rerun+https") or not parts.hostname:
        raise JetracerError(
            f"--connect {url!r} is not a rerun viewer URL; give rerun+http://HOST:PORT/proxy "
            "(the viewer prints it; default rerun+http://127.0.0.1:9876/proxy)"
        )
    del port


#: seconds to wait for the viewer's TCP port to answer (a local viewer answers in < 1 ms)
CONNECT_TIMEOUT = 2.0


def check_viewer_reachable(url: str | None) -> None:
    """Refuse --connect to a viewer that is not there, before anything is written: rerun's
    gRPC sink would retry in the background, log its own five lines and fail the run at
    its end, leaving a run directory whose recording lacks the stream."""
    if url is None:
        return
    import socket
    from urllib.parse import urlsplit

    from ilc.errors import JetracerError

    parts = urlsplit(url)
    port = parts.port or (443 if parts.scheme == "rerun+https" else 80)
    try:
        with socket.create_connection((parts.hostname, port), timeout=CONNECT_TIMEOUT):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise JetracerError(
            f"--connect: no rerun viewer answers at {url} ({why}); start one with `rerun` "
            "(it listens on rerun+http://127.0.0.1:9876/proxy), or run without --connect"
        ) from None
