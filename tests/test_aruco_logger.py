"""The ArUco camera logger (carlab/aruco_logger.py, docs/lab_programs.md).

- geometry: corners projected through a known camera (pinhole and fish-eye) give back the
  camera's pose and the marker's pose exactly (the projection is the independent truth);
- calibrate-camera: chessboard images drawn through a known fish-eye camera give back its
  intrinsics;
- end to end on frames MuJoCo renders (skipped without OpenGL): the logger's error
  against the simulator's true pose, the file mode's CLI, and `learn` reading the log.

Skipped as a whole without OpenCV (the `camera` extra, part of the `test` extra).
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2", reason="OpenCV missing: pip install 'jetracer-ilc[camera]'")

from carlab import aruco_logger as al  # noqa: E402
from ilc.errors import JetracerError  # noqa: E402

REPO = Path(__file__).resolve().parent.parent

K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])
PLACES = [(-1.5, 1.0, 0.0), (1.5, 1.1, 0.3), (1.4, -1.0, -0.2), (-1.5, -1.0, 1.6)]
REFS = tuple(al.Marker(i + 1, x, y, yaw, 0.2) for i, (x, y, yaw) in enumerate(PLACES))
# solvePnP's Levenberg-Marquardt stops at its own tolerance: poses exact to ~1e-8 m, here
# asserted to 1e-6 m (rad)
EXACT = 1e-6


def camera_pose(tilt: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """World -> camera (R, t) of a camera at (0.1, -0.05, 2.0) m looking down, image x
    along the floor's x, tilted by `tilt` rad about its x axis."""
    R0 = np.diag([1.0, -1.0, -1.0])
    c, s = math.cos(tilt), math.sin(tilt)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ R0
    return R, -R @ np.array([0.1, -0.05, 2.0])


def project(pts: np.ndarray, R, t, camera: al.Camera) -> np.ndarray:
    rvec = cv2.Rodrigues(R)[0]
    p = pts.reshape(-1, 1, 3).astype(float)
    if camera.model == "fisheye":
        px, _ = cv2.fisheye.projectPoints(p, rvec, t, camera.K, camera.D)
    else:
        px, _ = cv2.projectPoints(p, rvec, t, camera.K, camera.D)
    return px.reshape(-1, 2)


@pytest.mark.parametrize(
    "camera",
    [al.Camera("pinhole", K, np.zeros(5), 640, 480),
     al.Camera("fisheye", K, np.array([0.05, -0.02, 0.01, -0.003]), 640, 480)],
    ids=["pinhole", "fisheye"],
)  # fmt: skip
def test_floor_and_marker_from_projected_corners(camera):
    R, t = camera_pose()
    car = al.CarMarker(0, 0.08, 0.1, (-0.075, 0.0), 0.0)
    rig = al.Rig(camera, "DICT_4X4_50", car, REFS)
    det = {r.id: project(r.corners(), R, t, camera) for r in REFS}
    floor = al.estimate_floor(rig, [det])
    np.testing.assert_allclose(floor.centre, [0.1, -0.05, 2.0], atol=EXACT)
    np.testing.assert_allclose(floor.R, R, atol=EXACT)
    # the car's marker at (0.5, 0.3), heading 0.7 rad, on the plane z = 0.1 m
    m = al.Marker(0, 0.5, 0.3, 0.7, 0.08)
    corners = m.corners() + [0.0, 0.0, 0.1]
    centre, psi = al.marker_from_corners(rig, floor, project(corners, R, t, camera))
    np.testing.assert_allclose(centre, [0.5, 0.3], atol=EXACT)
    assert psi == pytest.approx(0.7, abs=EXACT)
    # the rear axle 0.075 m behind the marker along the heading
    pose = al.axle_pose(rig, centre, psi)
    np.testing.assert_allclose(
        pose, [0.5 - 0.075 * math.cos(0.7), 0.3 - 0.075 * math.sin(0.7), 0.7], atol=EXACT
    )
    # the same corners taken as lying on the floor (the roof height ignored) put the marker
    # where its ray meets z = 0: farther from the point under the camera by h / (H - h)
    flat = al.Rig(camera, "DICT_4X4_50", al.CarMarker(0, 0.08, 0.0, (0, 0), 0.0), REFS)
    c0, _ = al.marker_from_corners(flat, floor, project(corners, R, t, camera))
    assert np.linalg.norm(c0 - centre) > 0.02


