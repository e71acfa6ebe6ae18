"""The MuJoCo JetRacer checked against the kinematic bicycle (eq. 23-24).

Steady-state circles with constant inputs u = [v, v tan(delta) / L] over a grid of speed,
steering angle and floor friction: the rear axle's turning radius against L / tan(delta),
the yaw rate against v tan(delta) / L and the sideslip at the CoG against the kinematic
atan(l_r tan(delta) / L). Plus a straight-line speed step (rise time, steady speed).
Everything is driven through MujocoPlant.step, so the limits, the Ackermann split and
the actuators are the ones the ILC experiments see. And the car's lags (`run_lags`), the
numbers the lag model of ilc/lag.py has, measured on the configured car (plant.car) beside
what its parameters predict: the speed lag of the straight-line step and the steering lag
of a small step of the servos while rolling.

With a tyre model (sim/robots/jetracer/tyre.py, `validate-model --tyre`): steady circles of the
tyre-model
car against the linear single-track model with the same parameters (mass, CoG, per-axle
cornering stiffness; Rajamani 2012, ch. 3) plus the yaw damping of the rear DC motors, in
the linear range and beyond it (saturation).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ilc.errors import JetracerError
from sim.robots.jetracer.plant import MujocoPlant
from sim.robots.jetracer.tyre import TyreParams, single_track_steady_state, understeer_gradient
from sim.robots.params import PlantParams
from sim.robots.vehicle import G, VehicleParams, ackermann_angles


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
    cog_speed: float = math.nan  # m/s, |yaw rate| x the CoG's mean distance from the centre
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
class LagResult:
    """The configured car's lags (ilc.lag's model parameters), measured and predicted.

    tau_v: s, time to 63 percent of the steady speed of a step from rest (first-order lag);
    tau_v_predicted: (M r^2 + sum I) / (2 kv), the drive's time constant with M the car's
    mass and sum I the wheels' and rotors' spin inertia (sim/models/jetracer.xml, the rear
    drive comment); speed_gain: steady speed over the command (the drive converts with the
    model file's radius: r / r_file); tau_delta: s, time to 63 percent of a 0.02 rad step
    of the wheel angles at 0.5 m/s; tau_delta_predicted: damping / kp (the knuckle
    comment); trim: rad, the wheels' mean steady angle on a straight command."""

    tau_v: float
    tau_v_predicted: float
    speed_gain: float
    tau_delta: float
    tau_delta_predicted: float
    trim: float
    car: dict[str, float]

    def to_json(self) -> dict[str, object]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TargetCheck:
    """One acceptance target of issue #4 and whether the model meets it."""

    name: str
    passed: bool
    detail: str


@dataclass(frozen=True)
class TyreGrid:
    """The tyre-model circles of validate-model --tyre (about 30 s on one core).

    Tolerances (docs/tyre_model.md): the single-track model's steer angle is the mean of
    the two Ackermann wheel angles (eq. 21); what it leaves out is second order in the
    angles: the front forces' projection cos(delta) (0.5 percent of the front force at 0.1
    rad, 4 percent at 0.3), the hubs' yaw-rate velocity t r / 2 against v, tan vs angle of
    the sideslip; load transfer does not enter (linear tyres of constant C_alpha) and the
    numerics (one-step Fz lag, implicit tyre force, circle fit) are below 0.3 percent.
    Hence 2 percent of the yaw rate, and for beta, which crosses zero near 2 m/s, 2 percent
    of the kinematic sideslip scale l_r tan(delta) / L.
    """

    speeds: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5)  # m/s
    deltas: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3)  # rad, bicycle angle
    frictions: tuple[float, ...] = (1.0, 0.5)  # 1, floor mu
    linear_limit: float = 0.3  # 1, a_y / (mu g) up to which the linear model must hold
    yaw_rate_tol: float = 0.02  # 1, relative to the single-track yaw rate (see docstring)
    sideslip_tol: float = 0.02  # 1, relative to l_r |delta| / L (see docstring)

    def __post_init__(self) -> None:
        for name in ("speeds", "deltas", "frictions"):
            values = getattr(self, name)
            if not values or not all(x > 0 for x in values):
                raise JetracerError(
                    f"tyre validation {name} must be a non-empty list of values > 0"
                )


