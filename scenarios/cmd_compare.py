"""`jetracer-ilc compare RUN_DIR...`: a table and a figure of error per trial for several runs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="compare finished runs",
        description="Print a markdown table (final error, floor = mean of the last 5 trials, "
        "trials to 1e-2 / 1e-3 rms_error and to 5 cm / 1 cm position error, wall time per "
        "trial) and write a figure of the error per trial.",
    )
    p.add_argument("runs", nargs="+", type=Path, help="run directories")
    p.add_argument("--labels", help="comma-separated labels, one per run")
    p.add_argument("--out", type=Path, help="folder for compare.png and compare.json")
    p.add_argument("--json", action="store_true", help="print the rows as JSON instead")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ilc.errors import JetracerError
    from sim.run.compare import markdown_table, row

    labels = args.labels.split(",") if args.labels else [None] * len(args.runs)
    if len(labels) != len(args.runs):
        raise JetracerError(f"--labels has {len(labels)} names for {len(args.runs)} runs")
    if args.out:
        from scenarios.guard import check_creatable

        check_creatable(args.out)  # /proc/x passes os.access as root: try it, leave nothing
    from sim.run.progress import Progress

    progress = Progress("compare", len(args.runs))
    rows = []
    for r, lab in zip(args.runs, labels, strict=True):
        rows.append(row(r, lab))
        progress.step(f"read {r}")
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(markdown_table(rows))
    if args.out:
        from sim.figures import render_comparison

        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "compare.json").write_text(json.dumps(rows, indent=1))
        render_comparison(args.out / "compare.png", rows)
    return 0
