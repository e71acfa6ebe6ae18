"""measurement.kind = "rendered" (issue 25): the pose the rig measures is the ArUco
logger's reading of frames MuJoCo renders of the car (carlab.sim_camera.RenderedFrames in
sim.robots.measurement.MeasuredPlant).

- refused in one line, exit 2 and nothing written, without OpenCV or without OpenGL, and
  for keys that do not apply;
- a short run through it (`jetracer-ilc run ellipse_rendered`, frames every 0.3 s, one
  trial) in its own process (MuJoCo picks its GL back end at its first import; MUJOCO_GL
  is left to the command, which asks for EGL): the detector's error against the true pose
  at the frames is the logger's accuracy as bench/logger_accuracy.py measured it
  independently, outside the rig, on ellipse_robot's trial-1 input (docs/lab_programs.md:
  0.37 mm and 0.0018 rad RMS over 467 frames, 640 x 480 from 2 m, 8 cm marker); also for a
  plant without MuJoCo state (the kinematic car drawn at its pose). Skipped, with the
  command's reason, where nothing renders (.ci/run installs EGL, so CI runs them).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenarios import cli
from sim.scenario import config

REPO = Path(__file__).resolve().parent.parent
NO_GL = "cannot render here"


def _cli(out: Path, *argv: str, env: dict | None = None) -> subprocess.CompletedProcess:
    base = ["run", *argv, "--trials", "1", "--no-recording", "--no-figures", "--quiet"]
    return subprocess.run(
        [sys.executable, "-m", "scenarios", *base, "--out", str(out)],
        capture_output=True, text=True, timeout=300,
        env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})},
    )  # fmt: skip


def _refused_in_one_line(err: str, rc: int, out: Path, words: str) -> None:
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("jetracer-ilc: error: "), err
    assert words in err, err
    assert not out.exists()


def test_refused_without_opencv(tmp_path, capsys, monkeypatch):
    # import cv2 raises ImportError where sys.modules holds None for it: OpenCV absent
    monkeypatch.setitem(sys.modules, "cv2", None)
    out = tmp_path / "run"
    rc = cli.main(["run", "ellipse_rendered", "--trials", "1", "--out", str(out)])
    _refused_in_one_line(capsys.readouterr().err, rc, out, "pip install 'jetracer-ilc[camera]'")


def test_refused_without_opengl(tmp_path):
    # MUJOCO_GL=disable: MuJoCo loads without any GL context, as on a machine without one
    pytest.importorskip("cv2", reason="OpenCV missing: pip install 'jetracer-ilc[camera]'")
    out, cache = tmp_path / "run", tmp_path / "cache"
    env = {"MUJOCO_GL": "disable", "JETRACER_ILC_CACHE_DIR": str(cache)}
    proc = _cli(out, "ellipse_rendered", env=env)
    _refused_in_one_line(proc.stderr, proc.returncode, out, f"{NO_GL}: no OpenGL for MuJoCo")
    assert "MUJOCO_GL=egl needs libEGL" in proc.stderr
    # refused before the design: nothing written, in the user's design cache either
    assert not cache.exists() or not any(cache.rglob("*"))


@pytest.mark.parametrize(
    "over, words",
    [
        ({"measurement.camera_height": 3.0}, "measurement.camera_height applies to"),
        ({"measurement.kind": "rendered", "measurement.theta": "continuous"}, "wrapped"),
        ({"measurement.kind": "drawn"}, "measurement.kind 'drawn' is unknown"),
        ({"measurement.kind": "rendered", "measurement.marker_size": 0.5}, "marker_size"),
    ],
)
def test_keys_that_do_not_apply_are_refused(over, words):
    from ilc.errors import JetracerError

    with pytest.raises(JetracerError, match=words):
        config.load("ellipse_robot", over)


class PoseFrames:
    """A frame source without rendering: the recorded true pose at t (linear between
    samples, the start pose before 0; theta wrapped as a tracker's), none in every frame
    whose index is in `missed`; it logs the times it is asked for."""

    def __init__(self, dt: float, period: float, missed: set[int] = frozenset()) -> None:
        self.dt, self.period, self.missed = dt, period, missed
        self.asked: list[float] = []

    def reset(self, plant, pose) -> None:
        self.poses = [np.array(pose, float)]

    def record(self, plant, pose) -> None:
        self.poses.append(np.array(pose, float))

    def read(self, t: float):
        self.asked.append(t)
        if round(t / self.period) in self.missed:
            return None
        f = max(t, 0.0) / self.dt
        i = min(int(np.floor(f + 1e-9)), len(self.poses) - 1)
        a = f - i if i + 1 < len(self.poses) else 0.0
        p = self.poses[i] * (1 - a) + self.poses[min(i + 1, len(self.poses) - 1)] * a
        return np.array([p[0], p[1], np.arctan2(np.sin(p[2]), np.cos(p[2]))])


def _drive(plant, n: int) -> list[dict]:
    # a circle, omega = 2 rad/s at 0.5 m/s: three turns in 9.4 s, theta wraps
    res = [plant.reset(np.array([0.0, 0.0, 3.0]), 1)]
    res += [plant.step(np.array([0.5, 2.0])) for _ in range(n)]
    return [{"pose": r.pose, **r.extras} for r in res]


@pytest.mark.parametrize("latency", [0.0, 0.1])
def test_a_frame_source_is_read_in_frame_order_and_a_missed_frame_is_lost(latency):
    # sim/robots/measurement.py: a source that reports the true pose gives what the noise-free
    # model gives, to rounding (this source interpolates and wraps on its own), through
    # the rig's unwrapping of three turns; a frame it misses is lost as a dropped one (the
    # rig holds the frame before).
    from sim.robots.kinematic import KinematicPlant
    from sim.robots.measurement import MeasuredPlant, MeasurementParams
    from sim.robots.params import PlantParams

    dt, period, n = 0.02, 0.05, 470  # frames between control samples: interpolated
    kin = PlantParams(control_period=dt, integrator="fixed")
    m = MeasurementParams(True, period, latency=latency)
    model = _drive(MeasuredPlant(KinematicPlant(params=kin), m), n)
    src = PoseFrames(dt, period)
    rendered = dataclasses.replace(m, kind="rendered")
    seen = _drive(MeasuredPlant(KinematicPlant(params=kin), rendered, frames=src), n)
    for key in ("pose", "camera_pose", "camera_frame", "true_pose"):
        a, b = np.array([e[key] for e in seen]), np.array([e[key] for e in model])
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    # each frame read once, in order: from the one seen at t = 0 (m_0 = floor(-tau / P))
    # to the last captured, P n dt / P
    first = int(np.floor(-latency / period + 1e-9))
    np.testing.assert_allclose(src.asked, period * np.arange(first, 188 + 1), rtol=0, atol=1e-12)
    # frames 10..14 missed: their log rows carry no frame, the seen pose holds frame 9
    gap = PoseFrames(dt, period, missed=set(range(10, 15)))
    held = _drive(MeasuredPlant(KinematicPlant(params=kin), rendered, frames=gap), n)
    frame = np.array([e["camera_frame"] for e in held])
    t = dt * np.arange(n + 1)
    c = np.floor(t / period + 1e-9)  # the newest frame captured by t_j, logged at t_j if
    captured = c * period > t - dt + 1e-9  # it was captured within (t_j - dt, t_j]
    in_gap = captured & (c >= 10) & (c <= 14)
    assert np.all(frame[in_gap] == 0.0) and np.all(frame[captured & ~in_gap] == 1.0)
    j = int(np.searchsorted(t, 10 * period + latency - 1e-9))  # frame 10 would arrive here
    np.testing.assert_allclose(held[j + 5]["pose"], model[j - 1]["pose"], rtol=0, atol=1e-12)


def test_rendered_without_a_frame_source_is_refused():
    from ilc.errors import JetracerError
    from sim.robots.kinematic import KinematicPlant
    from sim.robots.measurement import MeasuredPlant, MeasurementParams

    with pytest.raises(JetracerError, match="needs its frame source"):
        MeasuredPlant(KinematicPlant(), MeasurementParams(True, kind="rendered"))


def _frame_errors(run: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """Position (m) and heading (rad) error of the camera's log against the true pose at
    the frames of trial 1, and the number of control samples."""
    from sim.run.rundir import load_trials

    t = load_trials(run)
    cam, frame = t["extra_camera_pose"][0], t["extra_camera_frame"][0]
    true = t["extra_true_pose"][0]
    k = frame == 1.0
    e = np.hypot(*(cam[k, :2] - true[k, :2]).T)
    dth = np.angle(np.exp(1j * (cam[k, 2] - true[k, 2])))
    return e, dth, len(frame)


def _within_the_loggers_accuracy(e: np.ndarray, dth: np.ndarray) -> None:
    """RMS within -40 % / +50 % of bench/logger_accuracy.py's 0.37 mm and 0.0018 rad, the
    worst frame within 2x the bench's worst (0.92 mm, 0.0093 rad)."""
    assert 0.22e-3 < np.sqrt(np.mean(e**2)) < 0.56e-3
    assert 0.0011 < np.sqrt(np.mean(dth**2)) < 0.0027
    assert e.max() < 1.9e-3 and np.abs(dth).max() < 0.019


@pytest.fixture(scope="module")
def rendered_run(tmp_path_factory):
    """ellipse_rendered (ellipse_robot on the MuJoCo car) for one trial, a frame every
    0.3 s (94 frames of the 28 s trial), in its own process; skipped where nothing renders."""
    pytest.importorskip("cv2", reason="OpenCV missing: pip install 'jetracer-ilc[camera]'")
    out = tmp_path_factory.mktemp("rendered") / "run"
    proc = _cli(out, "ellipse_rendered", "--set", "measurement.period=0.3")
    if proc.returncode == 2 and NO_GL in proc.stderr:
        pytest.skip(proc.stderr.strip())
    assert proc.returncode == 0, proc.stderr
    return out


def test_rendered_frames_read_within_the_loggers_accuracy(rendered_run):
    # bench/logger_accuracy.py (the logger outside the rig, every frame of the ellipse):
    # 0.37 mm and 0.0018 rad RMS. Here a frame every 0.3 s of the same path: measured
    # 0.367 mm and 0.00172 rad RMS over 92 frames. Bounds: the bench's numbers within
    # -40 % / +50 % (a 92-frame subsample of a 467-frame RMS; the lower bound shows the
    # pose is the detector's and not the true one), well inside the 3 mm / 0.01 rad.
    e, dth, samples = _frame_errors(rendered_run)
    # frames at 0.3 s on the 60 ms grid: 94 captured in the 28 s trial; the detector missed
    # 2 (measured), too far apart (0.3 s > 0.2 s, TRACK_GAP) for the tracker to refit them
    assert samples == 467 and 90 <= len(e) <= 94
    _within_the_loggers_accuracy(e, dth)


def test_a_run_through_rendered_frames(rendered_run):
    # The run's metrics: the logged trial (what the law learns from, the camera's log on the
    # grid) against the true pose; the status judged on the true pose (sim/robots/measurement.py).
    from sim.run.rundir import load_summary

    s = load_summary(rendered_run)
    assert s["config"]["measurement"]["kind"] == "rendered"
    assert s["status_reason"].startswith("rms_error_true (true pose)")
    m = s["trials"][0]
    # trial 1 of ellipse_robot from rest plays its first input open loop: the camera cannot
    # move it, 1.2207 m RMS off the path as without one (`run ellipse_robot --trials 1`,
    # measured to all digits; 1.221 in docs/lab_programs.md's rehearsal table). The log, the
    # detector's frames 0.3 s apart interpolated on the grid, within 1 mm of that RMS
    # (measured 1.2210 m: 0.3 mm off).
    assert m["rms_position_error_true"] == pytest.approx(1.2207114, abs=1e-7)
    assert m["rms_position_error"] == pytest.approx(m["rms_position_error_true"], abs=1e-3)


def test_a_plant_without_mujoco_state_is_drawn_at_its_pose(tmp_path):
    # The kinematic car (the paper's ellipse, 2 pi s) drawn level at its pose, a frame every
    # 0.12 s (53 frames): measured 0.378 mm and 0.00167 rad RMS, the MuJoCo car's accuracy
    # without its roll and pitch (those are not what limits the detector); bounds as above.
    pytest.importorskip("cv2", reason="OpenCV missing: pip install 'jetracer-ilc[camera]'")
    out = tmp_path / "run"
    sets = ["plant.integrator=fixed", "measurement.enabled=true", "measurement.kind=rendered",
            "measurement.period=0.12", "ilc.gains=paper"]  # fmt: skip
    proc = _cli(out, "ellipse", *(a for kv in sets for a in ("--set", kv)))
    if proc.returncode == 2 and NO_GL in proc.stderr:
        pytest.skip(proc.stderr.strip())
    assert proc.returncode == 0, proc.stderr
    e, dth, samples = _frame_errors(out)
    assert samples == 315 and len(e) == 53
    _within_the_loggers_accuracy(e, dth)