@dataclass(frozen=True)
class SingleTrack:
    """The linear single-track model with the MuJoCo car's parameters (read from the plant).

    Beyond the textbook it carries the rear DC motors' yaw damping: both motors get one
    speed command and push k (w_cmd - w) (k = kv + bearing damping), so in a turn at yaw
    rate r the outer wheel brakes and the inner one drives, a yaw moment -c_d r with
    c_d = k t^2 / (2 (r_w^2 + k v / C_kappa)) per axle (the wheel speed difference t r / r_w
    less the slip difference; t: track, r_w: wheel radius). Free front wheels: k = bearing
    damping only.
    """

    mass: float  # kg, whole car
    l_f: float  # m, CoG to front axle
    l_r: float  # m, CoG to rear axle
    c_front: float  # N/rad, per axle (2 tyres)
    c_rear: float  # N/rad, per axle (2 tyres)
    c_kappa: float  # N, longitudinal stiffness per tyre
    k_rear: float  # N m s/rad, rear wheel drive damping (motor kv + bearing)
    k_front: float  # N m s/rad, front wheel bearing damping
    track: float  # m
    wheel_radius: float  # m

    @classmethod
    def of(cls, plant: MujocoPlant, tyre: TyreParams) -> SingleTrack:
        m = plant.model
        kv = -float(m.actuator_biasprm[m.actuator("motor_rl").id, 2])  # velocity actuator
        return cls(
            mass=float(m.body_subtreemass[m.body("chassis").id]),
            l_f=plant.wheelbase - plant.cog_distance,
            l_r=plant.cog_distance,
            c_front=2.0 * tyre.cornering_stiffness_front,
            c_rear=2.0 * tyre.cornering_stiffness_rear,
            c_kappa=tyre.longitudinal_stiffness,
            k_rear=kv + float(m.dof_damping[m.joint("spin_rl").dofadr[0]]),
            k_front=float(m.dof_damping[m.joint("spin_fl").dofadr[0]]),
            track=plant.track,
            wheel_radius=plant.wheel_radius,
        )

    @property
    def understeer_gradient(self) -> float:
        """s^2/m, K_us = m (l_r / C_f - l_f / C_r) / L."""
        return understeer_gradient(self.mass, self.l_f, self.l_r, self.c_front, self.c_rear)

    def yaw_damping(self, v: float) -> float:
        """N m s/rad, c_d of the drive at speed v (class docstring)."""
        r2, t2 = self.wheel_radius**2, self.track**2
        return sum(
            k * t2 / (2.0 * (r2 + k * v / self.c_kappa)) for k in (self.k_rear, self.k_front)
        )

    def steady_state(self, v: float, delta: float, drive: bool = True) -> tuple[float, float]:
        """Yaw rate (rad/s) and CoG sideslip (rad) at CoG speed v and front axle steer angle
        delta (rad); drive=False: the textbook model without the drive's yaw damping."""
        c_d = self.yaw_damping(v) if drive else 0.0
        return single_track_steady_state(
            v, delta, self.mass, self.l_f, self.l_r, self.c_front, self.c_rear, c_d
        )

    def axle_steer(self, delta: float) -> float:
        """rad, the front axle's steer angle for bicycle angle delta: the mean of the two
        Ackermann wheel angles (eq. 21), about tan(delta)."""
        left, right = ackermann_angles(delta, self.l_f + self.l_r, self.track)
        return 0.5 * (float(left) + float(right))

    def to_json(self) -> dict[str, object]:
        return {
            **dataclasses.asdict(self),
            "understeer_gradient": self.understeer_gradient,
            "yaw_damping_at_1mps": self.yaw_damping(1.0),
        }


