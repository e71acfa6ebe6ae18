"""`jetracer-ilc calibrate --out DIR`: calibration schedules for the lab
(sim/lab/calibration.py)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="write short schedules that excite what fit-car needs (speed steps, circles, slalom)",
        description="Write calibration schedules for the car of the scenario: speed steps on a "
        "straight line, constant-steering circles both ways at two speeds, a slalom; each from "
        "rest at a stated pose, within the vehicle's speed and steering limits, its commanded "
        "path 0.3 m inside the floor; and README.md saying how to play and log them and the "
        "fit-car command that takes the logs.",
    )
    p.add_argument("--out", type=Path, required=True, help="folder for the schedules and README.md")
    p.add_argument(
        "--floor",
        default="4x3",
        metavar="WxH",
        help="floor size in m, W along x (default %(default)s: a lab floor)",
    )
    p.add_argument(
        "--scenario",
        default="ellipse_robot",
        help="built-in name or .toml giving the vehicle's limits and period (default %(default)s)",
    )
    p.add_argument("--force", action="store_true", help="replace the schedules of an earlier run")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ilc.errors import JetracerError
    from sim.lab.calibration import calibration_runs, parse_floor, readme, write_runs
    from sim.run.rundir import check_writable
    from sim.scenario import config

    floor = parse_floor(args.floor)
    scenario = config.load(args.scenario)
    period = float(scenario.plant.control_period)
    runs = calibration_runs(scenario.vehicle, period, floor)
    out = check_writable(args.out)
    names = [f"{r.name}.csv" for r in runs] + ["README.md"]
    if out.is_dir() and not args.force:
        taken = [n for n in names if (out / n).exists()]
        if taken:
            raise JetracerError(f"--out {out} already holds {taken[0]}; --force replaces it")
    paths = write_runs(out, runs, scenario.vehicle, readme(runs, floor, args.scenario))
    for r in runs:
        print(f"  {r.name}.csv: {r.duration:.1f} s, start x={r.start[0]:.2f} y={r.start[1]:.2f}")
    print(f"{len(runs)} schedules, {sum(r.duration for r in runs):.1f} s in all -> {paths[-1]}")
    return 0
