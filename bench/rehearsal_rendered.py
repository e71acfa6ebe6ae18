"""The file loop rehearsed through rendered frames and the ArUco logger (issue 25).

`learn` writes each schedule, the MuJoCo car plays it (from rest, as the robot would), the
overhead camera's frames are rendered every 60 ms (carlab.sim_camera, 640 x 480 from 2 m,
8 cm marker), carlab.aruco_logger turns them into the trial log, and `learn --trial`
learns the next schedule from it. Beside it the same loop with the true pose as the log.
Prints, per trial, the RMS position error (m) that `learn` reports for the logged trial
(measured on the log the loop learns from), and for the camera loop also the car's true
RMS position error (its simulated pose against the reference).

    MUJOCO_GL=egl python bench/rehearsal_rendered.py [--trials 10] [--scenario ellipse_robot]

The camera loop alone, through the CLI (the rig's measurement.kind = "rendered"):
`jetracer-ilc rehearse ellipse_robot --robot ellipse_rendered --trials 10`; the same digits
(docs/lab_programs.md). This script also runs the true-pose loop beside it.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from carlab import aruco_logger, sim_camera  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--scenario", default="ellipse_robot")
    args = ap.parse_args()

    from sim.lab.robot_loop import learn_scenario, played_input, write_log
    from sim.run.schedule import load_schedule
    from sim.scenario import config

    scen = config.load(args.scenario, {})
    cam = sim_camera.LabCamera()
    r = sim_camera.Renderer(cam)
    rig = None
    with tempfile.TemporaryDirectory() as tmp:
        out = {m: Path(tmp) / m for m in ("camera", "truth")}
        for d in out.values():
            d.mkdir()
            learn_scenario(scen, d / "s1.csv")
        from sim.scenario.references import build_reference, time_grid

        ref = build_reference(scen.reference)
        ref_xy = ref.sample(time_grid(ref.duration, scen.plant.control_period)).state[:, :2]
        print("| trial | camera loop: from the log, m | camera loop: true, m | true-pose loop, m |")
        print("|---|---|---|---|")
        for k in range(1, args.trials + 1):
            errs = {}
            for mode, d in out.items():
                sched = load_schedule(d / f"s{k}.csv")
                time = sched.time
                u = played_input(sched, time, scen.vehicle.wheelbase, "schedule")
                t, qpos, truth = sim_camera.simulated_trial(scen, u)
                if mode == "camera":
                    true_err = np.sqrt(np.mean(np.sum((truth[:, :2] - ref_xy) ** 2, axis=1)))
                    rig = rig or sim_camera.lab_rig(cam, r.marker_height(qpos[0]))
                    frames = [(tj, r.frame(q)) for tj, q in zip(t, qpos, strict=True)]
                    rows = aruco_logger.log_frames(rig, frames, 0.0)
                    aruco_logger.write_log(d / f"log{k}.csv", rows)
                else:
                    write_log(d / f"log{k}.csv", t, truth)
                res = learn_scenario(scen, d / f"s{k + 1}.csv", trial_log=d / f"log{k}.csv")
                errs[mode] = res.metrics["rms_position_error"]
            print(
                f"| {k} | {errs['camera']:.4g} | {true_err:.4g} | {errs['truth']:.4g} |",
                flush=True,
            )
    r.close()


if __name__ == "__main__":
    main()
