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
    from sim.schedule import export_schedule

    out = export_schedule(
        args.run,
        args.out or args.run / "schedule.csv",
        args.period,
        args.trial,
        allow_unsafe=args.allow_unsafe,
    )
    print(out)
    return 0
