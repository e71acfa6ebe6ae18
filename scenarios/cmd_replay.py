"""`jetracer-ilc replay SCHEDULE.csv --plant mujoco`: play an external schedule open loop."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="play a schedule CSV open loop on a plant and write a run directory",
        description="Play a schedule (export's or learn's CSV: columns t, v, delta; each value "
        "held until the next) open loop on the plant for one trial, measured against the "
        "scenario's reference, and write a run directory as `run` does.",
    )
    p.add_argument("schedule", type=Path, help="schedule CSV (t, v, delta, ...)")
    p.add_argument(
        "--scenario",
        default="ellipse_robot",
        help="built-in name or .toml giving the reference, the car and the plant settings "
        "(default %(default)s)",
    )
    p.add_argument("--plant", choices=("kinematic", "mujoco"), help="override plant.kind")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (as for run)")  # fmt: skip
    p.add_argument(
        "--out", type=Path, help="run directory (default runs/replay-<schedule>-<plant>)"
    )
    p.add_argument("--force", action="store_true", help="replace an earlier run in --out")
    p.add_argument("--no-recording", action="store_true", help="do not write recording.rrd")
    p.add_argument("--no-figures", action="store_true", help="do not render figures")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from sim import config
    from sim.robot_loop import replay_overrides, with_schedule
    from sim.rundir import check_out_dir
    from sim.runner import execute, prepare

    overrides = dict(config.parse_assignment(a) for a in args.set)
    if args.plant:
        overrides["plant.kind"] = args.plant
    overrides.update(replay_overrides())
    scenario = config.load(args.scenario, overrides)
    out = args.out or Path("runs") / f"replay-{args.schedule.stem}-{scenario.plant.kind}"
    check_out_dir(out, args.force)
    prep, extra = with_schedule(prepare(scenario), args.schedule)
    summary = execute(
        prep,
        out,
        recording=not args.no_recording,
        figures=not args.no_figures,
        extra=extra,
        force=args.force,
    )
    m = summary["trials"][-1]
    failed = f" FAILED: {m['failed']}" if m.get("failed") else ""
    print(
        f"replayed {args.schedule} on {scenario.plant.kind}: rms_error {m['rms_error']:.3e}, "
        f"rms_position_error {m['rms_position_error']:.3e} m{failed} -> {out}"
    )
    return 0
