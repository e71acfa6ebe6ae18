"""The differential-drive robot (sim/robots/diffdrive) checked against the unicycle (eq. 23,
docs/theory.md).

A unicycle driven with constant (v, omega) turns on a circle of radius v / omega at yaw rate
omega, and with v = 0 turns in place about its axle midpoint. On the MuJoCo robot, driven
through DiffDrivePlant.step (the wheel-speed map and limits the ILC experiments see):

- turning in place: the yaw rate against omega and how far the axle midpoint wanders;
- steady circles over a grid of speed, yaw rate and floor friction: the radius of the fitted
  axle path against v / omega and the yaw rate against omega, each circle marked with its
  lateral demand v omega over the slip limit mu g s (s: the share of the weight on the
  driven wheels; the ball caster is frictionless, so only they hold the robot in the turn);
- a straight-line speed step from rest: the 63 percent rise (the speed lag), the 10-90
  percent rise, the overshoot and the steady speed; and steps of the yaw rate while driving
  straight (the yaw-rate lag and gain).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ilc.errors import JetracerError
from sim.robots.diffdrive.params import DiffDriveParams
from sim.robots.diffdrive.plant import DiffDrivePlant
from sim.robots.vehicle import G
from sim.validation.validate import _crossing, fit_circle

YAW_STEPS = ((0.3, 0.5), (0.5, 1.0))  # (v m/s, omega rad/s) of the yaw-rate steps
RADIUS_TOLERANCE = 0.01  # 1, the target: radius within 1 % of v / omega below the limit


@dataclass(frozen=True)
class DiffDriveGrid:
    """What the validation runs (about a second of computing)."""

    speeds: tuple[float, ...] = (0.1, 0.3, 0.5, 0.7)  # m/s
    yaw_rates: tuple[float, ...] = (0.5, 1.0, 2.0, 3.0)  # rad/s
    frictions: tuple[float, ...] = (1.0, 0.1)  # 1, floor mu (0.1: beyond the slip limit)
    spin_rates: tuple[float, ...] = (1.0, 3.0, 6.0)  # rad/s, turning in place
    settle_time: float = 3.0  # s, left out of the fits (the speed loop's integral settles)
    min_arc: float = 1.5  # rad, heading change covered by the fitted part
    min_fit_time: float = 2.0  # s, shortest fitted part
    step_speed: float = 0.5  # m/s, command of the speed step
    step_time: float = 2.0  # s
    step_period: float = 0.01  # s, sampling of the speed step (finer than the 60 ms loop)


@dataclass(frozen=True)
class Circle:
    """One constant-input run; radii m, rates rad/s."""

    v: float  # m/s, commanded
    omega: float  # rad/s, commanded
    mu: float
    radius: float  # m, circle fitted to the axle path
    yaw_rate: float  # rad/s, slope of theta over the fitted part
    fit_rms: float  # m, rms distance of the path from the fitted circle
    grip_use: float  # 1, v omega / (mu g s): above 1 the driven wheels cannot hold the turn
    saturated: bool  # a wheel-speed limit scaled the command
    failed: str | None = None

    @property
    def radius_kinematic(self) -> float:
        return self.v / self.omega

    @property
    def radius_error(self) -> float:
        """1, radius / (v / omega) - 1."""
        return self.radius / self.radius_kinematic - 1.0

    @property
    def yaw_rate_ratio(self) -> float:
        return self.yaw_rate / self.omega


@dataclass(frozen=True)
class Spin:
    """Turning in place at omega: yaw rate and the axle midpoint's largest excursion (m)."""

    omega: float
    yaw_rate: float
    drift: float


@dataclass(frozen=True)
class SpeedStep:
    """Straight line from rest at v_cmd: tau (63 percent), 10-90 rise, overshoot, steady."""

    v_cmd: float
    tau: float  # s
    rise_time: float  # s
    overshoot: float  # 1
    steady_speed: float  # m/s
    time: np.ndarray = dataclasses.field(repr=False)
    speed: np.ndarray = dataclasses.field(repr=False)


