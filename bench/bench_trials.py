"""What one more trial costs a whole run (issue 14): marginal wall time per trial over
trials 21-200 against the trial's own compute, kinematic plant, fixed step.

A run is `sim.run.runner.execute` as `jetracer-ilc run ellipse --set plant.integrator=fixed
--no-recording --no-figures --quiet` calls it: learning update, metrics, the run directory
(per-trial store, summary, the final trials.npz) included. In one process, alternately, a
20-trial and a 200-trial run of the same prepared scenario; the marginal cost per trial is
(T_200 - T_20) / 180, the trial's own compute the mean `wall_time` metric (plant stepping
and controller: `run_trial`) of trials 21-200 of the 200-trial run. Each repetition gives
one ratio; the median over repetitions is printed. Target: ratio <= 1.5.

Run: python bench/bench_trials.py [--reps 5] [--out /tmp/bench_trials]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from sim.run.runner import execute, prepare
from sim.scenario import config

SHORT, LONG = 20, 200


def timed_run(n: int, out: Path) -> tuple[float, list[dict]]:
    prep = prepare(config.load("ellipse", {"plant.integrator": "fixed", "ilc.trials": n}))
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    summary = execute(prep, out, recording=False, figures=False, progress=None)
    wall = time.perf_counter() - t0
    assert len(summary["trials"]) == n, summary["status_reason"]
    return wall, summary["trials"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--out", type=Path, default=None, help="scratch folder (default: a temp)")
    args = ap.parse_args()
    scratch = args.out or Path(tempfile.mkdtemp(prefix="bench_trials_"))
    timed_run(3, scratch / "warm")  # imports, caches
    ratios, marginals, owns = [], [], []
    for rep in range(args.reps):
        t_short, _ = timed_run(SHORT, scratch / "short")
        t_long, metrics = timed_run(LONG, scratch / "long")
        marginal = (t_long - t_short) / (LONG - SHORT)
        own = statistics.fmean(m["wall_time"] for m in metrics[SHORT:])
        ratios.append(marginal / own)
        marginals.append(marginal)
        owns.append(own)
        print(
            f"rep {rep + 1}: T_{SHORT} {t_short:.3f} s, T_{LONG} {t_long:.3f} s, marginal "
            f"{1e3 * marginal:.2f} ms/trial, own {1e3 * own:.2f} ms/trial, "
            f"ratio {marginal / own:.3f}",
            flush=True,
        )
    shutil.rmtree(scratch, ignore_errors=True)
    print(
        f"median over {args.reps} reps: marginal {1e3 * statistics.median(marginals):.2f} "
        f"ms/trial, own compute {1e3 * statistics.median(owns):.2f} ms/trial, "
        f"ratio {statistics.median(ratios):.3f} (target <= 1.5)"
    )


if __name__ == "__main__":
    main()
