"""Calibration runs for the lab (`jetracer-ilc calibrate`): short schedules that excite what
`fit-car` (sim/lab/fit_car.py) needs, within the car's limits and the floor's size.

The paper calibrated its robot by hand first ("characteristics of the steering angle and
wheels speed were examined", Sec. 6.2). These schedules do it with a camera:

    speeds.csv        straight line, speed steps up and down: the speed lag (motor_kv) and
                      the trim (a straight command drives a curve)
    circle_left.csv   constant steering, one lap at a low and one at a high speed: the
    circle_right.csv  steering characteristic both ways (trim: the two radii differ) and
                      whether it depends on speed
    slalom.csv        steering alternating under a constant speed: the steering lag

Each starts from rest at a stated pose on the floor (floor frame: origin at a corner, x
along its width W, y along its depth H, m) and ends at rest. The commanded (kinematic) path
of every schedule keeps MARGIN from every edge of the floor; the speeds and angles are at
most SPEED_SHARE of the vehicle's speed limit and STEER_SHARE of its steering limit.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ilc.errors import JetracerError
from sim.robots.kinematic import arc_steps
from sim.robots.vehicle import VehicleParams, omega_from_steering
from sim.run.schedule import Schedule, write_schedule

DEFAULT_FLOOR = (4.0, 3.0)  # m, W x H: a lab floor
MARGIN = 0.3  # m, kinematic path to floor edge: half the car's 0.26 m length + its coast
SPEED_SHARE = 0.4  # of vehicle.speed_max: the highest commanded speed (1 m/s on the car)
STEER_SHARE = 0.6  # of vehicle.delta_max: the circles' steering angle (18 deg on the car)


@dataclasses.dataclass(frozen=True)
class CalibrationRun:
    """One schedule: its name, what it excites, the schedule, its start pose [x, y, theta]
    on the floor and its commanded path (S, 3)."""

    name: str
    purpose: str
    schedule: Schedule
    start: np.ndarray
    path: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.schedule.time[-1] - self.schedule.time[0])


def parse_floor(text: str) -> tuple[float, float]:
    """'WxH' (m) -> (W, H)."""
    w, sep, h = text.lower().partition("x")
    try:
        size = (float(w), float(h))
    except ValueError:
        size = (math.nan, math.nan)
    if not sep or not all(math.isfinite(s) and 1.0 <= s <= 100.0 for s in size):
        raise JetracerError(f"--floor {text!r}: give WxH in m, each 1..100, e.g. 4x3")
    return size


def _held(levels: list[tuple[float, float, float]], period: float) -> Schedule:
    """Rows of (duration s, v m/s, delta rad) held in turn, sampled every `period`, then one
    row at rest."""
    t, v, d = [], [], []
    now = 0.0
    for dur, vi, di in levels:
        n = int(round(dur / period))
        t.extend(now + period * np.arange(n))
        v.extend([vi] * n)
        d.extend([di] * n)
        now += n * period
    return Schedule(np.array(t), np.array(v), np.array(d))


def _path(sched: Schedule, start: np.ndarray, wheelbase: float) -> np.ndarray:
    """The commanded kinematic path (S + 1, 3) of the held schedule (eq. 23 per period)."""
    period = float(sched.time[1] - sched.time[0])
    w = omega_from_steering(sched.v, sched.delta, wheelbase)
    out = [np.asarray(start, float)]
    for vi, wi in zip(sched.v, w, strict=True):
        out.append(arc_steps(out[-1][None], np.array([vi]), np.array([wi]), period)[0])
    return np.array(out)


def calibration_runs(
    vehicle: VehicleParams, period: float, floor: tuple[float, float] = DEFAULT_FLOOR
) -> tuple[CalibrationRun, ...]:
    """The four schedules for a car with `vehicle`'s limits on a W x H floor, at the robot's
    period (s); a floor too small for one is a JetracerError saying how big it must be."""
    W, H = floor
    L = vehicle.wheelbase
    v_hi = SPEED_SHARE * vehicle.speed_max
    steer = STEER_SHARE * vehicle.delta_max
    rest = (1.0, 0.0, 0.0)  # 1 s at rest: the car settles in the log
    runs = []

    # speed steps along the floor's width: 0.4, 0.8, 0.3, 0.6 of v_hi, then stop
    length = W - 2 * MARGIN
    steps = [(1.5, 0.4), (1.2, 0.8), (1.5, 0.3), (1.0, 0.6)]
    need = sum(d * f * v_hi for d, f in steps)
    k = min(1.0, 0.95 * length / need)  # a shorter floor: shorter steps (5 %: rounding)
    sched = _held([(d * k, f * v_hi, 0.0) for d, f in steps] + [rest], period)
    start = np.array([MARGIN, H / 2, 0.0])
    runs.append(
        CalibrationRun(
            "speeds",
            "speed steps on a straight line: speed lag and gain (motor_kv), trim",
            sched,
            start,
            _path(sched, start, L),
        )
    )
    # circles about the floor's centre: one lap at v_hi / 2, one at v_hi
    radius = L / math.tan(steer)
    lap = 2 * math.pi * radius
    for name, sign in (("circle_left", 1.0), ("circle_right", -1.0)):
        sched = _held(
            [
                (lap / (0.5 * v_hi), 0.5 * v_hi, sign * steer),
                (lap / v_hi, v_hi, sign * steer),
                rest,
            ],
            period,
        )
        start = np.array([W / 2, H / 2 - sign * radius, 0.0])
        runs.append(
            CalibrationRun(
                name,
                f"constant steering {'left' if sign > 0 else 'right'} at two speeds: the steering "
                "characteristic (trim, yaw gain) and its speed dependence",
                sched,
                start,
                _path(sched, start, L),
            )
        )
    # slalom along the width: delta = (steer / 2) cos(2 pi t / 2 s) at v_hi / 2
    v = 0.5 * v_hi
    dur = (W - 2 * MARGIN) / v - 0.5
    t = period * np.arange(int(round(dur / period)))
    d = 0.5 * steer * np.cos(2 * math.pi * t / 2.0)
    tail = _held([rest], period)
    sched = Schedule(
        np.r_[t, t[-1] + period + tail.time],
        np.r_[np.full(len(t), v), tail.v],
        np.r_[d, tail.delta],
    )
    start = np.array([MARGIN, H / 2, 0.0])
    runs.append(
        CalibrationRun(
            "slalom",
            "steering alternating every second at constant speed: the steering lag",
            sched,
            start,
            _path(sched, start, L),
        )
    )
    for r in runs:
        x, y = r.path[:, 0], r.path[:, 1]
        if (
            x.min() < MARGIN - 1e-9
            or x.max() > W - MARGIN + 1e-9
            or y.min() < MARGIN - 1e-9
            or (y.max() > H - MARGIN + 1e-9)
        ):
            need_w = x.max() - x.min() + 2 * MARGIN
            need_h = y.max() - y.min() + 2 * MARGIN
            raise JetracerError(
                f"--floor {W:g}x{H:g}: the {r.name} schedule needs {need_w:.2f} x {need_h:.2f} m "
                f"({MARGIN} m from each edge); give a larger --floor"
            )
    return tuple(runs)


def readme(runs: tuple[CalibrationRun, ...], floor: tuple[float, float], scenario: str) -> str:
    """DIR/README.md: how to play and log the schedules, and the fit-car command."""
    W, H = floor
    lines = [
        "# Calibration runs (jetracer-ilc calibrate)",
        "",
        f"For a {W:g} x {H:g} m floor; floor frame: origin at a corner, x along the {W:g} m "
        "side, y along the other, theta from x (rad). Scenario: " + scenario + ".",
        "",
        "| schedule | start x, y, theta | seconds | what it excites |",
        "|---|---|---|---|",
    ]
    for r in runs:
        x, y, th = r.start
        pose = f"{x:.2f} m, {y:.2f} m, {th:.2f} rad"
        lines.append(f"| {r.name}.csv | {pose} | {r.duration:.1f} | {r.purpose} |")
    logs = " ".join(f"log_{r.name}.csv --schedule {r.name}.csv" for r in runs)
    lines += [
        "",
        "For each schedule:",
        "",
        "1. Put the car at rest at the start pose (the rear axle's centre; heading theta).",
        "2. Play the schedule open loop on the robot, one row per period (column t), as a "
        "learned schedule is played (columns v, delta or the wheel angles and wheel speed).",
        "3. Log the overhead camera from the moment the schedule starts: a CSV with a header "
        "t, x, y, theta (s, m, m, rad; t = 0 at the first row; the rear axle's pose), at the "
        "camera's own rate; dropped frames are fine (gaps up to 0.3 s).",
        "",
        "The commanded path keeps 0.3 m from every edge; a car with a steering trim drifts "
        "from it, so watch the first run. Then fit the twin:",
        "",
        f"    jetracer-ilc fit-car {logs} --scenario {scenario} --out mycar.toml",
        "",
        'and use it in any scenario: --set plant.car="mycar.toml".',
        "",
    ]
    return "\n".join(lines)


def write_runs(
    out: Path, runs: tuple[CalibrationRun, ...], vehicle: VehicleParams, text: str
) -> list[Path]:
    """The schedules (sim.run.schedule.write_schedule, the start pose in the comment line) and
    README.md in `out` (created)."""
    from sim.run.rundir import atomic_write

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in runs:
        x, y, th = r.start
        paths.append(
            write_schedule(
                out / f"{r.name}.csv",
                r.schedule,
                vehicle.wheelbase,
                vehicle.track,
                vehicle.wheel_radius,
                comment=f"calibrate {r.name}: start at rest at x={x:.3f} y={y:.3f} theta={th:.3f}",
            )
        )
    atomic_write(out / "README.md", lambda fh: fh.write(text))
    return [*paths, out / "README.md"]
