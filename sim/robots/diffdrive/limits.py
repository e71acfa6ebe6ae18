"""The differential-drive robot's input map, written once: the learner's unicycle input
(v, omega) (eq. 23) to the two wheel speeds, within the motors' range.

    w_left, w_right = (v -+ omega b / 2) / r            (track b, wheel radius r)
    both scaled by w_max / max(|w_left|, |w_right|) where one exceeds w_max

so a command beyond the wheel-speed limit keeps its curvature omega / v and is driven
slower. The plant applies it per sample (`wheel_commands`, the model it loaded), whole
trials go through `project` (the same arithmetic in the same order: the same bits). No
mujoco import: `geometry` reads the packaged model file's numbers with the XML parser.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np


def wheel_commands(
    v: float, omega: float, track: float, radius: float, w_max: float
) -> tuple[float, float, bool, float, float]:
    """(v, omega, saturated, w_left, w_right) of the unicycle input (v, omega): the wheel
    speeds (rad/s), scaled together where one exceeds w_max, and the (v, omega) they drive."""
    half = 0.5 * track
    left = (v - omega * half) / radius
    right = (v + omega * half) / radius
    peak = max(abs(left), abs(right))
    if peak <= w_max:
        return v, omega, False, left, right
    scale = w_max / peak
    left, right = left * scale, right * scale
    return 0.5 * radius * (left + right), radius * (right - left) / track, True, left, right


def wheel_rows(u: np.ndarray, track: float, radius: float, w_max: float) -> np.ndarray:
    """`wheel_commands` of every row of u (S, 2): (S, 5) [v, omega, saturated, w_left,
    w_right], elementwise in the same order (the same bits)."""
    u = np.asarray(u, float)
    v, w = u[:, 0], u[:, 1]
    half = 0.5 * track
    left = (v - w * half) / radius
    right = (v + w * half) / radius
    peak = np.maximum(np.abs(left), np.abs(right))
    over = peak > w_max
    scale = np.where(over, w_max / np.where(over, peak, 1.0), 1.0)
    sl, sr = np.where(over, left * scale, left), np.where(over, right * scale, right)
    out = np.empty((len(u), 5))
    out[:, 0] = np.where(over, 0.5 * radius * (sl + sr), v)
    out[:, 1] = np.where(over, radius * (sr - sl) / track, w)
    out[:, 2], out[:, 3], out[:, 4] = over, sl, sr
    return out


@functools.cache
def geometry(path: Path | None = None) -> tuple[float, float, float]:
    """(track b m, wheel radius r m, wheel-speed limit w_max rad/s) of the model file
    (default the packaged diffdrive.xml), read as the plant reads them: the wheel bodies'
    y, the tyre class's sphere size, the motors' ctrlrange."""
    from sim.robots.diffdrive.params import DEFAULT_MODEL_PATH

    root = ET.parse(DEFAULT_MODEL_PATH if path is None else path).getroot()
    body = {b.get("name"): b for b in root.iter("body")}
    track = float(body["wheel_left"].get("pos").split()[1]) - float(
        body["wheel_right"].get("pos").split()[1]
    )
    tyre = next(d for d in root.iter("default") if d.get("class") == "tyre")
    radius = float(tyre.find("geom").get("size").split()[0])
    ranges = [
        abs(float(x))
        for a in root.find("actuator")
        if a.get("name", "").startswith("motor_")
        for x in a.get("ctrlrange").split()
    ]
    return track, radius, min(ranges)


def project(u: np.ndarray, path: Path | None = None) -> np.ndarray:
    """(S, 2) inputs [v, omega] as the robot of the model file drives them (`wheel_rows`)."""
    return wheel_rows(u, *geometry(path))[:, :2]
