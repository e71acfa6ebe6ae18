"""Parallel efficiency and executor overhead of `jetracer-ilc sweep` (issue 7).

1. Efficiency of 2 local workers against 1 on CPU-bound runs (MuJoCo ellipse runs when the
   MuJoCo plant works, else kinematic RK45 runs): efficiency = T1 / (2 T2), target >= 0.85.
2. Dask's overhead per task: the same runs on a LocalCluster of 2 single-threaded worker
   processes against the local pool of 2, per task and against a run's wall time; and tiny
   no-op tasks for the pure cost of a task (throughput of many, latency of one at a time).

Every backend is warmed first (workers started, sim.run.runner imported), so the times are of
the sweep loop alone (sim.sweeps.sweep_exec.run_sweep's elapsed: submit to the last row). Prints
figures only: no assertion (timings depend on the machine and its load; `uptime` is
printed before and after).
Run: python bench/bench_sweep.py [--runs 8] [--trials 5] [--plant auto|mujoco|kinematic]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from sim.sweeps import sweep as sw
from sim.sweeps.sweep_exec import DaskBackend, LocalPool, noop, run_sweep


def warm() -> None:
    """Import and build what a run does (design, certificate, plant), in the worker, so no
    timed run pays for it; the short sleep spreads these tasks over every worker."""
    from sim.run.runner import prepare
    from sim.scenario import config

    prepare(config.load("ellipse", {"ilc.trials": 1}))
    time.sleep(0.3)


def mujoco_works() -> bool:
    try:
        from sim.run.runner import prepare
        from sim.scenario import config

        prepare(config.load("ellipse_slow", {"plant.kind": "mujoco", "ilc.trials": 1}))
        return True
    except Exception as exc:  # the bench falls back, saying why
        print(f"MuJoCo plant not usable here ({type(exc).__name__}: {exc}); kinematic RK45 runs")
        return False


def workload(runs: int, trials: int, plant: str) -> tuple[sw.Sweep, str]:
    """`runs` equal-length runs differing only in the first trial's speed (so no two runs
    are the same task)."""
    if plant == "mujoco":
        fixed = {"plant.kind": "mujoco", "ilc.trials": trials, "allow_infeasible": True}
        base, what = "ellipse_slow", f"MuJoCo ellipse_slow (T = 28 s, 60 ms), {trials} trials"
    else:
        fixed = {"plant.integrator": "rk45", "ilc.trials": trials}
        base, what = "ellipse", f"kinematic RK45 ellipse (T = 2 pi s), {trials} trials"
    values = (
        [0.15 + 0.001 * i for i in range(runs)]
        if plant == "mujoco"
        else [1.0 + 0.001 * i for i in range(runs)]
    )
    raw = {"base": base, "set": fixed, "grid": {"initial_input.v": values}}
    return sw.parse_sweep(raw, "bench"), what


def timed_sweep(backend, sweep: sw.Sweep, tmp: Path, tag: str) -> tuple[float, list[float]]:
    """(sweep loop seconds, wall time of every run)."""
    import pyarrow.parquet as pq

    res = run_sweep(sweep, sw.plan(sweep), tmp / tag, backend, progress=False)
    table = pq.read_table(res.table)
    statuses = set(table.column("status").to_pylist())
    if "failed" in statuses:
        print(f"  warning: failed runs in {tag}: {table.column('reason').to_pylist()}")
    return res.elapsed, table.column("wall_time").to_pylist()


def warm_backend(backend, n: int) -> None:
    for f in backend.as_completed([backend.submit(warm) for _ in range(4 * n)]):
        backend.outcome(f)


def noop_overhead(backend, n: int) -> tuple[float, float]:
    """(s per task with n no-op tasks in flight, s per round trip of one at a time)."""
    t0 = time.perf_counter()
    for f in backend.as_completed([backend.submit(noop, i) for i in range(n)]):
        backend.outcome(f)
    many = (time.perf_counter() - t0) / n
    trips = []
    for i in range(50):
        t0 = time.perf_counter()
        f = backend.submit(noop, i)
        for g in backend.as_completed([f]):
            backend.outcome(g)
        trips.append(time.perf_counter() - t0)
    return many, statistics.median(trips)


def spin(n: int = 10_000_000) -> float:
    """Seconds of a pure-Python busy loop: the machine's control (no memory traffic)."""
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def cpu_control() -> tuple[float, float]:
    """(busy loop alone, the slower of two at once) on 2 pool workers: how much of a second
    core this machine gives right now (1.0 = a free core each)."""
    pool = LocalPool(2)
    try:
        list(pool._pool.map(spin, [1000, 1000]))
        one = pool._pool.submit(spin).result()
        two = max(pool._pool.map(spin, [10_000_000, 10_000_000]))
    finally:
        pool.close()
    return one, two


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="runs per sweep (even)")
    ap.add_argument("--trials", type=int, default=5, help="ILC trials per run")
    ap.add_argument("--plant", choices=("auto", "mujoco", "kinematic"), default="auto")
    ap.add_argument("--noops", type=int, default=500, help="no-op tasks for the overhead")
    args = ap.parse_args()
    plant = args.plant
    if plant == "auto":
        plant = "mujoco" if mujoco_works() else "kinematic"
    sweep, what = workload(args.runs, args.trials, plant)
    print(f"cores usable: {len(os.sched_getaffinity(0))}; load before: {uptime()}")
    print(f"workload: {args.runs} runs of {what}")
    one, two = cpu_control()
    print(
        f"control: busy loop {one:.3f} s alone, {two:.3f} s two at once "
        f"(ratio {one / two:.2f}; 1.00 = two free cores)"
    )
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        results = {}
        for tag, make in (
            ("pool1", lambda: LocalPool(1)),
            ("pool2", lambda: LocalPool(2)),
            ("dask2", lambda: DaskBackend("local:2")),
        ):
            t0 = time.perf_counter()
            backend = make()
            n = backend.slots()
            warm_backend(backend, n)
            start = time.perf_counter() - t0
            try:
                elapsed, walls = timed_sweep(backend, sweep, tmp, tag)
                many, trip = noop_overhead(backend, args.noops) if tag != "pool1" else (0, 0)
            finally:
                backend.close()
            results[tag] = (elapsed, walls, many, trip)
            print(
                f"{tag}: start + warm {start:.2f} s; sweep {elapsed:.2f} s; run wall time "
                f"median {statistics.median(walls):.3f} s (sum {sum(walls):.2f} s)"
                + (
                    f"; no-op: {1e3 * many:.3f} ms/task ({args.noops} in flight), "
                    f"round trip {1e3 * trip:.2f} ms"
                    if tag != "pool1"
                    else ""
                )
            )
    t1, t2, td = results["pool1"][0], results["pool2"][0], results["dask2"][0]
    run_wall = statistics.median(results["pool2"][1])
    s1, s2 = sum(results["pool1"][1]), sum(results["pool2"][1])
    print(
        f"efficiency 2 workers vs 1: T1 / (2 T2) = {t1:.2f} / (2 x {t2:.2f}) = "
        f"{t1 / (2 * t2):.3f} (target >= 0.85)"
    )
    print(
        f"  = slot use sum(run walls) / (2 T2) = {s2 / (2 * t2):.3f} (the executor's part) "
        f"x per-run speed with 2 at once vs 1, sum1 / sum2 = {s1 / s2:.3f} (the machine's part)"
    )
    per_task = (td - t2) * 2 / args.runs  # 2 workers: each run's share of the slot time
    print(
        f"Dask vs pool on the runs: {td:.2f} s vs {t2:.2f} s: {1e3 * per_task:+.1f} ms per "
        f"task = {100 * per_task / run_wall:+.2f} % of a run's {run_wall:.3f} s"
    )
    for tag in ("pool2", "dask2"):
        _, _, many, trip = results[tag]
        print(
            f"{tag} no-op task: {1e3 * many:.3f} ms throughput, {1e3 * trip:.2f} ms round "
            f"trip = {100 * trip / run_wall:.3f} % of a run"
        )
    print(f"load after: {uptime()}")


if __name__ == "__main__":
    main()
