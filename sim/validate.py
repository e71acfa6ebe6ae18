"""The MuJoCo JetRacer checked against the kinematic bicycle (eq. 23-24).

Steady-state circles with constant inputs u = [v, v tan(delta) / L] over a grid of speed,
steering angle and floor friction: the rear axle's turning radius against L / tan(delta),
the yaw rate against v tan(delta) / L and the sideslip at the CoG against the kinematic
atan(l_r tan(delta) / L). Plus a straight-line speed step (rise time, steady speed).
Everything is driven through MujocoPlant.step, so the limits, the Ackermann split and
the actuators are the ones the ILC experiments see.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ilc.errors import JetracerError
from sim.mujoco_plant import MujocoParams, MujocoPlant
from sim.vehicle import G, VehicleParams


@dataclass(frozen=True)
class ValidationGrid:
    """What validate-model runs; the default takes a few seconds on one core."""

    speeds: tuple[float, ...] = (0.1, 0.2, 0.3, 0.5, 1.0, 1.5, 2.0, 2.5)  # m/s
    deltas: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5)  # rad, bicycle angle (< 30 deg)
    frictions: tuple[float, ...] = (1.0, 0.6, 0.3)  # 1, floor mu
    settle_time: float = 3.0  # s, transient left out of the fits (speed tau ~0.22 s, model)
    min_arc: float = 1.5  # rad, kinematic heading change covered by the fitted part
    min_fit_time: float = 2.0  # s, shortest fitted part
    max_time: float = 20.0  # s, longest circle run
    step_speed: float = 1.0  # m/s, command of the straight-line speed step
    step_time: float = 3.0  # s, duration of the speed step
    step_period: float = 0.01  # s, sampling of the speed step (finer than the 60 ms loop)

    def __post_init__(self) -> None:
        for name in ("speeds", "deltas", "frictions"):
            values = getattr(self, name)
            if not values or not all(x > 0 for x in values):
                raise JetracerError(f"validation {name} must be a non-empty list of values > 0")


@dataclass(frozen=True)
class CircleResult:
    """One steady-state circle; radii in m, rates in rad/s, angles in deg.

    path: (sample, 2) rear-axle x, y of the fitted part, m (for figures).
    """

    v: float  # m/s, commanded speed
    delta: float  # rad, commanded bicycle angle
    mu: float  # 1, floor friction
    radius: float  # m, circle fitted to the rear-axle path
    fit_rms: float  # m, rms distance of the path from the fitted circle (large: not a circle)
    radius_kinematic: float  # m, L / tan(delta)
    yaw_rate: float  # rad/s, slope of theta over the fitted part
    yaw_rate_kinematic: float  # rad/s, v tan(delta) / L with the commanded v
    speed: float  # m/s, measured rear-axle speed, radius * |yaw rate|
    sideslip_deg: float  # deg, mean beta at the CoG over the fitted part
    sideslip_kinematic_deg: float  # deg, atan(l_r tan(delta) / L), l_r = CoG ahead of axle
    lateral_accel_kinematic: float  # m/s^2, v^2 tan(delta) / L, the no-slip demand
    failed: str | None = None
    path: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)), repr=False)

    @property
    def radius_error(self) -> float:
        """1, radius / radius_kinematic - 1."""
        return self.radius / self.radius_kinematic - 1.0

    @property
    def yaw_rate_ratio(self) -> float:
        """1, measured yaw rate over the kinematic one at the commanded speed."""
        return self.yaw_rate / self.yaw_rate_kinematic

    @property
    def grip_use(self) -> float:
        """1, kinematic lateral demand over the friction limit, v^2 tan(delta) / (L mu g)."""
        return self.lateral_accel_kinematic / (self.mu * G)

    def to_json(self) -> dict[str, object]:
        return {
            "v": self.v,
            "delta": self.delta,
            "mu": self.mu,
            "radius": self.radius,
            "radius_kinematic": self.radius_kinematic,
            "radius_error_pct": 100.0 * self.radius_error,
            "fit_rms": self.fit_rms,
            "yaw_rate_ratio": self.yaw_rate_ratio,
            "speed": self.speed,
            "sideslip_deg": self.sideslip_deg,
            "sideslip_kinematic_deg": self.sideslip_kinematic_deg,
            "grip_use": self.grip_use,
            "failed": self.failed,
        }


@dataclass(frozen=True)
class SpeedStepResult:
    """Straight-line response to a speed step from rest.

    time, speed: (sample,) s and m/s, rear-axle speed from pose differences.
    """

    v_cmd: float  # m/s
    rise_time: float  # s, 10 -> 90 percent of the steady speed
    steady_speed: float  # m/s, mean over the last third
    overshoot: float  # 1, max speed / steady speed - 1
    time: np.ndarray = dataclasses.field(repr=False)
    speed: np.ndarray = dataclasses.field(repr=False)

    def to_json(self) -> dict[str, object]:
        return {
            "v_cmd": self.v_cmd,
            "rise_time": self.rise_time,
            "steady_speed": self.steady_speed,
            "steady_ratio": self.steady_speed / self.v_cmd,
            "overshoot": self.overshoot,
        }


@dataclass(frozen=True)
class TargetCheck:
    """One acceptance target of issue #4 and whether the model meets it."""

    name: str
    passed: bool
    detail: str