@dataclass(frozen=True)
class YawStep:
    """A step of omega from 0 while driving straight at v: 63 percent rise (the yaw-rate
    lag), overshoot and the steady yaw rate over the commanded one."""

    v: float  # m/s
    omega: float  # rad/s, the step
    tau: float  # s
    overshoot: float  # 1
    gain: float  # 1


@dataclass(frozen=True)
class DiffDriveValidation:
    spins: tuple[Spin, ...]
    circles: tuple[Circle, ...]
    step: SpeedStep
    driven_share: float  # 1, the share of the weight on the driven wheels at rest
    yaw_steps: tuple[YawStep, ...] = ()

    def below_limit(self) -> tuple[Circle, ...]:
        """The circles below the slip limit and the wheel-speed limit."""
        return tuple(
            c for c in self.circles if c.failed is None and c.grip_use < 1 and not c.saturated
        )

    def worst_radius_error(self) -> float:
        """1, the largest |radius error| below the slip limit."""
        return max(abs(c.radius_error) for c in self.below_limit())


def driven_share(plant: DiffDrivePlant) -> float:
    """The share of the robot's weight on its driven wheels at rest (contact forces)."""
    forces = plant.reset(np.zeros(3), 1).extras["drive_normal_force"]
    return float((forces[0] + forces[1]) / np.sum(forces))


def run_spin(plant: DiffDrivePlant, omega: float, grid: DiffDriveGrid) -> Spin:
    """Turn in place at omega for settle_time + min_fit_time; fit the yaw rate after the settle."""
    poses, _ = _drive(plant, 0.0, omega, grid.settle_time + grid.min_fit_time)
    n0 = int(round(grid.settle_time / plant.control_period))
    fit = poses[n0:]
    t = plant.control_period * np.arange(len(fit))
    drift = float(np.max(np.hypot(poses[:, 0], poses[:, 1])))
    return Spin(omega, float(np.polyfit(t, fit[:, 2], 1)[0]), drift)


def run_circle(plant: DiffDrivePlant, v: float, omega: float, grid: DiffDriveGrid, share: float):
    """One constant-input circle on `plant` (its trial-1 friction), fitted after the settle."""
    t_fit = max(grid.min_arc / abs(omega), grid.min_fit_time)
    poses, failed = _drive(plant, v, omega, grid.settle_time + t_fit)
    mu = plant.params.friction_for_trial(1)
    saturated = plant.command(v, omega)[2]
    common = dict(v=v, omega=omega, mu=mu, grip_use=v * omega / (mu * G * share))
    n0 = int(round(grid.settle_time / plant.control_period))
    if failed is not None or len(poses) < n0 + 3:
        nan = math.nan
        return Circle(
            radius=nan, yaw_rate=nan, fit_rms=nan, saturated=saturated, failed=failed, **common
        )
    fit = poses[n0:]
    cx, cy, radius = fit_circle(fit[:, :2])
    rms = float(np.sqrt(np.mean((np.hypot(fit[:, 0] - cx, fit[:, 1] - cy) - radius) ** 2)))
    t = plant.control_period * np.arange(len(fit))
    yaw = float(np.polyfit(t, fit[:, 2], 1)[0])
    return Circle(radius=radius, yaw_rate=yaw, fit_rms=rms, saturated=saturated, **common)


