"""`jetracer-ilc rehearse SCENARIO --robot ROBOT.toml`: the robot's protocol through files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "rehearse",
        help="rehearse the real-robot loop end to end through files on a simulated robot",
        description="Before the lab (docs/robot_loop.md): each turn `learn` writes the "
        "schedule from SCENARIO's law, the robot scenario (its own car, floor and camera) "
        "plays it open loop as `replay` does, its measured pose is written as the camera's "
        "log (t, x, y, theta), and the next `learn` reads it. One line per turn; the robot's "
        "trials are a run directory as `run` writes it, the loop's files in its loop/ folder.",
    )
    p.add_argument("scenario", help="what learn learns with: built-in name or .toml")
    p.add_argument(
        "--robot",
        required=True,
        metavar="ROBOT.toml",
        help="the robot: a built-in name or .toml with the same reference and control period",
    )
    p.add_argument(
        "--trials", type=int, metavar="N", help="turns (default: the robot's ilc.trials)"
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of SCENARIO (as for learn)")  # fmt: skip
    p.add_argument("--out", type=Path, help="run directory (default runs/rehearse-<scenario>)")
    p.add_argument("--force", action="store_true", help="replace an earlier run in --out")
    p.add_argument("--no-recording", action="store_true", help="do not write recording.rrd")
    p.add_argument("--no-figures", action="store_true", help="do not render figures")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from sim.lab.robot_loop import rehearsal_overrides, rehearse
    from sim.run.rundir import check_out_dir
    from sim.scenario import config

    scenario = config.load(args.scenario, dict(config.parse_assignment(a) for a in args.set))
    robot = config.load(args.robot, rehearsal_overrides(args.trials))
    out = args.out or Path("runs") / f"rehearse-{scenario.name}"
    check_out_dir(out, args.force)

    def turn(k: int, n: int, m: dict) -> None:
        failed = f"  FAILED: {m['failed']}" if m.get("failed") else ""
        sys.stderr.write(
            f"turn {k:3d}/{n}  schedule_{k}.csv on the robot: rms_error {m['rms_error']:.3e}  "
            f"rms_position {m['rms_position_error']:.3e} m{failed}\n"
        )

    summary = rehearse(
        scenario,
        robot,
        out,
        recording=not args.no_recording,
        figures=not args.no_figures,
        force=args.force,
        progress=turn,
    )
    last = summary["trials"][-1] if summary["trials"] else None
    tail = (
        f"; turn {last['trial']} rms_position_error {last['rms_position_error']:.3e} m"
        if last and last.get("rms_position_error") is not None
        else ""
    )
    print(f"{summary['status']}: {summary['status_reason']}{tail} -> {out}")
    return 0