def pixel_rays(camera: al.Camera, ss: int = 2) -> np.ndarray:
    """Undistorted normalized coordinates of ss x ss samples a pixel, (h ss * w ss, 2)."""
    h, w = camera.height, camera.width
    g = (np.mgrid[0 : h * ss, 0 : w * ss][::-1].reshape(2, -1).T + 0.5) / ss - 0.5
    return camera.normalized(g)


def board_image(R, t, camera: al.Camera, rays, cols=9, rows=6, square=0.03, ss=2) -> np.ndarray:
    """A chessboard (cols x rows inner corners, z = 0, its first inner corner at the
    origin) seen by `camera` at world -> camera (R, t), drawn by tracing each sample's ray
    (`pixel_rays`) to the board plane."""
    h, w = camera.height, camera.width
    d = np.column_stack([rays, np.ones(len(rays))]) @ R  # world directions
    c = -R.T @ t
    s = -c[2] / d[:, 2]
    xy = c[:2] + s[:, None] * d[:, :2]
    i, j = np.floor(xy[:, 0] / square) + 1, np.floor(xy[:, 1] / square) + 1
    inside = (i >= 0) & (i <= cols) & (j >= 0) & (j <= rows) & (s > 0)
    val = np.where(inside, np.where((i + j) % 2 == 0, 0.0, 255.0), 255.0)
    img = val.reshape(h * ss, w * ss)
    return img.reshape(h, ss, w, ss).mean(axis=(1, 3)).round().astype(np.uint8)


def test_calibrate_camera_recovers_fisheye_intrinsics(tmp_path):
    # Ten board poses through a fish-eye camera of known K, D (the truth), drawn by ray
    # tracing (2 x 2 samples a pixel). Measured: RMS reprojection 0.12 px (the drawing's
    # anti-aliasing), f 299.29 for 300 (0.24 %), the principal point within 0.03 px, the
    # undistorted rays over the middle of the image within 2.9e-3 (0.9 px at f = 300; k3, k4
    # trade off where the boards did not reach). Asserted at about twice those.
    truth = al.Camera("fisheye", np.array([[300.0, 0, 321.0], [0, 300.0, 238.0], [0, 0, 1]]),
                      np.array([0.08, -0.03, 0.01, -0.002]), 640, 480)  # fmt: skip
    rng = np.random.default_rng(7)
    rays = pixel_rays(truth)
    for k in range(10):
        rvec = np.array([math.pi, 0.0, 0.0]) + rng.uniform(-0.5, 0.5, 3)
        R = cv2.Rodrigues(rvec)[0]
        centre_board = np.array([0.12, 0.075, 0.0])
        cam_pos = centre_board + R.T @ np.array([0.0, 0.0, -1.0]) * rng.uniform(0.25, 0.4)
        cam_pos[:2] += rng.uniform(-0.08, 0.08, 2)
        t = -R @ cam_pos
        cv2.imwrite(str(tmp_path / f"b{k:02d}.png"), board_image(R, t, truth, rays))
    cam, rms, n = al.calibrate_camera(tmp_path, (9, 6), 0.03, "fisheye")
    assert n >= 8 and rms < 0.25
    np.testing.assert_allclose(np.diag(cam.K)[:2], [300.0, 300.0], rtol=5e-3)
    np.testing.assert_allclose(cam.K[:2, 2], truth.K[:2, 2], atol=0.1)
    assert (cam.width, cam.height) == (640, 480)
    # the distortion as it acts: the undistorted rays of a grid of pixels over the middle
    # of the image, which the boards covered
    g = np.mgrid[140:520:40, 100:400:40].reshape(2, -1).T.astype(float)
    np.testing.assert_allclose(cam.normalized(g), truth.normalized(g), atol=6e-3)


