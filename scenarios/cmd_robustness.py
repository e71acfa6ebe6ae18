"""`jetracer-ilc robustness RUN_DIR --cars N`: a run's learned schedule on many cars."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    from scenarios.guard import add_backend_options

    p = sub.add_parser(
        "robustness",
        help="play a run's learned schedule open loop on many cars drawn from a spread",
        description="Export the run's learned schedule (as `export` writes it, at --period) "
        "and play it once, open loop, on N MuJoCo cars whose parameters are drawn from a "
        "spread (default: the envelope of docs/robot_loop.md: chassis 0.7-1.6 kg, motor gain "
        "+-30 %%, servo lag 10-40 ms, trim +-0.05 rad, floor mu 0.5-1.0), on local cores or a "
        "Dask cluster. Writes schedule.csv, cars.csv, report.md (median, 90th percentile, "
        "worst; per key over its quartiles), summary.json and figures/robustness.png.",
    )
    p.add_argument("run", type=Path, help="run directory of a MuJoCo run (its schedule)")
    p.add_argument("--cars", type=int, default=100, help="cars to draw (default %(default)s)")
    p.add_argument(
        "--spread",
        action="append",
        default=[],
        metavar="KEY=LO:HI",
        help="draw scenario KEY uniformly from LO..HI (repeat per key); any --spread replaces "
        "the default envelope",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    p.add_argument(
        "--within",
        type=float,
        default=0.03,
        help="m, the error the report counts cars within (default %(default)s)",
    )
    p.add_argument("--trial", type=int, help="trial whose schedule to play (default: the last)")
    p.add_argument("--period", type=float, default=0.06, help="s, schedule period (default 0.06)")
    p.add_argument("--out", type=Path, help="folder (default runs/robustness-<run>)")
    p.add_argument("--force", action="store_true", help="replace an earlier robustness folder")
    add_backend_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    import math
    import shutil

    from ilc.errors import JetracerError
    from sim.run.rundir import check_writable, load_summary
    from sim.scenario import config
    from sim.sweeps.robustness import check_spreads, envelope, parse_spread, run_robustness
    from sim.sweeps.sweep_exec import make_backend

    if not 1 <= args.cars <= 100_000:
        raise JetracerError(f"--cars must lie in 1..100000, got {args.cars}")
    if not (math.isfinite(args.within) and args.within > 0):
        raise JetracerError(f"--within must be a distance > 0 in m, got {args.within}")
    run = args.run
    summary = load_summary(run)  # a run directory, finished or killed
    scenario_file = run / "scenario.toml"
    if not scenario_file.is_file():
        raise JetracerError(f"{run} has no scenario.toml; give a run directory")
    scenario = config.load(str(scenario_file))
    from sim.robots import kinds_where, robot

    if not robot(scenario.plant.kind).fitted:  # sim/robots: the cars robustness draws
        cars = kinds_where(lambda r: r.fitted)
        raise JetracerError(
            f"{run} ran on the {scenario.plant.kind} plant: the cars are MuJoCo cars; give a "
            f"run with plant.kind = {cars} (or replay its schedule with `replay --plant "
            f"{kinds_where(lambda r: r.fitted, quote=False)}`)"
        )
    if not summary.get("trials"):
        raise JetracerError(f"{run} has no finished trial to take a schedule from")
    spreads = tuple(parse_spread(t) for t in args.spread) or envelope(scenario.plant.model)
    check_spreads(str(scenario_file), spreads)
    out = args.out or Path("runs") / f"robustness-{run.resolve().name}"
    check_writable(out)
    if out.exists() and any(out.iterdir()):
        if not (out / "cars.csv").is_file():
            raise JetracerError(f"--out {out} is not empty and holds no robustness result")
        if not args.force:
            raise JetracerError(f"{out} holds an earlier robustness result; --force replaces it")
    tmp = out.parent / f".{out.name}.tmp-{__import__('os').getpid()}"
    backend = make_backend(args.workers, args.scheduler)
    try:
        if not args.quiet:
            sys.stderr.write(f"robustness: {args.cars} cars on {backend.name}\n")

        def progress(done: int, total: int) -> None:
            if not args.quiet and (done == total or done % 10 == 0):
                sys.stderr.write(f"  {done}/{total} played\n")

        _, summary = run_robustness(
            run, tmp, spreads, args.cars, args.seed, backend,
            within=args.within, period=args.period, trial=args.trial, progress=progress,
        )  # fmt: skip
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        backend.close()
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    st = summary["stats"]
    print(
        f"{st['cars']} cars: nominal {100 * st['nominal']:.2f} cm, median {100 * st['median']:.2f}"
        f", 90th percentile {100 * st['p90']:.2f}, worst {100 * st['worst']:.2f} cm "
        f"({st['failed']} failed); {st['held']} within {100 * st['within']:g} cm; "
        f"{summary['wall_time']:.1f} s -> {out}/report.md"
    )
    return 0
