"""The ArUco logger's error against the simulator's true pose (issue 25).

The MuJoCo car plays ellipse_robot's trial-1 input (28 s, the ellipse); every control
period (60 ms, 467 frames) the overhead camera's frame is rendered headless (MUJOCO_GL=egl)
and the logger turns the frames into poses, compared with the rear axle's pose the plant
reports. The rig file is the simulated lab's (carlab.sim_camera.lab_rig: the camera's exact
intrinsics, the marker's height read off the model at rest). For each camera height and
resolution: frames with a pose (detected + tracked), position error RMS and max (mm),
heading error RMS and max (rad), with the ECC fit and, for comparison, from the corners.

    MUJOCO_GL=egl python bench/logger_accuracy.py [--heights 1.5 2 3]
        [--sizes 640x480 1280x720] [--marker 0.08] [--every 1]

Target (issue 25): 640 x 480, 2 m, 8 cm marker: position < 3 mm RMS, heading < 0.01 rad RMS.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from carlab import aruco_logger, sim_camera  # noqa: E402


def errors(rows, time, truth):
    t = np.array([r[0] for r in rows])
    pose = np.array([r[1] for r in rows])
    ref = truth[np.searchsorted(time, t - 1e-9)]
    e = np.hypot(pose[:, 0] - ref[:, 0], pose[:, 1] - ref[:, 1])
    dth = np.angle(np.exp(1j * (pose[:, 2] - ref[:, 2])))
    return e, dth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--heights", type=float, nargs="+", default=[1.5, 2.0, 3.0])
    ap.add_argument("--sizes", nargs="+", default=["640x480", "1280x720"])
    ap.add_argument("--marker", type=float, default=0.08, help="marker side, m")
    ap.add_argument("--every", type=int, default=1, help="render every n-th period")
    args = ap.parse_args()

    from sim.scenario import config

    time, qpos, truth = sim_camera.simulated_trial(config.load("ellipse_robot", {}))
    time, qpos, truth = time[:: args.every], qpos[:: args.every], truth[:: args.every]
    print(
        "| height m | image px | frames with a pose | tracked | position RMS / max mm | "
        "heading RMS / max rad | corners only: position RMS mm, heading RMS rad |"
    )
    print("|---|---|---|---|---|---|---|")
    for size in args.sizes:
        w, h = (int(x) for x in size.split("x"))
        for height in args.heights:
            cam = sim_camera.LabCamera(height=height, width=w, height_px=h, marker_size=args.marker)
            r = sim_camera.Renderer(cam)
            rig = sim_camera.lab_rig(cam, r.marker_height(qpos[0]))
            frames = [(t, r.frame(q)) for t, q in zip(time, qpos, strict=True)]
            r.close()
            logger = aruco_logger.Logger(rig)
            rows = [row for t, f in frames for row in logger.feed(t, f)] + logger.finish()
            e, dth = errors(rows, time, truth)
            e0, d0 = errors(aruco_logger.log_frames(rig, frames, 0.0, refine=False), time, truth)
            print(
                f"| {height:g} | {w} x {h} | {len(rows)} of {len(frames)} | "
                f"{logger.tracked} | {1e3 * np.sqrt(np.mean(e**2)):.2f} / "
                f"{1e3 * e.max():.2f} | {np.sqrt(np.mean(dth**2)):.4f} / "
                f"{np.abs(dth).max():.4f} | {1e3 * np.sqrt(np.mean(e0**2)):.2f}, "
                f"{np.sqrt(np.mean(d0**2)):.4f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
