"""The file loop through a lab camera on the envelope's cars (issue 23): for each car of
sweeps/car_envelope.toml, `jetracer-ilc rehearse` of ellipse_robot's law on that car seen
through ellipse_camera's camera dropping 5 % of frames, the camera declared to `learn` as
the lab declares it (the same [measurement] keys in the scenario learn reads).

    python bench/envelope_file_loop.py --law noilc_box --turns 20
    python bench/envelope_file_loop.py --law dlrp --turns 20
    python bench/envelope_file_loop.py --law dlrp --turns 20 --in-loop   # the same cars and
                                                     # camera, the law in the loop (`run`)

Prints, per car, the TRUE RMS position error (cm) of turns 1, 4, 8, 10, 20, the best, the
largest after turn 8 and its ratio to the best; no timing. Nothing is written outside a
temporary folder.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from sim.lab.robot_loop import rehearsal_overrides, rehearse
from sim.scenario import config
from sim.sweeps.sweep import load_sweep, plan

# the camera of sweeps/car_envelope_camera.toml: ellipse_camera's (60 ms frames, 60 ms late,
# 2 mm / 0.01 rad, theta wrapped) dropping 5 % of frames; learn is told the same
CAMERA = {
    "measurement.enabled": True,
    "measurement.latency": 0.06,
    "measurement.noise_xy": 0.002,
    "measurement.noise_theta": 0.01,
    "measurement.drop_rate": 0.05,
}


def turns(law: str, car: dict, n: int, folder: Path) -> np.ndarray:
    """The true RMS position error (m) of each turn of the file loop on one car."""
    learner = config.load("ellipse_robot", {"ilc.law": law, **CAMERA})
    robot = config.load("ellipse_robot", {**car, **CAMERA, **rehearsal_overrides(n)})
    summary = rehearse(learner, robot, folder, recording=False, figures=False)
    return np.array([m["rms_position_error_true"] for m in summary["trials"]])


def trials(law: str, car: dict, n: int) -> np.ndarray:
    """The true RMS position error (m) of each trial of the law in the loop on one car."""
    from sim.api import simulate

    s = config.load("ellipse_robot", {"ilc.law": law, "ilc.trials": n, **car, **CAMERA})
    return np.array([m["rms_position_error_true"] for m in simulate(s).metrics])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="noilc_box")
    ap.add_argument("--turns", type=int, default=20)
    ap.add_argument("--sweep", default="sweeps/car_envelope.toml")
    ap.add_argument("--in-loop", action="store_true", help="the law in the loop, not the file loop")
    args = ap.parse_args()
    cols = [k for k in (1, 4, 8, 10, 20) if k <= args.turns]
    how = "trials in the loop" if args.in_loop else "turns of the file loop"
    print(f"law {args.law}, {args.turns} {how}; true RMS position error (cm)")
    print("| car | " + " | ".join(f"k = {k}" for k in cols) + " | best | max after 8 | ratio |")
    print("|---" * (len(cols) + 4) + "|")
    with tempfile.TemporaryDirectory() as tmp:
        for run in plan(load_sweep(args.sweep)):
            car = {k: v for k, v in run.params}
            if args.in_loop:
                e = 100 * trials(args.law, car, args.turns)
            else:
                e = 100 * turns(args.law, car, args.turns, Path(tmp) / run.run_id)
            after = e[8:].max() if len(e) > 8 else float("nan")
            cells = [f"{e[k - 1]:.2f}" for k in cols]
            print(
                f"| {run.index} | " + " | ".join(cells) + f" | {e.min():.2f} (t{e.argmin() + 1})"
                f" | {after:.2f} | {after / e.min():.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
