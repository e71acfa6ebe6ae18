"""A MuJoCo trial end to end against its physics (issue 14): what a trial of `jetracer-ilc
run ellipse --plant mujoco --no-recording --no-figures` costs, against bare mujoco.mj_step
over the same physics steps.

End to end is `sim.run.runner.execute` as the CLI calls it: the learning update, plant
stepping with the law's current-trial feedback, metrics, the run directory's per-trial
write; the run's final consolidation (trials.npz, summary.json) is spread over its trials.
A trial's end-to-end time is the time between two consecutive progress callbacks (which
execute calls after each trial is persisted). Inside the callback, so side by side with
the trial it follows, the bench replays that trial's controls (steering servos and wheel
motors, read back from the run directory) on the same model from the same reset state as a
bare loop of mj_step(m, d, nstep) per control period, checks that the replay ends on the
stored final pose bit for bit (the same physics), and subtracts the callback's own time
from the next gap. Ratio = end to end / bare per trial, trials 2..N (each has a learning
update); the median over all trials of all repetitions is printed, for wall time and for
the process's CPU time (on a loaded machine the wall time also counts waiting for a core;
the CPU time does not). Target: ratio <= 1.10.

The plant computes MuJoCo's sensors only on the last physics step of each control period,
where they are read (sim/robots/jetracer/plant.py, `_coarse`: the same bits). So a second replay,
the physics floor, runs the bare loop the same way (mjDSBL_SENSOR on the other steps), and
the ratio against it is printed too: what the rig adds to the least physics that gives
the trial's samples. The target's baseline is the plain mj_step loop.

Run: python bench/bench_mujoco_trial.py [--reps 3] [--trials 20]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from sim.run.rundir import load_trials
from sim.run.runner import execute, prepare
from sim.scenario import config


def bare_replay(prep, out: Path, k: int, floor: bool = False) -> tuple[float, float]:
    """Wall and CPU time (s) of trial k's controls as bare mj_step calls (reset untimed);
    floor: with the sensor stage off on all but each period's last step, as the plant
    steps."""
    z = load_trials(out)
    plant = prep.plant
    m, d = plant.model, plant.data
    act, nstep = plant._act, plant.nstep
    # Sample j+1 of the plant's channels holds the command applied over [t_j, t_j+1);
    # applied_input is already shifted back to j (sim.run.experiment.run_trial).
    left = z["extra_delta_cmd_left"][k - 1][1:]
    right = z["extra_delta_cmd_right"][k - 1][1:]
    wheel = z["extra_applied_input"][k - 1][:-1, 0] / plant.wheel_radius
    ctrl = np.zeros((len(left), m.nu))
    ctrl[:, act[0]], ctrl[:, act[1]] = left, right
    ctrl[:, act[2]] = ctrl[:, act[3]] = wheel
    plant.reset(prep.samples.state[0], trial=k)  # the next trial resets the plant again
    opt, loud = m.opt, m.opt.disableflags
    quiet = loud | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    t0, c0 = time.perf_counter(), time.process_time()
    if floor and nstep > 1:
        for c in ctrl:
            d.ctrl[:] = c
            opt.disableflags = quiet
            mujoco.mj_step(m, d, nstep=nstep - 1)
            opt.disableflags = loud
            mujoco.mj_step(m, d)
    else:
        for c in ctrl:
            d.ctrl[:] = c
            mujoco.mj_step(m, d, nstep=nstep)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    pose, _ = plant._measure()
    if not np.array_equal(pose[:2], z["state"][k - 1][-1, :2]):
        raise AssertionError(f"trial {k}: the bare replay left the stored trajectory")
    return wall, cpu


def one_run(prep, n: int, out: Path) -> dict[str, list[float]]:
    """End-to-end and bare wall and CPU times (s) of trials 2..n of one run."""
    stamps: list[tuple[float, float]] = []  # (wall, cpu) on entering each callback
    spent: list[tuple[float, float]] = []  # time inside each callback (the bench's own)
    bare: list[tuple[float, float]] = []
    floor: list[tuple[float, float]] = []

    def progress(k: int, _n: int, _m: dict) -> None:
        w_in, c_in = time.perf_counter(), time.process_time()
        stamps.append((w_in, c_in))
        bare.append(bare_replay(prep, out, k))
        floor.append(bare_replay(prep, out, k, floor=True))
        spent.append((time.perf_counter() - w_in, time.process_time() - c_in))

    summary = execute(prep, out, recording=False, figures=False, progress=progress, force=True)
    end = (time.perf_counter(), time.process_time())
    assert len(summary["trials"]) == n and summary["status"] != "failed", summary["status"]
    out_times: dict[str, list[float]] = {}
    for i, clock in enumerate(("wall", "cpu")):
        # the run's consolidation and summary, spread over its trials
        finish = (end[i] - stamps[-1][i] - spent[-1][i]) / n
        out_times[f"e2e_{clock}"] = [
            stamps[k][i] - stamps[k - 1][i] - spent[k - 1][i] + finish for k in range(1, n)
        ]
        out_times[f"bare_{clock}"] = [b[i] for b in bare[1:]]
        out_times[f"floor_{clock}"] = [b[i] for b in floor[1:]]
    return out_times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--scenario", default="ellipse")
    args = ap.parse_args()
    prep = prepare(config.load(args.scenario, {"plant.kind": "mujoco", "ilc.trials": args.trials}))
    ratios: dict[str, list[float]] = {"wall": [], "cpu": [], "floor": []}
    with tempfile.TemporaryDirectory(prefix="bench_mujoco_trial_") as tmp:
        one_run(prep, args.trials, Path(tmp) / "warm")
        for rep in range(args.reps):
            t = one_run(prep, args.trials, Path(tmp) / f"run{rep}")
            line = [f"rep {rep + 1}, trials 2..{args.trials} (medians):"]
            for clock in ("wall", "cpu"):
                e2e, bare = t[f"e2e_{clock}"], t[f"bare_{clock}"]
                ratios[clock] += [e / b for e, b in zip(e2e, bare, strict=True)]
                line.append(
                    f"{clock} end to end {1e3 * statistics.median(e2e):.1f} ms, bare "
                    f"{1e3 * statistics.median(bare):.1f} ms;"
                )
            fl = t["floor_wall"]
            ratios["floor"] += [e / b for e, b in zip(t["e2e_wall"], fl, strict=True)]
            line.append(f"physics floor {1e3 * statistics.median(fl):.1f} ms")
            print(" ".join(line), flush=True)
    print(
        f"{prep.plant.nstep} physics steps x {len(prep.samples.time) - 1} control periods per "
        f"trial; median ratio over {len(ratios['wall'])} trials: wall "
        f"{statistics.median(ratios['wall']):.3f}, CPU {statistics.median(ratios['cpu']):.3f} "
        f"(target <= 1.10); against the physics floor, wall "
        f"{statistics.median(ratios['floor']):.3f}"
    )


if __name__ == "__main__":
    main()
