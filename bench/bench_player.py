"""The car's schedule player in real time with the machine's cores busy (issue 25).

Plays ellipse_robot's trial-1 schedule (467 rows, 60 ms, 28 s; written by `learn`) on the
fake car with the real clock while one busy-loop process per core spins, and reports:

- lateness: send time minus the row's absolute deadline (start + t), ms: p50, p95, max;
- period error: |interval between two sends - 60 ms|, ms: p50, p95, max;
- drift: mean lateness of the last 50 rows minus that of the first 50, ms.

Target (issue 25): period error below 5 ms at the 95th percentile, no drift.

    python bench/bench_player.py [--busy N] [--realtime] [--out DIR]
"""

from __future__ import annotations

import argparse
import gc
import multiprocessing as mp
import os
import tempfile
from pathlib import Path

import numpy as np

from carlab.player import Calibration, FakeCar, load_plan, play, set_realtime

CAL = {
    "format": 1,
    "steering": {"trim": 0.0, "rad_per_unit": 0.55},
    "throttle": {"dead_band": 0.08, "mps_per_unit": 2.5, "forward": 1},
    "limits": {
        "speed_max": 1.0,
        "steering_max": 0.5236,
        "steering_command_max": 1.0,
        "throttle_command_max": 0.6,
    },
}


def spin(stop) -> None:
    x = 0
    while not stop.is_set():
        for _ in range(10000):
            x += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, default=os.cpu_count(), help="busy processes (cores)")
    ap.add_argument("--out", type=Path, default=None, help="folder for s1.csv (default: temp)")
    ap.add_argument("--realtime", action="store_true", help="the player under SCHED_FIFO (root)")
    args = ap.parse_args()

    from sim.lab.robot_loop import learn_scenario
    from sim.scenario import config

    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        learn_scenario(config.load("ellipse_robot", {}), out / "s1.csv", state_path=out / "st.npz")
        cal = Calibration(CAL)
        plan = load_plan(str(out / "s1.csv"), cal)

    stop = mp.Event()
    procs = [mp.Process(target=spin, args=(stop,), daemon=True) for _ in range(args.busy)]
    for p in procs:
        p.start()
    if args.realtime:  # after the fork: the busy processes keep the normal policy
        set_realtime()
    gc.disable()  # as carlab.player.main does
    try:
        # the late-row budget off (every row counted below): the bench measures the timing
        res = play(plan, FakeCar(), cal, lead=0.5, max_late=len(plan.rows))
    finally:
        stop.set()
        for p in procs:
            p.join()
    rows = res.sent[:-1]
    late = np.array([s.late for s in rows]) * 1e3
    sent = np.array([s.t_sent for s in rows])
    period = np.diff([s.t for s in rows])
    err = np.abs(np.diff(sent) - period) * 1e3
    mode = "SCHED_FIFO" if args.realtime else "normal scheduling"
    print(f"{len(rows)} rows, {rows[-1].t:.2f} s, {args.busy} busy processes, {mode}")
    print(f"end: {res.reason}")
    for name, x in (("lateness", late), ("period error", err)):
        p50, p95, mx = np.percentile(x, 50), np.percentile(x, 95), x.max()
        print(f"{name:13s} ms: p50 {p50:.3f}  p95 {p95:.3f}  max {mx:.3f}")
    drift = late[-50:].mean() - late[:50].mean()
    print(f"drift ms (mean lateness, last 50 rows - first 50): {drift:+.3f}")
    print(f"rows later than 30 ms (the player's default --late): {int(np.sum(late > 30))}")


if __name__ == "__main__":
    main()