def test_rig_file_errors(tmp_path):
    rig = al.Rig(al.Camera("pinhole", K, np.zeros(5), 640, 480), "DICT_4X4_50",
                 al.CarMarker(0, 0.08, 0.1, (-0.075, 0.0), 0.0), REFS)  # fmt: skip
    d = rig.to_dict()
    assert al.Rig.from_dict(json.loads(json.dumps(d))).to_dict() == d
    with pytest.raises(JetracerError, match="unknown extra"):
        al.Rig.from_dict({**d, "extra": 1})
    with pytest.raises(JetracerError, match="missing axle_offset"):
        al.Rig.from_dict(
            {**d, "car_marker": {k: v for k, v in d["car_marker"].items() if k != "axle_offset"}}
        )
    with pytest.raises(JetracerError, match="ids must differ"):
        al.Rig.from_dict({**d, "car_marker": {**d["car_marker"], "id": 1}})
    with pytest.raises(JetracerError, match="unknown ArUco dictionary"):
        al.Detector("DICT_NOPE")


def test_log_command_user_errors(tmp_path, capsys):
    rc = al.main(["log", str(tmp_path / "none"), "--rig", str(tmp_path / "rig.json"),
                  "--out", str(tmp_path / "log.csv")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "rig file" in err
    assert not (tmp_path / "log.csv").exists()


# ---------------------------------------------------------------------------------------
# End to end on rendered frames


EVERY = 3  # render every 3rd control period


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """ellipse_robot's trial 1 on the MuJoCo car, every 3rd period (0.18 s, 156 frames)
    rendered at 640 x 480 from 2 m by `python -m carlab.sim_camera`, in its own process
    (MUJOCO_GL=egl there: MuJoCo picks its GL back end once, at its first import): the
    folder with frames/, rig.json and truth.csv. Skipped where MuJoCo cannot render."""
    out = tmp_path_factory.mktemp("lab") / "sim"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    env.setdefault("MUJOCO_GL", "egl")
    proc = subprocess.run(
        [sys.executable, "-m", "carlab.sim_camera", "--out", str(out), "--every", str(EVERY)],
        capture_output=True, text=True, env=env, timeout=600,
    )  # fmt: skip
    if proc.returncode == 3:
        pytest.skip(proc.stderr.strip().splitlines()[-1])
    assert proc.returncode == 0, proc.stderr
    return out


def frames_of(folder):
    return list(al.folder_frames(folder / "frames", None))


def test_logger_error_on_rendered_frames(rendered):
    # Measured over every 3rd frame of the ellipse (156 frames, 155 detected, 1 tracked):
    # position 0.37 mm RMS, heading 0.0019 rad RMS (bench/logger_accuracy.py over all 467
    # frames: docs/lab_programs.md). Bounds at about twice those; the targets are
    # 3 mm and 0.01 rad.
    from sim.lab.robot_loop import load_log

    rig = al.Rig.load(rendered / "rig.json")
    time, truth = load_log(rendered / "truth.csv")
    frames = frames_of(rendered)
    logger = al.Logger(rig)
    rows = [row for t, f in frames for row in logger.feed(t, f)] + logger.finish()
    assert logger.lost == 0 and len(rows) == len(frames) == 156
    t = np.array([r[0] for r in rows])
    pose = np.array([r[1] for r in rows])
    ref = truth[np.searchsorted(time, t - 1e-9)]
    e = np.hypot(*(pose[:, :2] - ref[:, :2]).T)
    dth = np.angle(np.exp(1j * (pose[:, 2] - ref[:, 2])))
    assert np.sqrt(np.mean(e**2)) < 0.8e-3
    assert np.sqrt(np.mean(dth**2)) < 0.004
    # without the ECC fit, from the corners alone: heading 0.028 rad RMS (measured)
    rows0 = al.log_frames(rig, frames, 0.0, refine=False)
    p0 = np.array([r[1] for r in rows0])
    ref0 = truth[np.searchsorted(time, np.array([r[0] for r in rows0]) - 1e-9)]
    assert np.sqrt(np.mean(np.angle(np.exp(1j * (p0[:, 2] - ref0[:, 2]))) ** 2)) > 0.015


def test_file_mode_log_reads_into_learn(rendered, tmp_path):
    # The log command on the folder (its frames.csv shifted: the schedule starts at 5 s of
    # the camera's clock, --t0 5), then `learn` on the log: the same update as from the
    # true pose at the frames' times, to the logger's error.
    import shutil

    from sim.lab.robot_loop import learn_scenario, load_log, write_log
    from sim.scenario import config

    folder = tmp_path / "frames"
    shutil.copytree(rendered / "frames", folder)
    with (rendered / "frames" / "frames.csv").open(newline="") as fh:
        items = [(r["file"], float(r["t"])) for r in csv.DictReader(fh)]
    with (folder / "frames.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "t"])
        w.writerows([f, repr(t + 5.0)] for f, t in items)
    rc = al.main(["log", str(folder), "--rig", str(rendered / "rig.json"), "--t0", "5",
                  "--out", str(tmp_path / "log1.csv")])  # fmt: skip
    assert rc == 0
    t_log, _ = load_log(tmp_path / "log1.csv")
    np.testing.assert_allclose(t_log, [t for _, t in items], atol=1e-12)

    scen = config.load("ellipse_robot", {})
    learn_scenario(scen, tmp_path / "s1.csv")
    time, truth = load_log(rendered / "truth.csv")
    every = np.searchsorted(time, np.array([t for _, t in items]) - 1e-9)
    write_log(tmp_path / "true1.csv", time[every], truth[every])
    kw = {"played": tmp_path / "s1.csv"}
    a = learn_scenario(scen, tmp_path / "a.csv", trial_log=tmp_path / "log1.csv",
                       state_path=tmp_path / "a.npz", **kw)  # fmt: skip
    b = learn_scenario(scen, tmp_path / "b.csv", trial_log=tmp_path / "true1.csv",
                       state_path=tmp_path / "b.npz", **kw)  # fmt: skip
    assert a.metrics["rms_position_error"] == pytest.approx(
        b.metrics["rms_position_error"], abs=1e-3
    )


def test_live_mode_on_a_stream_that_ends_keeps_every_frame_and_syncs(rendered, tmp_path):
    # The live mode reads any OpenCV stream; the rendered frames as an image sequence
    # (f%04d.png) are a camera whose stream ends. It must end by itself (--lost-after), give
    # the file mode's poses frame for frame (the same detector on the same images), and,
    # with no player record yet, keep the frames on the wall clock instead of losing them;
    # `sync` then puts them on the schedule's clock: t = wall time - the record's t0.
    rig = str(rendered / "rig.json")
    with (rendered / "frames" / "frames.csv").open(newline="") as fh:
        names = [r["file"] for r in csv.DictReader(fh)]
    seq = tmp_path / "seq"  # the frames numbered without gaps, as a camera's sequence
    seq.mkdir()
    for j, name in enumerate(names):
        (seq / f"s{j:04d}.png").symlink_to(rendered / "frames" / name)
    stream = str(seq / "s%04d.png")
    out, record = tmp_path / "live.csv", tmp_path / "played.csv"
    argv = ["live", "--camera", stream, "--rig", rig, "--sync", str(record),
            "--lost-after", "0.5", "--out", str(out)]  # fmt: skip
    assert al.main(argv) == 2  # no record: refused, the frames kept
    raw = tmp_path / "live.unsynced.csv"
    assert not out.exists() and raw.is_file()
    rows = al.read_log_rows(raw)
    by_file = al.log_frames(al.Rig.load(rendered / "rig.json"), frames_of(rendered), 0.0)
    assert len(rows) == len(by_file) == 156
    live, files = np.array([p for _, p in rows]), np.array([p for _, p in by_file])
    # bit for bit but the one frame the detector misses (test above: 155 detected, 1
    # tracked): its fit starts where the last two frames predict at its time, which is the
    # wall clock here, so it converges to a slightly other point (measured 2.9e-5)
    differ = np.flatnonzero(np.any(live != files, axis=1))
    assert len(differ) <= 1
    np.testing.assert_allclose(live, files, rtol=0, atol=1e-4)
    assert al.main(argv) == 2  # a second failed run writes beside the first, not over it
    assert (tmp_path / "live.unsynced-2.csv").is_file()
    record.write_text("# t0_unix = 1000.25\nt,v,delta\n")
    assert al.main(["sync", str(raw), "--sync", str(record), "--out", str(out)]) == 0
    synced = al.read_log_rows(out)
    np.testing.assert_array_equal([t for t, _ in synced], [t - 1000.25 for t, _ in rows])
