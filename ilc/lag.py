"""The car's actuator lags as a model: the kinematic bicycle behind a speed lag with delay,
a steering lag and a yaw gain (docs/learning_at_speed.md).

State x = [x, y, theta, v, delta] (m, m, rad, m/s, rad): the rear-axle pose, the speed
and the bicycle steering angle the car has. Command u = [v_cmd, delta_cmd] (m/s, rad): what
the controller sends, held over each control period (zero-order hold, as on the robot).

    xdot     = v cos(theta)
    ydot     = v sin(theta)
    thetadot = g v tan(delta) / L                    (eq. 24 scaled by the yaw gain g)
    vdot     = (D(v_cmd(t - d)) - v) / tau_v         (first-order speed with delay d)
    deltadot = (delta_cmd(t) + b - delta) / tau_delta  (first-order steering servo, trim b)

    D(c)     = k sign(c) max(|c| - c0, 0)            (the drive: speed gain k, dead band c0)

With tau_v = tau_delta = d = 0, g = 1, b = 0, k = 1 and c0 = 0 it is the kinematic bicycle,
i.e. the paper's unicycle (eq. 23) with omega = v tan(delta) / L. The steering trim b and
the drive D are what a real car adds (a servo horn a spline off, a motor and tyre that give
k times the commanded speed, an ESC that does not move the car below c0); at their defaults
every function here computes exactly what it computed before they existed.

The pure delay d of the speed channel is handled exactly under zero-order hold: with d = n
dt + d' (0 <= d' < dt) the speed lag sees the command of period j - n - 1 for the first d'
of period j and that of period j - n for the rest, so the discrete step (`step`, `simulate`)
needs the last n + 1 speed commands (a shift by whole periods plus one split period; nothing
is rounded). The continuous linearisation (`linearize`) replaces the delay by a first-order
Pade state instead, the form an LMI design needs.

The model is what the car does to a command that the kinematic model does not: on the
MuJoCo JetRacer the speed lag is ~0.2 s (motor and wheel inertia), the steering lag ~10-25 ms
(servo), and the yaw gain ~0.97-0.98 (slip); `ilc.identify` fits the four numbers from one
trial.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ilc.errors import JetracerError
from ilc.lifted import LTVModel

N_LAG_STATES = 5  # [x, y, theta, v, delta]
N_COMMANDS = 2  # [v_cmd, delta_cmd]
# RK4 substeps per constant-command segment for the pose: at the car's fastest turn (yaw
# rate ~2 rad/s, 60 ms period) the heading changes 0.12 rad per period, and RK4's error per
# substep ~(0.12 / 4)^5 / 120 ~ 2e-10 rad is far below any measurement.
_SUBSTEPS = 4


@dataclass(frozen=True)
class LagModel:
    """Parameters of the lag model (module docstring); the defaults are the kinematic
    bicycle (no lag), the paper's model."""

    tau_v: float = 0.0  # s, speed time constant (0: the speed follows its command at once)
    delay_v: float = 0.0  # s, pure delay of the speed command (motor driver, wheel spin-up)
    tau_delta: float = 0.0  # s, steering time constant (0: the servo is instant)
    yaw_gain: float = 1.0  # 1, yaw rate over the kinematic v tan(delta)/L (slip: < 1)
    wheelbase: float = 0.15  # m, L; the paper, Sec. 3
    steering_offset: float = 0.0  # rad, b: the steering angle the car holds on delta_cmd = 0
    speed_gain: float = 1.0  # 1, k: steady speed over the commanded speed above the dead band
    dead_band: float = 0.0  # m/s, c0: commands |v_cmd| <= c0 do not drive the car

    def __post_init__(self) -> None:
        for name in ("tau_v", "delay_v", "tau_delta"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise JetracerError(f"lag model {name} must be a finite number >= 0 s, got {value}")
        if not (math.isfinite(self.yaw_gain) and self.yaw_gain > 0):
            raise JetracerError(f"lag model yaw_gain must be > 0, got {self.yaw_gain}")
        if not (math.isfinite(self.wheelbase) and self.wheelbase > 0):
            raise JetracerError(f"lag model wheelbase must be > 0 m, got {self.wheelbase}")
        if not (math.isfinite(self.steering_offset) and abs(self.steering_offset) < math.pi / 2):
            raise JetracerError(
                f"lag model steering_offset must be a finite angle below pi/2 rad, got "
                f"{self.steering_offset}"
            )
        if not (math.isfinite(self.speed_gain) and self.speed_gain > 0):
            raise JetracerError(f"lag model speed_gain must be > 0, got {self.speed_gain}")
        if not (math.isfinite(self.dead_band) and self.dead_band >= 0):
            raise JetracerError(f"lag model dead_band must be >= 0 m/s, got {self.dead_band}")

    @property
    def is_kinematic(self) -> bool:
        """True when the model is the plain kinematic bicycle (no lag, no slip)."""
        return (
            self.tau_v == 0
            and self.delay_v == 0
            and self.tau_delta == 0
            and self.yaw_gain == 1
            and not self.has_offsets
        )

    @property
    def has_offsets(self) -> bool:
        """Whether the trim or the drive (gain, dead band) differ from the identity."""
        return self.steering_offset != 0 or self.speed_gain != 1 or self.dead_band != 0

    def drive(self, v_cmd):
        """D(v_cmd) of the module docstring: the speed the drive settles to (the input
        itself, unchanged, at gain 1 and no dead band)."""
        if self.speed_gain == 1 and self.dead_band == 0:
            return v_cmd
        v = np.asarray(v_cmd, float)
        return self.speed_gain * np.sign(v) * np.maximum(np.abs(v) - self.dead_band, 0.0)

    def drive_inverse(self, v):
        """The command c with D(c) = v (0 for v = 0: the dead band's edge is not needed)."""
        if self.speed_gain == 1 and self.dead_band == 0:
            return v
        v = np.asarray(v, float)
        return np.sign(v) * (np.abs(v) / self.speed_gain + np.where(v != 0, self.dead_band, 0.0))

    def steer(self, delta_cmd):
        """The angle the servo steers to for delta_cmd: delta_cmd + b (unchanged at b = 0)."""
        if self.steering_offset == 0:
            return delta_cmd
        return np.asarray(delta_cmd, float) + self.steering_offset

    def delay_split(self, dt: float) -> tuple[int, float]:
        """(n, d') with delay_v = n dt + d', 0 <= d' < dt (d' snapped to 0 within 1e-9 dt)."""
        n = int(math.floor(self.delay_v / dt + 1e-9))
        frac = self.delay_v - n * dt
        return n, (0.0 if frac < 1e-9 * dt else frac)

    def history_length(self, dt: float) -> int:
        """How many past speed commands the discrete step needs: n + 1 if d' > 0, else n."""
        n, frac = self.delay_split(dt)
        return n + (1 if frac > 0 else 0)


def lag_rhs(t: float, x: np.ndarray, u: np.ndarray, params: LagModel) -> np.ndarray:
    """xdot of the module docstring for the state x (5,) and the command u (2,) as the car
    receives it: u[0] is the speed command already delayed, v_cmd(t - delay_v) (the caller
    shifts it; `simulate` does so exactly). A zero time constant makes that channel
    algebraic: its state then follows the command (v = v_cmd) and its derivative is 0."""
    del t
    x = np.asarray(x, float)
    u = np.asarray(u, float)
    p = params
    cv, cd = (float(p.drive(u[0])), float(p.steer(u[1]))) if p.has_offsets else (u[0], u[1])
    v = cv if p.tau_v == 0 else x[3]
    delta = cd if p.tau_delta == 0 else x[4]
    vdot = 0.0 if p.tau_v == 0 else (cv - x[3]) / p.tau_v
    ddot = 0.0 if p.tau_delta == 0 else (cd - x[4]) / p.tau_delta
    return np.array(
        [
            v * math.cos(x[2]),
            v * math.sin(x[2]),
            p.yaw_gain * v * math.tan(delta) / p.wheelbase,
            vdot,
            ddot,
        ]
    )


def _segment(x: np.ndarray, cv: np.ndarray, cd: np.ndarray, h: float, p: LagModel) -> np.ndarray:
    """Advance states x (..., 5) by h s with constant commands cv, cd (...,): the lags
    exactly (exponential response), the pose by RK4 on the lags' closed-form v(s), delta(s).
    The commands go through the drive and the trim first (LagModel.drive, steer)."""
    v0, d0 = x[..., 3], x[..., 4]
    if h <= 0:
        return x.copy()
    if p.has_offsets:
        cv, cd = p.drive(cv), p.steer(cd)

    def lagged(s: float) -> tuple[np.ndarray, np.ndarray]:
        av = 0.0 if p.tau_v == 0 else math.exp(-s / p.tau_v)
        ad = 0.0 if p.tau_delta == 0 else math.exp(-s / p.tau_delta)
        return cv + (v0 - cv) * av, cd + (d0 - cd) * ad

    k = p.yaw_gain / p.wheelbase

    def pose_rate(th: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v, d = lagged(s)
        return v * np.cos(th), v * np.sin(th), k * v * np.tan(d)

    px, py, th = x[..., 0].copy(), x[..., 1].copy(), x[..., 2].copy()
    hs = h / _SUBSTEPS
    for i in range(_SUBSTEPS):  # a zero time constant's channel is at its command from s = 0
        s0 = i * hs
        k1 = pose_rate(th, s0)
        k2 = pose_rate(th + 0.5 * hs * k1[2], s0 + 0.5 * hs)
        k3 = pose_rate(th + 0.5 * hs * k2[2], s0 + 0.5 * hs)
        k4 = pose_rate(th + hs * k3[2], s0 + hs)
        px = px + hs / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        py = py + hs / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        th = th + hs / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    v1, d1 = lagged(h)
    return np.stack([px, py, th, np.broadcast_to(v1, px.shape), np.broadcast_to(d1, px.shape)], -1)


def step(
    params: LagModel,
    x: np.ndarray,
    v_old: np.ndarray,
    v_new: np.ndarray,
    delta_cmd: np.ndarray,
    dt: float,
) -> np.ndarray:
    """One control period of the discrete model for states x (..., 5): the speed lag sees
    v_old (the command of period j - n - 1) for the first d' s and v_new (period j - n) for
    the rest (`LagModel.delay_split`), the steering its command delta_cmd throughout."""
    _, frac = params.delay_split(dt)
    x = np.asarray(x, float)
    if frac > 0:
        x = _segment(x, np.asarray(v_old, float), np.asarray(delta_cmd, float), frac, params)
    return _segment(x, np.asarray(v_new, float), np.asarray(delta_cmd, float), dt - frac, params)


def simulate(
    params: LagModel,
    commands: np.ndarray,
    dt: float,
    x0: np.ndarray,
    v_before: float | None = None,
) -> np.ndarray:
    """States (N + 1, 5) at t_0..t_N for commands (N, 2) [v_cmd, delta_cmd] held over each
    period from x0 (5,). v_before: the speed command sent before t = 0 (default x0's speed:
    at rest 0, rolling its steady speed), what the delay still delivers early in the trial."""
    u = np.asarray(commands, float)
    if u.ndim != 2 or u.shape[1] != N_COMMANDS:
        raise ValueError(f"commands must be (N, 2) [v_cmd, delta_cmd], got {u.shape}")
    x = np.asarray(x0, float).reshape(N_LAG_STATES)
    n, _ = params.delay_split(dt)
    vb = float(x[3] if v_before is None else v_before)
    vcmd = np.concatenate([np.full(n + 1, vb), u[:, 0]])  # vcmd[j + n + 1] = command of j
    out = np.empty((len(u) + 1, N_LAG_STATES))
    out[0] = x
    for j in range(len(u)):  # causality: one period after the other
        x = step(params, x, vcmd[j], vcmd[j + 1], u[j, 1], dt)
        out[j + 1] = x
    return out


def discrete_model(
    params: LagModel,
    states: np.ndarray,
    commands: np.ndarray,
    dt: float,
    v_before: float | None = None,
    eps: float = 1e-6,
) -> LTVModel:
    """The discrete LTV deviation model of `simulate` along states (N, 5) and commands
    (N, 2), for the lifted laws (ilc.lifted): the Jacobian of the exact step, by central
    differences (eps: relative step; the step is smooth, so the error is ~eps^2).

    Deviation state z = [dx, dy, dtheta, dv, ddelta, dc_1..dc_h] with dc_i the speed
    command i periods back (h = `LagModel.history_length`: the delay line), input
    [dv_cmd, ddelta_cmd], output C = [x, y, theta] rows. Step j maps z_j to z_{j+1}.
    """
    xs = np.asarray(states, float)
    u = np.asarray(commands, float)
    N = len(u)
    if xs.shape != (N, N_LAG_STATES):
        raise ValueError(f"states must be (N, 5) with commands (N, 2), got {xs.shape}, {u.shape}")
    n, frac = params.delay_split(dt)
    hist = params.history_length(dt)
    vb = float(xs[0, 3] if v_before is None else v_before)
    vcmd = np.concatenate([np.full(n + 1, vb), u[:, 0]])
    # operating point of every step: state, v_old, v_new, delta_cmd
    v_old, v_new = vcmd[:N], vcmd[1 : N + 1]
    # v_new is the current command when n = 0, else the one n periods back
    nz = N_LAG_STATES + hist
    nvar = N_LAG_STATES + 3  # perturbed: 5 states, v_old, v_new, delta_cmd
    base = np.concatenate([xs, v_old[:, None], v_new[:, None], u[:, 1:2]], axis=1)  # (N, 8)
    scale = eps * np.maximum(1.0, np.abs(base))
    pert = np.repeat(base[:, None, :], 2 * nvar, axis=1)  # (N, 2 nvar, 8)
    idx = np.arange(nvar)
    pert[:, 2 * idx, idx] += scale
    pert[:, 2 * idx + 1, idx] -= scale
    out = step(params, pert[..., :5], pert[..., 5], pert[..., 6], pert[..., 7], dt)
    J = (out[:, 0::2, :] - out[:, 1::2, :]) / (2.0 * scale[:, :, None])  # (N, nvar, 5)
    J = J.transpose(0, 2, 1)  # (N, 5 out, nvar in)
    A = np.zeros((N, nz, nz))
    B = np.zeros((N, nz, N_COMMANDS))
    A[:, :5, :5] = J[:, :, :5]
    B[:, :5, 1] = J[:, :, 7]  # delta_cmd acts at once
    # speed commands: with delay line c_1 = command 1 back, ..., c_h = h back
    # v_new is command n back (n = 0: the current input), v_old is n + 1 back
    if n == 0:
        B[:, :5, 0] += J[:, :, 6]
    else:
        A[:, :5, 5 + n - 1] += J[:, :, 6]
    if frac > 0:
        A[:, :5, 5 + n] += J[:, :, 5]  # n + 1 back = c_{n+1}
    if hist:  # the delay line shifts: c_1 <- current command, c_i <- c_{i-1}
        B[:, 5, 0] = 1.0
        for i in range(1, hist):
            A[:, 5 + i, 5 + i - 1] = 1.0
    C = np.zeros((3, nz))
    C[:, :3] = np.eye(3)
    return LTVModel(A, B, C)


@dataclass(frozen=True)
class LinearLag:
    """Continuous linearisation of the lag model along a trajectory: zdot = A(t) z + B(t) w,
    pose deviation = C z. A (S, n, n), B (S, n, 2), C (3, n); `states` names z's entries."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    states: tuple[str, ...]


def linearize(params: LagModel, states: np.ndarray, commands: np.ndarray) -> LinearLag:
    """A(t), B(t) of the module docstring's dynamics at states (S, 5) and commands (S, 2).

    A channel with a zero time constant is not a state: its command drives the pose
    directly (so the kinematic LagModel gives the bicycle [x, y, theta]). The speed delay,
    if any, is a first-order Pade state p: pdot = (2/d)(v_cmd - p), and the delayed command
    is 2 p - v_cmd, whose transfer function (1 - s d/2)/(1 + s d/2) matches e^{-s d} to
    second order in s d.
    """
    p = params
    xs = np.asarray(states, float)
    u = np.asarray(commands, float)
    S = len(xs)
    th, v, dl = xs[:, 2], xs[:, 3], xs[:, 4]
    if p.tau_v == 0:
        v = p.drive(u[:, 0])
    if p.tau_delta == 0:
        dl = p.steer(u[:, 1])
    # dD/dv_cmd (S,): the speed gain outside the dead band, 0 inside (1: the identity drive)
    kd = p.speed_gain * (np.abs(u[:, 0]) > p.dead_band) if p.has_offsets else np.ones(S)
    names = ["x", "y", "theta"]
    if p.tau_v > 0:
        names.append("v")
    if p.tau_delta > 0:
        names.append("delta")
    pade = p.tau_v > 0 and p.delay_v > 0
    if pade:
        names.append("pade")
    ix = {name: i for i, name in enumerate(names)}
    n = len(names)
    A = np.zeros((S, n, n))
    B = np.zeros((S, n, N_COMMANDS))
    k = p.yaw_gain / p.wheelbase
    dpos_dv = np.stack([np.cos(th), np.sin(th), k * np.tan(dl)], -1)  # (S, 3)
    dth_ddelta = k * v / np.cos(dl) ** 2
    A[:, 0, 2] = -v * np.sin(th)
    A[:, 1, 2] = v * np.cos(th)
    if p.tau_v > 0:
        A[:, :3, ix["v"]] = dpos_dv
        A[:, ix["v"], ix["v"]] = -1.0 / p.tau_v
        if pade:  # vdot = (2 p - D - v) / tau_v, pdot = (2/d)(D - p), D = D(v_cmd)
            A[:, ix["v"], ix["pade"]] = 2.0 / p.tau_v
            B[:, ix["v"], 0] = -kd / p.tau_v
            A[:, ix["pade"], ix["pade"]] = -2.0 / p.delay_v
            B[:, ix["pade"], 0] = 2.0 * kd / p.delay_v
        else:
            B[:, ix["v"], 0] = kd / p.tau_v
    else:
        B[:, :3, 0] = dpos_dv * kd[:, None]
    if p.tau_delta > 0:
        A[:, 2, ix["delta"]] = dth_ddelta
        A[:, ix["delta"], ix["delta"]] = -1.0 / p.tau_delta
        B[:, ix["delta"], 1] = 1.0 / p.tau_delta
    else:
        B[:, 2, 1] = dth_ddelta
    C = np.zeros((3, n))
    C[:, :3] = np.eye(3)
    return LinearLag(A, B, C, tuple(names))


def steering_angle(v: np.ndarray, omega: np.ndarray, params: LagModel) -> np.ndarray:
    """delta = arctan(omega L / (g v)): the steering angle that gives yaw rate omega at
    speed v with the yaw gain g (eq. 25 with the gain); 0 where |v| < 1e-3 m/s."""
    v = np.asarray(v, float)
    omega = np.asarray(omega, float)
    safe = np.abs(v) >= 1e-3
    denom = np.where(safe, params.yaw_gain * v, 1.0)
    return np.where(safe, np.arctan(omega * params.wheelbase / denom), 0.0)


def trajectory_from_path(
    params: LagModel,
    time: np.ndarray,
    speed: np.ndarray,
    omega: np.ndarray,
    hold: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The lag states' v, delta (S, 2) along a path driven at speed (S,) and yaw rate (S,),
    and the commands (S, 2) that make the car follow it: the lag inverted,
    delta_cmd = delta - b + tau_delta deltadot, D(v_cmd(t)) = v(t + d) + tau_v vdot(t + d)
    (derivatives by finite differences on the grid; past the end the last value holds).
    hold: the commands are held over each period (zero-order hold), so each is taken at
    the period's midpoint t_j + dt/2, which removes the hold's half-period lag to O(dt^2).
    """
    t = np.asarray(time, float)
    v = np.asarray(speed, float)
    delta = steering_angle(v, omega, params)
    lead = 0.5 * float(t[1] - t[0]) if hold and len(t) > 1 else 0.0
    v_cmd_now = params.drive_inverse(v + params.tau_v * np.gradient(v, t))
    d_cmd_now = delta + params.tau_delta * np.gradient(delta, t)
    if params.steering_offset != 0:
        d_cmd_now = d_cmd_now - params.steering_offset
    v_cmd = np.interp(t + params.delay_v + lead, t, v_cmd_now)
    d_cmd = np.interp(t + lead, t, d_cmd_now)
    return np.column_stack([v, delta]), np.column_stack([v_cmd, d_cmd])