@dataclass(frozen=True)
class TyreCircleResult:
    """One steady circle of the tyre-model car and the single-track model at its speed."""

    circle: CircleResult
    yaw_rate_single_track: float  # rad/s, with the drive's yaw damping
    sideslip_single_track_deg: float  # deg
    yaw_rate_textbook: float  # rad/s, the textbook single-track (no drive term)
    sideslip_textbook_deg: float  # deg
    grip_use: float  # 1, largest |F| / (mu Fz) over the four tyres at the end of the run
    delta_axle: float  # rad, the single-track's steer angle (mean Ackermann wheel angle)

    @property
    def lateral_accel(self) -> float:
        """m/s^2, CoG speed x yaw rate (steady circle)."""
        return self.circle.cog_speed * abs(self.circle.yaw_rate)

    @property
    def lateral_accel_mu_g(self) -> float:
        return self.lateral_accel / (self.circle.mu * G)

    @property
    def steady(self) -> bool:
        """A circle (rms off the fit under 1 mm per m of radius), not a spin-out."""
        c = self.circle
        return c.failed is None and c.fit_rms < 1e-3 * c.radius

    @property
    def yaw_rate_error(self) -> float:
        """1, yaw rate / single-track yaw rate - 1."""
        return self.circle.yaw_rate / self.yaw_rate_single_track - 1.0

    @property
    def sideslip_error(self) -> float:
        """1, (beta - beta_single_track) / (l_r tan(delta) / L), the kinematic tan(beta)."""
        c = self.circle
        scale = math.tan(math.radians(c.sideslip_kinematic_deg))
        return math.radians(c.sideslip_deg - self.sideslip_single_track_deg) / scale

    def to_json(self) -> dict[str, object]:
        c = self.circle
        return {
            "v": c.v,
            "delta": c.delta,
            "mu": c.mu,
            "speed": c.cog_speed,
            "delta_axle": self.delta_axle,
            "yaw_rate": c.yaw_rate,
            "yaw_rate_single_track": self.yaw_rate_single_track,
            "yaw_rate_textbook": self.yaw_rate_textbook,
            "yaw_rate_error_pct": 100.0 * self.yaw_rate_error,
            "sideslip_deg": c.sideslip_deg,
            "sideslip_single_track_deg": self.sideslip_single_track_deg,
            "sideslip_textbook_deg": self.sideslip_textbook_deg,
            "sideslip_kinematic_deg": c.sideslip_kinematic_deg,
            "sideslip_error_pct": 100.0 * self.sideslip_error,
            "lateral_accel": self.lateral_accel,
            "lateral_accel_mu_g": self.lateral_accel_mu_g,
            "grip_use": self.grip_use,
            "steady": self.steady,
            "failed": c.failed,
        }


@dataclass(frozen=True)
class ValidationResult:
    circles: tuple[CircleResult, ...]
    speed_step: SpeedStepResult
    targets: tuple[TargetCheck, ...]
    tyre_circles: tuple[TyreCircleResult, ...] = ()  # only with a tyre model
    single_track: SingleTrack | None = None  # only with a tyre model
    tyre: TyreParams | None = None  # the tyre model of tyre_circles
    lags: LagResult | None = None  # the car's lags (run_lags)

    def to_json(self) -> dict[str, object]:
        """JSON-ready dict; non-finite numbers (failed runs) become None (null). With a tyre
        model also "tyre_understeer" (one entry per circle) and "tyre_single_track"."""
        doc: dict[str, object] = {
            "circles": [c.to_json() for c in self.circles],
            "speed_step": self.speed_step.to_json(),
            "targets": [dataclasses.asdict(t) for t in self.targets],
        }
        if self.lags is not None:
            doc["lags"] = self.lags.to_json()
        if self.tyre is not None and self.single_track is not None:
            doc["tyre_model"] = dataclasses.asdict(self.tyre)
            doc["tyre_single_track"] = self.single_track.to_json()
            doc["tyre_understeer"] = [c.to_json() for c in self.tyre_circles]
        return _finite_or_none(doc)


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
    cog_x = fit[:, 0] + lr * np.cos(fit[:, 2])
    cog_y = fit[:, 1] + lr * np.sin(fit[:, 2])
    return CircleResult(
        radius=radius,
        fit_rms=rms,
        yaw_rate=yaw_rate,
        speed=radius * abs(yaw_rate),
        cog_speed=float(np.mean(np.hypot(cog_x - cx, cog_y - cy))) * abs(yaw_rate),
        sideslip_deg=float(np.degrees(np.mean(beta[n0 : k + 1]))),
        path=fit[:, :2].copy(),
        **common,
    )