@dataclass(frozen=True)
class ValidationResult:
    circles: tuple[CircleResult, ...]
    speed_step: SpeedStepResult
    targets: tuple[TargetCheck, ...]

    def to_json(self) -> dict[str, object]:
        """JSON-ready dict; non-finite numbers (failed runs) become None (null)."""
        return _finite_or_none(
            {
                "circles": [c.to_json() for c in self.circles],
                "speed_step": self.speed_step.to_json(),
                "targets": [dataclasses.asdict(t) for t in self.targets],
            }
        )


def _finite_or_none(x: object) -> object:
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def fit_circle(xy: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (Kasa): centre x, y and radius (m) of points xy (sample, 2).

    Solves x^2 + y^2 + a x + b y + c = 0; exact for points on a circle, and unbiased
    enough here (noise-free simulation, arcs of 1.5 rad or more).
    """
    xy = np.asarray(xy, float)
    a = np.c_[xy, np.ones(len(xy))]
    rhs = -(xy**2).sum(axis=1)
    (p, q, c), *_ = np.linalg.lstsq(a, rhs, rcond=None)
    cx, cy = -p / 2, -q / 2
    return float(cx), float(cy), float(math.sqrt(max(cx * cx + cy * cy - c, 0.0)))


def run_circle(plant: MujocoPlant, v: float, delta: float, grid: ValidationGrid) -> CircleResult:
    """Drive one constant-input circle on `plant` (its trial-1 friction) and fit it."""
    L = plant.wheelbase
    omega = v * math.tan(delta) / L
    period = plant.control_period
    t_fit = max(grid.min_arc / abs(omega), grid.min_fit_time)
    n = int(round(min(grid.settle_time + t_fit, grid.max_time) / period))
    n0 = int(round(grid.settle_time / period))
    res = plant.reset(np.zeros(3), trial=1)
    poses = np.empty((n + 1, 3))
    beta = np.empty(n + 1)
    poses[0], beta[0] = res.pose, res.extras["sideslip"]
    u = np.array([v, omega])
    failed = res.failed
    k = 0
    while failed is None and k < n:
        k += 1
        res = plant.step(u)
        poses[k], beta[k], failed = res.pose, res.extras["sideslip"], res.failed
    mu = plant.params.friction_for_trial(1)
    lr = plant.cog_distance
    common = dict(
        v=v,
        delta=delta,
        mu=mu,
        radius_kinematic=L / math.tan(delta),
        yaw_rate_kinematic=omega,
        sideslip_kinematic_deg=math.degrees(math.atan(lr * math.tan(delta) / L)),
        lateral_accel_kinematic=v * omega,
    )
    if failed is not None or k < n0 + 3:
        nan = math.nan
        return CircleResult(
            radius=nan,
            fit_rms=nan,
            yaw_rate=nan,
            speed=nan,
            sideslip_deg=nan,
            failed=failed,
            **common,
        )
    fit = poses[n0 : k + 1]
    cx, cy, radius = fit_circle(fit[:, :2])
    rms = float(np.sqrt(np.mean((np.hypot(fit[:, 0] - cx, fit[:, 1] - cy) - radius) ** 2)))
    t = period * np.arange(len(fit))
    yaw_rate = float(np.polyfit(t, fit[:, 2], 1)[0])
    return CircleResult(
        radius=radius,
        fit_rms=rms,
        yaw_rate=yaw_rate,
        speed=radius * abs(yaw_rate),
        sideslip_deg=float(np.degrees(np.mean(beta[n0 : k + 1]))),
        path=fit[:, :2].copy(),
        **common,
    )


def run_speed_step(
    vehicle: VehicleParams, params: MujocoParams, grid: ValidationGrid
) -> SpeedStepResult:
    """Straight line from rest at v = grid.step_speed, sampled every grid.step_period."""
    plant = MujocoPlant(vehicle, dataclasses.replace(params, control_period=grid.step_period))
    n = int(round(grid.step_time / plant.control_period))
    poses = np.empty((n + 1, 3))
    poses[0] = plant.reset(np.zeros(3), trial=1).pose
    u = np.array([grid.step_speed, 0.0])
    k = 0
    for k in range(1, n + 1):
        res = plant.step(u)
        poses[k] = res.pose
        if res.failed:
            raise JetracerError(f"speed step failed: {res.failed}")
    speed = np.linalg.norm(np.diff(poses[: k + 1, :2], axis=0), axis=1) / plant.control_period
    time = plant.control_period * (np.arange(len(speed)) + 0.5)  # midpoints of the differences
    steady = float(np.mean(speed[-max(len(speed) // 3, 1) :]))
    rise = _crossing(time, speed, 0.9 * steady) - _crossing(time, speed, 0.1 * steady)
    return SpeedStepResult(
        v_cmd=grid.step_speed,
        rise_time=float(rise),
        steady_speed=steady,
        overshoot=float(np.max(speed) / steady - 1.0),
        time=time,
        speed=speed,
    )


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time y reaches `level`, linearly interpolated; nan if it never does."""
    above = np.flatnonzero(y >= level)
    if not len(above):
        return math.nan
    j = int(above[0])
    if j == 0:
        return float(t[0])
    return float(t[j - 1] + (level - y[j - 1]) / (y[j] - y[j - 1]) * (t[j] - t[j - 1]))


def check_targets(circles: tuple[CircleResult, ...]) -> tuple[TargetCheck, ...]:
    """Issue #4's targets: no-slip radius within 3 percent at v <= 0.3 m/s, mu = 1,
    delta in 0.1..0.4 rad; yaw rate below 80 percent of kinematic at v = 2 m/s,
    mu = 0.3, delta = 0.3 rad (a_c = 8.2 m/s^2 > 0.3 g: it must slide)."""
    out = []
    low = [
        c
        for c in circles
        if c.v <= 0.3 + 1e-12 and c.mu == 1.0 and 0.1 - 1e-12 <= c.delta <= 0.4 + 1e-12
    ]
    if low:
        worst = max(low, key=lambda c: abs(c.radius_error) if c.failed is None else math.inf)
        ok = all(c.failed is None and abs(c.radius_error) <= 0.03 for c in low)
        out.append(
            TargetCheck(
                "low-speed radius within 3 % of L/tan(delta)",
                ok,
                f"{len(low)} circles, worst {100 * worst.radius_error:+.2f} % "
                f"(v = {worst.v}, delta = {worst.delta})",
            )
        )
    limit = [c for c in circles if c.v == 2.0 and c.mu == 0.3 and c.delta == 0.3]
    for c in limit:
        out.append(
            TargetCheck(
                "yaw rate below 80 % of kinematic at the friction limit",
                c.failed is None and c.yaw_rate_ratio < 0.8,
                f"v = 2, mu = 0.3, delta = 0.3: yaw-rate ratio {c.yaw_rate_ratio:.3f}, "
                f"radius {c.radius:.3f} m vs {c.radius_kinematic:.3f} m"
                + (f" (failed: {c.failed})" if c.failed else ""),
            )
        )
    return tuple(out)


def validate_model(
    vehicle: VehicleParams | None = None,
    params: MujocoParams | None = None,
    grid: ValidationGrid | None = None,
) -> ValidationResult:
    """Run the circle grid and the speed step; one plant per friction value."""
    vehicle = vehicle or VehicleParams()
    params = params or MujocoParams()
    grid = grid or ValidationGrid()
    params = dataclasses.replace(params, patches=(), friction_per_trial=None)
    circles = []
    for mu in grid.frictions:
        plant = MujocoPlant(vehicle, dataclasses.replace(params, friction=mu))
        for v in grid.speeds:
            for delta in grid.deltas:
                if delta > vehicle.delta_max:
                    raise JetracerError(
                        f"validation delta {delta} rad exceeds vehicle delta_max "
                        f"{vehicle.delta_max:.3f} rad"
                    )
                circles.append(run_circle(plant, v, delta, grid))
    circles_t = tuple(circles)
    step = run_speed_step(vehicle, params, grid)
    return ValidationResult(circles_t, step, check_targets(circles_t))
