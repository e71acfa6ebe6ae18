"""`jetracer-ilc export RUN_DIR --period 0.06`: the learned schedule for the car, as CSV."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="export a run's learned schedule as CSV",
        description="Write the input the car received in the last trial (or --trial K) as CSV "
        "columns t, v, delta, delta_left, delta_right, wheel_speed, sampled and held at "
        "--period seconds: ready to play open loop on the robot. Only a trial that finished "
        "with every value finite and within the vehicle's limits is written.",
    )
    p.add_argument("run", type=Path, help="run directory")
    p.add_argument("--period", type=float, default=0.06, help="s, default 0.06 (robot loop)")
    p.add_argument("--trial", type=int, help="trial to export (default: the last)")
    p.add_argument("--out", type=Path, help="CSV path (default RUN/schedule.csv)")
    p.add_argument(
        "--allow-unsafe",
        action="store_true",
        help="write a trial that failed or leaves the vehicle's limits anyway (the CSV then "
        "starts with a line '# UNSAFE (--allow-unsafe): <why>')",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from sim.run.schedule import export_schedule

    target = args.out or args.run / "schedule.csv"
    check_replaceable(target)
    if target.parent.is_dir():  # (a missing folder: export_schedule says so)
        from scenarios.guard import check_creatable

        check_creatable(target.parent, "the folder of --out")  # /proc passes os.access
    out = export_schedule(
        args.run,
        target,
        args.period,
        args.trial,
        allow_unsafe=args.allow_unsafe,
    )
    print(out)
    return 0


def check_replaceable(out: Path) -> None:
    """Refuse an --out that names an existing file other than a schedule (its first line
    that is not a comment is the schedule's column header): export replaces only its own
    CSVs, never a run's summary.json, a camera log or any other file."""
    from ilc.errors import JetracerError
    from sim.robots import ROBOTS

    if not out.is_file():
        return  # a new file (a directory or a missing folder: export_schedule says so)
    try:
        with out.open("rb") as fh:
            head = fh.read(4096).decode("utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise JetracerError(f"--out {out}: cannot read it ({exc.strerror or exc})") from None
    first = next((line for line in head if not line.startswith("#")), "")
    if first.strip() not in {",".join(r.export) for r in ROBOTS.values()}:
        raise JetracerError(
            f"--out {out} exists and is not a schedule (export replaces only its own CSVs); "
            "choose another path, or move the file away"
        )
