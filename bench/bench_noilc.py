"""Cost of norm-optimal ILC per trial: a 25 s trial at the robot's 60 ms period.

The U-shape of the experiment (Sec. 6.2) over T = 25 s on the 60 ms grid: S = 417 samples,
so the lifted unicycle has N = 416 steps, G of shape (3N, 2N) = (1248, 832). Timed, each
as the median of --reps repetitions:

- build G: `lifted_unicycle` (vectorized) and the generic `LTVModel.lifted` recursion;
- closed form, setup: H = G'QG + R and its Cholesky factor (`NOILCStep`), done once per
  trial with linearize="previous", once per run with "reference";
- closed form, per trial: one update du from an error e (matrix-vector + two triangular
  solves);
- QP with the car's limits (`NOILCQP`, sparse state-space form): the first solve (cvxpy
  compilation included) and a re-solve with new e_k, u_k (the per-trial cost with
  linearize="reference"), for each solver asked for.

Target: the closed form well under a second per trial.

    python bench/bench_noilc.py [--reps 21] [--solvers CLARABEL OSQP]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from ilc.laws import NormOptimalLaw
from ilc.lifted import lifted_unicycle, unicycle_model
from ilc.noilc import NOILCQP, NOILCStep, vehicle_polytope
from sim.robots.vehicle import VehicleParams
from sim.scenario.references import time_grid, u_shape

T, DT = 25.0, 0.06  # s: trial duration and the robot's control period (Sec. 6)


def median_time(fn: Callable[[], object], reps: int) -> float:
    """Median wall time (s) of reps calls of fn."""
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=21)
    ap.add_argument("--qp-reps", type=int, default=7)
    ap.add_argument("--solvers", nargs="+", default=["CLARABEL", "OSQP"])
    args = ap.parse_args()

    t = time_grid(T, DT)
    ref = u_shape(T).sample(t)
    xs, us = ref.state[:-1], ref.inputs[:-1]
    N = len(xs)
    law = NormOptimalLaw(ref.state, ref.inputs, DT)  # its default weights
    Q, R = law.q, law.r
    print(
        f"U-shape, T = {t[-1]:.2f} s at {DT * 1e3:.0f} ms: S = {len(t)} samples, "
        f"G is {3 * N} x {2 * N}"
    )

    G = lifted_unicycle(xs, us, DT)
    model = unicycle_model(xs, us, DT)
    step = NOILCStep(G, Q, R)
    rng = np.random.default_rng(0)
    # A realistic previous error: what a smooth 5 % input error leaves (e = -G delta), so
    # the limits stay inactive and the QP must agree with the closed form.
    delta = 0.05 * us * np.sin(2 * np.pi * t[:-1, None] / T)
    e = -G @ delta.ravel()
    rows = [
        ("build G, vectorized", lambda: lifted_unicycle(xs, us, DT)),
        ("build G, generic recursion", model.lifted),
        ("closed form, H + Cholesky", lambda: NOILCStep(G, Q, R)),
        ("closed form, update du", lambda: step(e)),
    ]
    for label, fn in rows:
        print(f"{label:<28} {median_time(fn, args.reps) * 1e3:8.2f} ms")

    veh = VehicleParams()
    limits = vehicle_polytope(veh.v_min, veh.v_max, np.tan(veh.delta_max) / veh.wheelbase)
    u = us.ravel()
    du_cf = step(e)
    for solver in args.solvers:
        t0 = time.perf_counter()
        qp = NOILCQP(model, Q, R, None, limits, solver=solver)
        qp(e, u)
        first = time.perf_counter() - t0
        resolve = median_time(lambda qp=qp: qp(e * rng.uniform(0.9, 1.1), u), args.qp_reps)
        gap = np.abs(qp(e, u) - du_cf).max() / np.abs(du_cf).max()
        print(
            f"QP {solver:<9} build+1st solve {first * 1e3:8.1f} ms, re-solve "
            f"{resolve * 1e3:8.1f} ms (max |du_qp - du_closed| / max |du| = {gap:.1e})"
        )


if __name__ == "__main__":
    main()
