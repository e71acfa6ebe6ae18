"""`jetracer-ilc sweep SWEEP.toml`: many scenarios on local cores or a Dask cluster."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from scenarios.guard import add_backend_options

    p = sub.add_parser(
        "sweep",
        help="run a robustness sweep (many scenarios) on local cores or a Dask cluster",
        description="Expand a sweep file (base scenario + grid / random axes over scenario "
        "keys, docs/sweeps.md) into runs, validate every one, run them in parallel and write "
        "rows/, results.parquet, results.csv, figures/ and report.md into the sweep directory.",
    )
    p.add_argument("sweep", type=Path, help="sweep file (.toml)")
    add_backend_options(p)
    p.add_argument("--out", type=Path, help="sweep directory (default runs/sweeps/<name>)")
    p.add_argument("--resume", action="store_true", help="skip runs whose row exists")
    p.add_argument("--recordings", action="store_true", help="write each run's recording.rrd")
    p.add_argument("--figures", action="store_true", help="render each run's figures")
    p.add_argument("--dry-run", action="store_true", help="validate, list the runs, write nothing")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from ilc.errors import JetracerError
    from sim.sweeps.sweep import load_sweep, plan

    try:
        from sim.sweeps.sweep_exec import check_sweep_dir, make_backend, run_sweep
    except ImportError as exc:
        raise JetracerError(
            f"the sweep command needs {exc.name}: pip install 'dask[distributed]' pyarrow "
            "(the 'sweep' extra)"
        ) from None

    sweep = load_sweep(args.sweep)
    runs = plan(sweep)  # every scenario validated before anything is written
    if args.dry_run:
        for r in runs:
            values = ", ".join(f"{k}={v!r}" for k, v in r.params)
            print(f"{r.run_id}  {values}")
        print(f"{len(runs)} runs")
        return 0
    out = args.out or Path("runs") / "sweeps" / sweep.name
    check_sweep_dir(out, sweep, runs, args.resume)  # before a cluster starts; writes nothing
    backend = make_backend(args.workers, args.scheduler)
    try:
        if not args.quiet:
            sys.stderr.write(f"sweep '{sweep.name}': {len(runs)} runs on {backend.name}\n")
        result = run_sweep(
            sweep,
            runs,
            out,
            backend,
            resume=args.resume,
            recording=args.recordings,
            figures=args.figures,
            progress=not args.quiet,
        )
    finally:
        backend.close()
    print(
        f"{result.rows}/{result.planned} rows ({result.ran} run, {result.skipped} resumed, "
        f"{result.failed} failed; {result.designs_solved} designs solved) -> {result.table}, "
        f"{result.report}"
    )
    if result.lost:
        sys.stderr.write(
            f"jetracer-ilc: {result.lost} runs lost (a worker or the scheduler went away); "
            "finished rows are kept: rerun with --resume\n"
        )
        return 1
    return 0