def run_speed_step(
    vehicle: VehicleParams, params: PlantParams, grid: ValidationGrid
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


STEER_STEP = 0.02  # rad, bicycle angle of the steering step (small: the servo's linear range)
STEER_SPEED = 0.5  # m/s, speed the steering step is taken at (the knuckles roll freely)


def run_lags(vehicle: VehicleParams, params: PlantParams, step: SpeedStepResult) -> LagResult:
    """The car's lags (LagResult) from the speed step `step` and a steering step taken on a
    plant stepped every physics step: 1 s straight at STEER_SPEED, then STEER_STEP."""
    plant = MujocoPlant(vehicle, dataclasses.replace(params, control_period=None))
    m = plant.model
    fine = MujocoPlant(vehicle, dataclasses.replace(params, control_period=m.opt.timestep))
    total = float(np.sum(m.body_mass))
    r = plant.wheel_radius
    spin = sum(
        float(m.dof_armature[m.joint(f"spin_{w}").dofadr[0]])
        + float(m.body_inertia[m.joint(f"spin_{w}").bodyid[0], 1])
        for w in ("fl", "fr", "rl", "rr")
    )
    car = plant.car
    tau_v_pred = (total * r * r + spin) / (2.0 * car.motor_kv)
    tau_d_pred = car.servo_damping / car.servo_kp
    tau_v = _crossing(step.time, step.speed, (1 - math.exp(-1)) * step.steady_speed)

    dt = fine.control_period
    fine.reset(np.zeros(3), trial=1)
    straight = np.array([STEER_SPEED, 0.0])
    for _ in range(round(1.0 / dt)):
        res = fine.step(straight)
    if res.failed:
        raise JetracerError(f"steering step failed: {res.failed}")
    before = 0.5 * (res.extras["delta_left"] + res.extras["delta_right"])
    turn = np.array([STEER_SPEED, STEER_SPEED * math.tan(STEER_STEP) / fine.wheelbase])
    n = round(0.3 / dt)
    angle = np.empty(n + 1)
    angle[0] = before
    for k in range(1, n + 1):
        res = fine.step(turn)
        angle[k] = 0.5 * (res.extras["delta_left"] + res.extras["delta_right"])
    final = float(angle[-1])
    rise = (angle - before) / (final - before)
    tau_d = _crossing(dt * np.arange(n + 1), rise, 1 - math.exp(-1))
    return LagResult(
        tau_v=float(tau_v),
        tau_v_predicted=float(tau_v_pred),
        speed_gain=step.steady_speed / step.v_cmd,
        tau_delta=float(tau_d),
        tau_delta_predicted=float(tau_d_pred),
        trim=float(before),
        car=dataclasses.asdict(car),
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


def run_tyre_circle(
    plant: MujocoPlant, single_track: SingleTrack, v: float, delta: float, grid: ValidationGrid
) -> TyreCircleResult:
    """One steady circle of a tyre-model plant against the single-track model at the
    measured CoG speed."""
    if plant.tyre is None:
        raise JetracerError("run_tyre_circle needs a plant with a tyre model")
    c = run_circle(plant, v, delta, grid)
    speed = c.cog_speed if math.isfinite(c.cog_speed) else v
    steer = single_track.axle_steer(delta)
    r, beta = single_track.steady_state(speed, steer)
    r0, beta0 = single_track.steady_state(speed, steer, drive=False)
    return TyreCircleResult(
        circle=c,
        yaw_rate_single_track=r,
        sideslip_single_track_deg=math.degrees(beta),
        yaw_rate_textbook=r0,
        sideslip_textbook_deg=math.degrees(beta0),
        grip_use=float(np.max(plant.tyre.grip_use)) if c.failed is None else math.nan,
        delta_axle=steer,
    )


def check_tyre_targets(
    circles: tuple[TyreCircleResult, ...], grid: TyreGrid
) -> tuple[TargetCheck, ...]:
    """Issue #6: in the linear range (a_y < linear_limit mu g) the yaw rate and sideslip
    follow the linear single-track model within the TyreGrid tolerances; beyond it no
    steady circle exceeds mu g (the tyre force saturates at mu Fz)."""
    out = []
    linear = [c for c in circles if c.steady and c.lateral_accel_mu_g < grid.linear_limit]
    bad = [c for c in circles if c.circle.failed is not None]
    if linear:
        worst_r = max(linear, key=lambda c: abs(c.yaw_rate_error))
        worst_b = max(linear, key=lambda c: abs(c.sideslip_error))
        out.append(
            TargetCheck(
                f"tyre model: yaw rate within {100 * grid.yaw_rate_tol:g} % of the linear "
                f"single-track below {grid.linear_limit:g} mu g",
                not bad and abs(worst_r.yaw_rate_error) <= grid.yaw_rate_tol,
                f"{len(linear)} circles, worst {100 * worst_r.yaw_rate_error:+.2f} % "
                f"(v = {worst_r.circle.v}, delta = {worst_r.circle.delta}, "
                f"mu = {worst_r.circle.mu})" + (f"; {len(bad)} runs failed" if bad else ""),
            )
        )
        out.append(
            TargetCheck(
                f"tyre model: sideslip within {100 * grid.sideslip_tol:g} % of l_r tan(delta) / L "
                f"of the single-track below {grid.linear_limit:g} mu g",
                not bad and abs(worst_b.sideslip_error) <= grid.sideslip_tol,
                f"worst {100 * worst_b.sideslip_error:+.2f} % (v = {worst_b.circle.v}, "
                f"delta = {worst_b.circle.delta}, mu = {worst_b.circle.mu}: beta "
                f"{worst_b.circle.sideslip_deg:.3f} vs "
                f"{worst_b.sideslip_single_track_deg:.3f} deg)",
            )
        )
    steady = [c for c in circles if c.steady]
    if steady:
        # 2 percent over mu g: the implicit tyre force adds dF/du x (velocity change of a step)
        top = max(steady, key=lambda c: c.lateral_accel_mu_g)
        out.append(
            TargetCheck(
                "tyre model: steady lateral acceleration at most mu g",
                top.lateral_accel_mu_g <= 1.02,
                f"largest {top.lateral_accel_mu_g:.3f} mu g (v = {top.circle.v}, delta = "
                f"{top.circle.delta}, mu = {top.circle.mu}), tyre use {top.grip_use:.3f}",
            )
        )
        over = [c for c in steady if c.circle.grip_use > 1.0]  # kinematic demand above mu g
        if over:
            # saturated: the most used tyre near mu Fz and the yaw rate well below linear
            hard = max(over, key=lambda c: c.circle.grip_use)
            out.append(
                TargetCheck(
                    "tyre model: saturates beyond the linear range",
                    hard.grip_use >= 0.85 and hard.yaw_rate_error <= -0.2,
                    f"demand {hard.circle.grip_use:.2f} mu g (v = {hard.circle.v}, delta = "
                    f"{hard.circle.delta}, mu = {hard.circle.mu}): tyre use "
                    f"{hard.grip_use:.3f} of mu Fz, yaw rate {100 * hard.yaw_rate_error:+.1f} % "
                    f"vs linear, a_y {hard.lateral_accel_mu_g:.3f} mu g",
                )
            )
    return tuple(out)


def validate_tyre(
    vehicle: VehicleParams,
    params: PlantParams,
    tyre: TyreParams,
    grid: TyreGrid | None = None,
    timing: ValidationGrid | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[tuple[TyreCircleResult, ...], SingleTrack, tuple[TargetCheck, ...]]:
    """The tyre circles over speed x delta x mu (one plant per mu) and their targets;
    `progress(what)` after each circle."""
    if not tyre.enabled:
        raise JetracerError("the tyre validation needs a tyre model, e.g. model = 'dugoff'")
    grid = grid or TyreGrid()
    timing = timing or ValidationGrid()
    params = dataclasses.replace(params, patches=(), friction_per_trial=None)
    out = []
    single_track = None
    for mu in grid.frictions:
        plant = MujocoPlant(vehicle, dataclasses.replace(params, friction=mu), tyre)
        single_track = SingleTrack.of(plant, tyre)
        for v in grid.speeds:
            for delta in grid.deltas:
                if delta > vehicle.delta_max:
                    raise JetracerError(
                        f"tyre validation delta {delta} rad exceeds vehicle delta_max "
                        f"{vehicle.delta_max:.3f} rad"
                    )
                out.append(run_tyre_circle(plant, single_track, v, delta, timing))
                if progress is not None:
                    progress(f"tyre circle v {v:g} m/s, delta {delta:g} rad, mu {mu:g}")
    circles = tuple(out)
    assert single_track is not None  # frictions is non-empty
    return circles, single_track, check_tyre_targets(circles, grid)


def validation_steps(
    grid: ValidationGrid | None = None,
    tyre: TyreParams | None = None,
    tyre_grid: TyreGrid | None = None,
) -> int:
    """How many times validate_model calls `progress`: circles, the speed step, the lags,
    and the tyre circles when a tyre model is given."""
    grid = grid or ValidationGrid()
    n = len(grid.frictions) * len(grid.speeds) * len(grid.deltas) + 2
    if tyre is not None:
        tg = tyre_grid or TyreGrid()
        n += len(tg.frictions) * len(tg.speeds) * len(tg.deltas)
    return n


def validate_model(
    vehicle: VehicleParams | None = None,
    params: PlantParams | None = None,
    grid: ValidationGrid | None = None,
    tyre: TyreParams | None = None,
    tyre_grid: TyreGrid | None = None,
    progress: Callable[[str], None] | None = None,
) -> ValidationResult:
    """Run the circle grid, the speed step and the lags; one plant per friction value. With `tyre`
    (a tyre model) also the tyre circles against the single-track model. `progress(what)`
    is called after each circle and the step (validation_steps counts them)."""
    vehicle = vehicle or VehicleParams()
    params = params or PlantParams(kind="mujoco")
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
                if progress is not None:
                    progress(f"circle v {v:g} m/s, delta {delta:g} rad, mu {mu:g}")
    circles_t = tuple(circles)
    step = run_speed_step(vehicle, params, grid)
    if progress is not None:
        progress("speed step")
    lags = run_lags(vehicle, params, step)
    if progress is not None:
        progress("lags")
    targets = check_targets(circles_t)
    if tyre is None:
        return ValidationResult(circles_t, step, targets, lags=lags)
    tyre_circles, single_track, tyre_targets = validate_tyre(
        vehicle, params, tyre, tyre_grid, grid, progress
    )
    return ValidationResult(
        circles_t, step, targets + tyre_targets, tyre_circles, single_track, tyre, lags
    )
