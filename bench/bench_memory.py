"""Memory of a long run stays flat (issue 14): peak RSS of a 1000-trial kinematic run
against a 100-trial run of the same scenario.

Each run is `sim.run.runner.execute` (as `jetracer-ilc run ellipse --set
plant.integrator=fixed --trials N --no-recording --no-figures --quiet` calls it) in a
fresh child process, so each peak (ru_maxrss of that child) is the run's own, imports
included; the two are measured side by side, alternately, and the median ratio over
repetitions is printed. Target: peak RSS(1000) <= 1.5 x peak RSS(100).

Run: python bench/bench_memory.py [--reps 3]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = """
import sys
from pathlib import Path
from sim.scenario import config
from sim.run.runner import execute, prepare
n, out = int(sys.argv[1]), Path(sys.argv[2])
prep = prepare(config.load("ellipse", {"plant.integrator": "fixed", "ilc.trials": n}))
summary = execute(prep, out, recording=False, figures=False, progress=None)
assert len(summary["trials"]) == n, summary["status_reason"]
import resource
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)  # KiB on Linux
"""


def measure(n: int, out: Path) -> float:
    """Peak RSS (MiB) of an n-trial run, in a child that reports its own ru_maxrss."""
    res = subprocess.run(
        [sys.executable, "-c", CHILD, str(n), str(out)], check=True, capture_output=True, text=True
    )
    return int(res.stdout.split()[-1]) / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args()
    ratios = []
    with tempfile.TemporaryDirectory(prefix="bench_memory_") as tmp:
        for rep in range(args.reps):
            small = measure(100, Path(tmp) / f"small{rep}")
            large = measure(1000, Path(tmp) / f"large{rep}")
            ratios.append(large / small)
            print(
                f"rep {rep + 1}: peak RSS 100 trials {small:.0f} MiB, 1000 trials "
                f"{large:.0f} MiB, ratio {large / small:.3f}",
                flush=True,
            )
    print(f"median over {args.reps} reps: ratio {statistics.median(ratios):.3f} (target <= 1.5)")


if __name__ == "__main__":
    main()
