"""What a run costs beyond its trials (issue 27), each command a fresh process as a user runs it.

1. `run ellipse_robot` (50 MuJoCo trials, figures and recording): wall time against the
   sum of its trials' wall times (summary.json), target <= 1.25x; the figures' time, from
   summary.json written (the run writes it before the figures) to the last figure file,
   target <= 0.5 s. The design is cached (a run before it).
2. `run ellipse_robot --trials 1 --no-figures --no-recording`: wall time with the design
   cached (warm, target < 1.0 s) and with an empty cache (cold, target < 1.3 s).
3. A cold design of ellipse_robot (4 sectors, lag model, objective) in a fresh process,
   the imports excluded: sim.run.design_cache.design with the cache off, target < 0.3 s.
4. With --sweep: a 100-run sweep over friction x speed whose 4 speeds are 4 distinct
   designs (1 kinematic trial per run), on the local pool of 2 workers and on a Dask
   LocalCluster of 2 workers, each with an empty cache: the designs it solved (target 4).

Every cache is a temporary folder (JETRACER_ILC_CACHE_DIR), never the user's. Prints the
figures and ratios; no assertion (timings depend on the machine and its load).
Run: python bench/bench_run_cost.py [--reps 3] [--sweep]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "scenarios"]
TARGETS = {"ratio": 1.25, "figures": 0.5, "warm": 1.0, "cold": 1.3, "design": 0.3}


def _run(args: list[str], cache: str) -> float:
    env = {**os.environ, "JETRACER_ILC_CACHE_DIR": cache, "MPLBACKEND": "Agg"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    t0 = time.perf_counter()
    res = subprocess.run([*CLI, *args], capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{res.stderr}")
    return wall


def main_job(reps: int, tmp: Path) -> None:
    cache = str(tmp / "cache-main")
    _run(["design", "--sectors", "1"], cache)  # warm the interpreter's file cache
    out = tmp / "robot"
    _run(["run", "ellipse_robot", "--trials", "1", "--out", str(out), "--force"], cache)
    ratios, figs = [], []
    for _ in range(reps):
        wall = _run(["run", "ellipse_robot", "--out", str(out), "--force", "--quiet"], cache)
        summary = out / "summary.json"
        trials = sum(m["wall_time"] for m in json.loads(summary.read_text())["trials"])
        last = max(p.stat().st_mtime for p in (out / "figures").glob("*.png"))
        ratios.append((wall, trials, wall / trials))
        figs.append(last - summary.stat().st_mtime)
    for (wall, trials, ratio), fig in zip(ratios, figs, strict=True):
        print(
            f"run ellipse_robot: wall {wall:.2f} s, trials {trials:.2f} s, ratio {ratio:.3f} "
            f"(target {TARGETS['ratio']}), figures {fig:.2f} s (target {TARGETS['figures']})"
        )


def one_trial(reps: int, tmp: Path) -> None:
    args = ["run", "ellipse_robot", "--trials", "1", "--no-figures", "--no-recording"]
    warm, cold = [], []
    for i in range(reps):
        out = ["--out", str(tmp / f"one-{i}"), "--force", "--quiet"]
        cache = str(tmp / f"cache-one-{i}")
        cold.append(_run([*args, *out], cache))
        warm.append(_run([*args, *out], cache))
    print(
        f"run ellipse_robot --trials 1 --no-figures --no-recording: warm (cached design) "
        f"median {statistics.median(warm):.3f} s {[round(w, 3) for w in warm]} (target < "
        f"{TARGETS['warm']}); cold median {statistics.median(cold):.3f} s "
        f"{[round(c, 3) for c in cold]} (target < {TARGETS['cold']})"
    )


DESIGN = """
import time, sys
from sim.run import build
from sim.scenario import config
s = config.load("ellipse_robot")
from sim.run.design_cache import design
from ilc.objective import DesignObjective, LagRange
import ilc.design, ilc.conic, numpy, scipy.linalg, scipy.sparse, clarabel  # imports excluded
t0 = time.perf_counter()
sched, d = build.gains(s, cache=False)
print(time.perf_counter() - t0, "cvxpy" in sys.modules)
"""


def cold_design(reps: int) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    times = []
    for _ in range(reps):
        res = subprocess.run([sys.executable, "-c", DESIGN], capture_output=True, text=True,
                             env=env, cwd=ROOT, check=True)  # fmt: skip
        sec, cvx = res.stdout.split()
        times.append(float(sec))
    print(
        f"cold design of ellipse_robot (fresh process, imports excluded, cvxpy imported: {cvx})"
        f": median {statistics.median(times):.3f} s {[round(t, 3) for t in times]} (target < "
        f"{TARGETS['design']})"
    )


SWEEP = """name = "friction-speed-4-designs"
base = "ellipse"
[set]
"plant.integrator" = "fixed"
"ilc.trials" = 1
[grid]
"plant.friction" = [{friction}]
"reference.duration" = [6.0, 8.0, 10.0, 12.0]
"""


def sweep(tmp: Path) -> None:
    from sim.sweeps import sweep as sw
    from sim.sweeps.sweep_exec import DaskBackend, LocalPool, run_sweep

    friction = ", ".join(f"{0.4 + 0.025 * i:.3f}" for i in range(25))
    path = tmp / "sweep.toml"
    path.write_text(SWEEP.format(friction=friction))
    spec = sw.load_sweep(path)
    runs = sw.plan(spec)
    backends = (
        ("local pool, 2 workers", lambda: LocalPool(2)),
        ("Dask LocalCluster, 2 workers", lambda: DaskBackend("local:2")),
    )
    for name, make in backends:
        os.environ["JETRACER_ILC_CACHE_DIR"] = str(tmp / f"cache-{name.split()[0]}")
        backend = make()
        try:
            res = run_sweep(spec, runs, tmp / f"out-{name.split()[0]}", backend, progress=False)
        finally:
            backend.close()
        print(
            f"sweep of {len(runs)} runs ({name}): {res.designs_solved} designs solved "
            f"(target 4), {res.failed} failed, {res.elapsed:.1f} s"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--sweep", action="store_true", help="also the 100-run sweep")
    ap.add_argument("--only", choices=("main", "one", "design"), default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if args.only in (None, "design"):
            cold_design(args.reps)
        if args.only in (None, "one"):
            one_trial(args.reps, tmp)
        if args.only in (None, "main"):
            main_job(args.reps, tmp)
        if args.sweep:
            sweep(tmp)


if __name__ == "__main__":
    main()