def run_speed_step(params: DiffDriveParams, grid: DiffDriveGrid) -> SpeedStep:
    """Straight line from rest at grid.step_speed, sampled every grid.step_period."""
    plant = DiffDrivePlant(dataclasses.replace(params, control_period=grid.step_period))
    poses, failed = _drive(plant, grid.step_speed, 0.0, grid.step_time)
    if failed is not None:
        raise JetracerError(f"speed step failed: {failed}")
    dt = plant.control_period
    speed = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) / dt
    time = dt * (np.arange(len(speed)) + 0.5)  # midpoints of the differences
    steady = float(np.mean(speed[-max(len(speed) // 4, 1) :]))
    return SpeedStep(
        v_cmd=grid.step_speed,
        tau=_crossing(time, speed, (1 - math.exp(-1)) * steady),
        rise_time=_crossing(time, speed, 0.9 * steady) - _crossing(time, speed, 0.1 * steady),
        overshoot=float(np.max(speed) / steady - 1.0),
        steady_speed=steady,
        time=time,
        speed=speed,
    )


def run_yaw_step(params: DiffDriveParams, v: float, omega: float, grid: DiffDriveGrid) -> YawStep:
    """1 s straight at v from rest, then omega for grid.step_time, sampled every physics
    step (2 ms); the yaw rate from heading differences."""
    dt = 0.002
    plant = DiffDrivePlant(dataclasses.replace(params, control_period=dt))
    plant.reset(np.zeros(3), trial=1)
    for _ in range(round(1.0 / dt)):
        res = plant.step(np.array([v, 0.0]))
    theta = [res.pose[2]]
    for _ in range(round(grid.step_time / dt)):
        res = plant.step(np.array([v, omega]))
        if res.failed is not None:
            raise JetracerError(f"yaw step failed: {res.failed}")
        theta.append(res.pose[2])
    rate = np.diff(theta) / dt
    time = dt * (np.arange(len(rate)) + 0.5)
    steady = float(np.mean(rate[-max(len(rate) // 4, 1) :]))
    return YawStep(
        v=v,
        omega=omega,
        tau=_crossing(time, rate, (1 - math.exp(-1)) * steady),
        overshoot=float(np.max(rate) / steady - 1.0),
        gain=steady / omega,
    )


def _drive(plant: DiffDrivePlant, v: float, omega: float, duration: float):
    """Poses (R, 3) of constant input (v, omega) from rest at the origin, and the failure."""
    n = int(round(duration / plant.control_period))
    poses = [plant.reset(np.zeros(3), trial=1).pose]
    u = np.array([v, omega])
    for _ in range(n):
        res = plant.step(u)
        if res.failed is not None:
            return np.array(poses), res.failed
        poses.append(res.pose)
    return np.array(poses), None


def validate(params: DiffDriveParams | None = None, grid: DiffDriveGrid | None = None):
    """Every check of the module docstring on the robot of `params` (default the packaged)."""
    params = DiffDriveParams() if params is None else params
    grid = DiffDriveGrid() if grid is None else grid
    plant = DiffDrivePlant(params)
    share = driven_share(plant)
    spins = tuple(run_spin(plant, w, grid) for w in grid.spin_rates)
    circles = []
    for mu in grid.frictions:
        on = DiffDrivePlant(dataclasses.replace(params, friction=mu, friction_per_trial=None))
        for v in grid.speeds:
            for w in grid.yaw_rates:
                circles.append(run_circle(on, v, w, grid, share))
    yaw = tuple(run_yaw_step(params, v, w, grid) for v, w in YAW_STEPS)
    return DiffDriveValidation(spins, tuple(circles), run_speed_step(params, grid), share, yaw)


def report_lines(result: DiffDriveValidation) -> list[str]:
    """The validation as a terminal table."""
    out = [f"diffdrive: {100 * result.driven_share:.1f} % of the weight on the driven wheels"]
    out.append("turning in place: omega -> yaw rate (rad/s), axle drift (mm)")
    for s in result.spins:
        out.append(f"  {s.omega:4.1f} -> {s.yaw_rate:7.4f}   {1000 * s.drift:6.2f}")
    out.append("circles:   mu     v  omega  v/omega  radius  err %  yaw ratio  grip use")
    for c in result.circles:
        tag = c.failed or (
            "wheel limit" if c.saturated else ("beyond slip limit" if c.grip_use >= 1 else "")
        )
        out.append(
            f"         {c.mu:4.2f}  {c.v:4.2f}  {c.omega:5.2f}  {c.radius_kinematic:7.4f}  "
            f"{c.radius:6.4f}  {100 * c.radius_error:+6.3f}  {c.yaw_rate_ratio:9.4f}  "
            f"{c.grip_use:8.3f}  {tag}"
        )
    st = result.step
    out.append(
        f"speed step {st.v_cmd} m/s from rest: 63 % at {st.tau:.3f} s, 10-90 % rise "
        f"{st.rise_time:.3f} s, overshoot {100 * st.overshoot:.1f} %, "
        f"steady {st.steady_speed:.4f} m/s"
    )
    for y in result.yaw_steps:
        out.append(
            f"yaw-rate step to {y.omega} rad/s at {y.v} m/s: 63 % at {y.tau:.3f} s, "
            f"overshoot {100 * y.overshoot:.1f} %, steady {y.gain:.4f} x omega"
        )
    out.append(
        f"worst radius error below the slip limit (grip use < 1): "
        f"{100 * result.worst_radius_error():.3f} %"
    )
    out.extend(
        f"{'PASS' if ok else 'FAIL'}  {name}: {detail}" for name, ok, detail in targets(result)
    )
    return out


def targets(result: DiffDriveValidation) -> list[tuple[str, bool, str]]:
    """(name, met, detail) of the targets: turning in place at omega within 1 %; the
    radius within 1 % of v / omega on every circle at up to half the slip limit (the
    contacts' creep grows towards it); beyond the limit the robot slides at mu g s."""
    out = []
    worst = max(result.spins, key=lambda s: abs(s.yaw_rate / s.omega - 1))
    out.append(
        (
            "turning in place: yaw rate within 1 % of omega",
            all(abs(s.yaw_rate / s.omega - 1) <= RADIUS_TOLERANCE for s in result.spins),
            f"worst {100 * (worst.yaw_rate / worst.omega - 1):+.2f} % at {worst.omega} rad/s",
        )
    )
    low = [c for c in result.below_limit() if c.grip_use <= 0.5]
    if low:
        c = max(low, key=lambda c: abs(c.radius_error))
        out.append(
            (
                "radius within 1 % of v / omega up to half the slip limit",
                all(abs(c.radius_error) <= RADIUS_TOLERANCE for c in low),
                f"{len(low)} circles, worst {100 * c.radius_error:+.3f} % "
                f"(mu = {c.mu}, v = {c.v}, omega = {c.omega})",
            )
        )
    share = result.driven_share
    over = [c for c in result.circles if c.failed is None and c.grip_use > 1]
    if over:
        accel = [c.radius * c.yaw_rate**2 / (c.mu * G * share) for c in over]
        out.append(
            (
                "beyond the slip limit it slides at mu g s",
                max(accel) <= 1.02,
                f"{len(over)} circles, centripetal acceleration at most {max(accel):.3f} x mu g s",
            )
        )
    return out


def report(model: str | None = None) -> tuple[list[str], dict, bool]:
    """validate-model's check of this robot (sim.robots.Robot.validation): the terminal
    report, a JSON-ready dict and whether every target is met; model: an MJCF file
    (default the packaged diffdrive.xml)."""
    result = validate(DiffDriveParams(model=model))
    checks = targets(result)
    doc = {
        "driven_share": result.driven_share,
        "spins": [dataclasses.asdict(s) for s in result.spins],
        "circles": [
            {
                **dataclasses.asdict(c),
                "radius_kinematic": c.radius_kinematic,
                "radius_error_pct": 100 * c.radius_error,
                "yaw_rate_ratio": c.yaw_rate_ratio,
            }
            for c in result.circles
        ],
        "speed_step": {
            k: getattr(result.step, k)
            for k in ("v_cmd", "tau", "rise_time", "overshoot", "steady_speed")
        },
        "yaw_steps": [dataclasses.asdict(y) for y in result.yaw_steps],
        "targets": [{"name": n, "passed": ok, "detail": d} for n, ok, d in checks],
    }
    return report_lines(result), _finite(doc), all(ok for _, ok, _ in checks)


def _finite(x: object) -> object:
    """x with non-finite floats as None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.bool_):
        return bool(x)
    return x
