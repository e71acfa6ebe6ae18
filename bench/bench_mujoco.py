"""Overhead of the MuJoCo rig: one trial through MujocoPlant.step against bare mj_step.

One trial is T = 2 pi s at the 60 ms robot period (the paper's ellipse duration), with a
per-step input from a small feedback law on the measured pose (as the ILC's current-trial
term computes). The baseline is a bare loop of mujoco.mj_step(m, d, nstep=n) over the same
number of physics steps on the same model, replaying the controls the rig produced (so
both integrate the identical trajectory). The rig runs MuJoCo's sensor stage on the last
physics step of each period only (sim/robots/jetracer/plant.py), the bare loop on every step, so
the ratio is the rig's Python net of that saving. Repetitions are
interleaved (rig, bare, rig, bare, ...) so drifting machine load hits both alike; the
median of the per-pair ratios is reported, and the ratio of the fastest runs. Target: ratio
<= 1.10 (rig overhead at most 10 percent).

    python bench/bench_mujoco.py [--reps 31]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import mujoco
import numpy as np

from sim.robots.jetracer.plant import MujocoPlant
from sim.robots.params import PlantParams
from sim.robots.vehicle import VehicleParams

T = 2 * math.pi  # s, trial duration (the paper's ellipse, t in [0, 2 pi])


def feedback(t: float, pose: np.ndarray) -> np.ndarray:
    """u = [v, omega] toward a circle of radius 1 m: a trivial pose feedback (per step)."""
    ref = np.array([math.sin(t), 1.0 - math.cos(t), t])
    e = ref - pose
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array(
        [1.0 + 0.5 * (c * e[0] + s * e[1]), 1.0 + 1.0 * e[2] + 0.5 * (c * e[1] - s * e[0])]
    )


def rig_trial(plant: MujocoPlant, n: int, ctrl_log: np.ndarray | None = None) -> float:
    """Wall time (s) of reset + n steps with the feedback law; fills ctrl_log (n, nu)."""
    t0 = time.perf_counter()
    res = plant.reset(np.zeros(3), trial=1)
    dt = plant.control_period
    for j in range(n):
        res = plant.step(feedback(j * dt, res.pose))
    wall = time.perf_counter() - t0
    if ctrl_log is not None:  # one more (untimed) pass to log the controls
        res = plant.reset(np.zeros(3), trial=1)
        for j in range(n):
            res = plant.step(feedback(j * dt, res.pose))
            ctrl_log[j] = plant.data.ctrl
    return wall


def bare_trial(
    m: mujoco.MjModel, d: mujoco.MjData, qpos0: np.ndarray, ctrl: np.ndarray, nstep: int
) -> float:
    """Wall time (s) of a reset and len(ctrl) bare mj_step(m, d, nstep) calls."""
    t0 = time.perf_counter()
    mujoco.mj_resetData(m, d)
    d.qpos[:] = qpos0
    mujoco.mj_forward(m, d)
    for c in ctrl:
        d.ctrl[:] = c
        mujoco.mj_step(m, d, nstep=nstep)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=31, help="interleaved repetitions")
    args = ap.parse_args()

    plant = MujocoPlant(VehicleParams(), PlantParams(kind="mujoco"))
    n = int(round(T / plant.control_period))
    m, d = plant.model, mujoco.MjData(plant.model)  # same compiled model, own data
    plant.reset(np.zeros(3), trial=1)
    qpos0 = plant.data.qpos.copy()
    ctrl = np.empty((n, m.nu))
    rig_trial(plant, n, ctrl)  # warm-up, and the controls the bare loop replays
    final_rig = plant.data.qpos.copy()
    bare_trial(m, d, qpos0, ctrl, plant.nstep)
    same = np.array_equal(final_rig, d.qpos)

    rig, bare, ratio = [], [], []
    for k in range(args.reps):
        if k % 2:  # alternate the order within a pair
            t_bare = bare_trial(m, d, qpos0, ctrl, plant.nstep)
            t_rig = rig_trial(plant, n)
        else:
            t_rig = rig_trial(plant, n)
            t_bare = bare_trial(m, d, qpos0, ctrl, plant.nstep)
        rig.append(t_rig)
        bare.append(t_bare)
        ratio.append(t_rig / t_bare)
    steps = n * plant.nstep
    r = statistics.median(ratio)
    print(
        f"one trial: T = {T:.3f} s, {n} control steps x {plant.nstep} physics steps = {steps} "
        f"mj_step (timestep {m.opt.timestep} s), {args.reps} interleaved repetitions"
    )
    print(
        f"rig  (MujocoPlant.step + feedback): median {1e3 * statistics.median(rig):.2f} ms, "
        f"real-time factor {T / statistics.median(rig):.0f}x"
    )
    print(
        f"bare (mj_step nstep={plant.nstep}): median {1e3 * statistics.median(bare):.2f} ms, "
        f"real-time factor {T / statistics.median(bare):.0f}x, "
        f"{1e6 * statistics.median(bare) / steps:.1f} us per mj_step"
    )
    print(
        f"overhead ratio rig / bare: median {r:.3f} (min {min(ratio):.3f}, max {max(ratio):.3f}); "
        f"target <= 1.10: {'met' if r <= 1.10 else 'NOT met'}"
    )
    print(
        f"ratio of the fastest runs (least disturbed by other load): {min(rig) / min(bare):.3f}; "
        f"per control step the rig adds {1e6 * (min(rig) - min(bare)) / n:.1f} us"
    )
    print(f"bare loop reproduced the rig's trajectory bit for bit: {same}")


if __name__ == "__main__":
    main()
