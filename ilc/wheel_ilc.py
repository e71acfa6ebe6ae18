"""The differential-drive analogue of the car's box NOILC (ilc.model_ilc): the same law
learning in the robot's own commands, its two wheel speeds, with its own box and lags.

Model (`WheelLag`): the unicycle (eq. 23) behind the robot's wheel-speed loops. State
z = [x, y, theta, v, omega], command c = [w_left, w_right] (rad/s) held over each control
period (zero-order hold), (v_cmd, omega_cmd) = M c with M = [[r/2, r/2], [-r/b, r/b]]
(wheel radius r, track b: the input map's, sim/robots/diffdrive/limits.py):

    xdot = v cos(theta),  ydot = v sin(theta),  thetadot = omega
    vdot     = (v_cmd - v) / tau_v                (speed lag)
    omegadot = (g omega_cmd - omega) / tau_omega  (yaw-rate lag, yaw gain g)

Within a period v and omega are exact exponentials and theta their closed-form integral; x
and y are integrated by Simpson's rule on 8 sub-intervals (at 1.8 rad/s and 60 ms the
heading turns 0.11 rad a period: the rule's error is ~1e-9 m). No pure delay: the robot's
speed step is the PI transfer's, without a dead time (docs/diffdrive.md). The discrete step's
Jacobians along the reference (central differences of the exact step) give the lifted G
over the outputs [x, y, theta] at t_1..t_{S-1} and the commands at t_0..t_{S-2}.

The box is each wheel's speed limit, |w| <= w_max: exact, the motors' range is a box in the
wheel speeds as the car's limits are one in (v, delta). The update, the weights, the trust
region and the restart after identification are ilc.model_ilc's. No launch cap: the car's
guards the inner front tyre lifting; this robot's launch is held below its caster's lift by
the motors' torque limit (docs/diffdrive.md). The heading weight q_theta is b^2, the car's
L^2 with the robot's one length.

Identification (`identify`): tau_v, tau_omega and g fitted to trial 1's measured pose by
least squares (the model simulated from trial 1's start under its applied commands).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ilc.errors import JetracerError
from ilc.lifted import LTVModel
from ilc.model_ilc import BoxNOILCLaw
from ilc.trial import TrialData

_SIMPSON = 8  # sub-intervals per period (even)
_FD = 1e-6  # central-difference step of the Jacobians (rad/s, m, rad)


@dataclass(frozen=True)
class WheelLag:
    """The wheel-lag model of the module docstring (defaults: no lag, the unicycle)."""

    tau_v: float = 0.0  # s
    tau_omega: float = 0.0  # s
    yaw_gain: float = 1.0  # 1
    track: float = 0.12  # m, b
    radius: float = 0.03  # m, r

    def __post_init__(self) -> None:
        for key in ("tau_v", "tau_omega"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise JetracerError(f"wheel-lag model {key} must be a number >= 0 s, got {value}")
        if not (math.isfinite(self.yaw_gain) and self.yaw_gain > 0):
            raise JetracerError(f"wheel-lag model yaw_gain must be > 0, got {self.yaw_gain}")
        if not (self.track > 0 and self.radius > 0):
            raise JetracerError("wheel-lag model track and radius must be > 0 m")

    @property
    def wheel_map(self) -> np.ndarray:
        """M (2, 2): (v, omega) = M (w_left, w_right)."""
        r, b = self.radius, self.track
        return np.array([[0.5 * r, 0.5 * r], [-r / b, r / b]])

    def to_inputs(self, c: np.ndarray) -> np.ndarray:
        """(S, 2) [v, omega] of wheel speeds c (S, 2)."""
        return np.asarray(c, float) @ self.wheel_map.T

    def to_wheels(self, u: np.ndarray) -> np.ndarray:
        """(S, 2) [w_left, w_right] of [v, omega] u (S, 2)."""
        u = np.asarray(u, float)
        half = 0.5 * self.track
        return np.column_stack([u[:, 0] - u[:, 1] * half, u[:, 0] + u[:, 1] * half]) / self.radius


def _decay(t: np.ndarray, tau: float) -> np.ndarray:
    """exp(-t / tau); 0 when tau = 0 (the state follows its command within the period)."""
    if tau <= 0:
        return np.zeros_like(np.asarray(t, float))
    return np.exp(-t / tau)


def step(z: np.ndarray, c: np.ndarray, dt: float, p: WheelLag) -> np.ndarray:
    """z_{k+1} (N, 5) of states z (N, 5) under wheel commands c (N, 2) over dt, row by row."""
    z, c = np.atleast_2d(np.asarray(z, float)), np.atleast_2d(np.asarray(c, float))
    u = p.to_inputs(c)
    vc, wc = u[:, :1], p.yaw_gain * u[:, 1:]
    t = np.linspace(0.0, dt, _SIMPSON + 1)[None, :]
    ev, ew = _decay(t, p.tau_v), _decay(t, p.tau_omega)
    v = vc + (z[:, 3:4] - vc) * ev
    th = z[:, 2:3] + wc * t + (z[:, 4:5] - wc) * p.tau_omega * (1.0 - ew)
    wts = np.ones(_SIMPSON + 1)
    wts[1:-1:2], wts[2:-1:2] = 4.0, 2.0
    wts *= dt / (3.0 * _SIMPSON)
    out = np.empty_like(z)
    out[:, 0] = z[:, 0] + (v * np.cos(th)) @ wts
    out[:, 1] = z[:, 1] + (v * np.sin(th)) @ wts
    out[:, 2] = th[:, -1]
    out[:, 3] = v[:, -1]
    out[:, 4] = wc[:, 0] + (z[:, 4] - wc[:, 0]) * ew[0, -1]
    return out


def simulate(p: WheelLag, c: np.ndarray, dt: float, z0: np.ndarray) -> np.ndarray:
    """(N + 1, 5) states from z0 (5,) under the wheel commands c (N, 2)."""
    c = np.asarray(c, float)
    z = np.empty((len(c) + 1, 5))
    z[0] = z0
    for j in range(len(c)):
        z[j + 1] = step(z[j], c[j], dt, p)[0]
    return z


def path_commands(p: WheelLag, speed: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """(S, 2) wheel commands under which the model's (v, omega) pass through the path's
    samples (the exact inverse of the lags' discrete step; the last copies the one before)."""
    v, w = np.asarray(speed, float), np.asarray(omega, float)
    av, aw = float(_decay(np.array(dt), p.tau_v)), float(_decay(np.array(dt), p.tau_omega))
    u = np.empty((len(v), 2))
    u[:-1, 0] = (v[1:] - av * v[:-1]) / (1.0 - av)
    u[:-1, 1] = (w[1:] - aw * w[:-1]) / ((1.0 - aw) * p.yaw_gain)
    u[-1] = u[-2]
    return p.to_wheels(u)


def lifted(p: WheelLag, state: np.ndarray, speed, omega, dt: float) -> np.ndarray:
    """G (3 (S-1), 2 (S-1)) of the model linearised along the path (pose (S, 3), speed and
    omega (S,)) and the commands that drive it (`path_commands`)."""
    z = np.column_stack([state, speed, omega])[:-1]
    c = path_commands(p, speed, omega, dt)[:-1]
    n = len(z)
    A, B = np.empty((n, 5, 5)), np.empty((n, 5, 2))
    for i in range(5):
        dz = np.zeros(5)
        dz[i] = _FD
        A[:, :, i] = (step(z + dz, c, dt, p) - step(z - dz, c, dt, p)) / (2 * _FD)
    for i in range(2):
        dc = np.zeros(2)
        dc[i] = _FD
        B[:, :, i] = (step(z, c + dc, dt, p) - step(z, c - dc, dt, p)) / (2 * _FD)
    return LTVModel(A, B, np.eye(3, 5)).lifted()


@dataclass(frozen=True)
class WheelBoxNOILCLaw(BoxNOILCLaw):
    """ilc.model_ilc.BoxNOILCLaw in the wheel speeds (module docstring). model: the
    WheelLag; w_max (rad/s) each wheel's limit (the box); v_min, v_max, delta_max unused
    (the base's fields: the car's box)."""

    w_max: float = math.inf
    name: str = "noilc_wheels"

    def __post_init__(self) -> None:
        for key in ("q_theta", "r_scale"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise JetracerError(f"law '{self.name}': {key} must be a number > 0, got {value}")
        if not self.w_max > 0:
            raise JetracerError(f"law '{self.name}': the wheel-speed limit must be > 0 rad/s")

    def reference_commands(self, model: WheelLag | None = None) -> np.ndarray:  # type: ignore[override]
        return path_commands(
            model or self.model, self.reference_speed, self.reference_omega, self.dt
        )

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        S = len(self.reference_time)
        return np.full((S, 2), -self.w_max), np.full((S, 2), self.w_max)

    def _lifted(self, model: WheelLag) -> np.ndarray:  # type: ignore[override]
        return lifted(
            model, self.reference_state, self.reference_speed, self.reference_omega, self.dt
        )

    def _commands_of(self, u: np.ndarray) -> np.ndarray:
        return self.model.to_wheels(u)

    def _inputs_of(self, c: np.ndarray) -> np.ndarray:
        return self.model.to_inputs(c)

    def _start(self, prev: TrialData) -> np.ndarray:
        v0 = self.start_speed
        w0 = float(self.reference_omega[0]) if v0 > 0 else 0.0
        return np.r_[np.asarray(prev.state[0], float), v0, w0]

    def _simulate_pose(self, c: np.ndarray, prev: TrialData) -> np.ndarray:
        return simulate(self._s.model, c[:-1], self.dt, self._start(prev))[:, :3]

    def _fit(self, prev: TrialData) -> WheelLag:  # type: ignore[override]
        """tau_v, tau_omega, g of trial `prev` (module docstring)."""
        from dataclasses import replace

        from scipy.optimize import least_squares

        applied = prev.extras.get("applied_input", prev.input)
        c = self.model.to_wheels(applied)[:-1]
        pose = np.asarray(prev.state, float)
        z0 = self._start(prev)
        scale = np.array([1.0, 1.0, self.model.track])

        def residual(x: np.ndarray) -> np.ndarray:
            m = replace(self.model, tau_v=x[0], tau_omega=x[1], yaw_gain=x[2])
            e = simulate(m, c, self.dt, z0)[:, :3] - pose
            e[:, 2] = np.angle(np.exp(1j * e[:, 2]))
            return (e * scale).ravel()

        x0 = np.array([0.1, 0.1, 1.0])
        # converged to rounding (tolerances 1e-15): the fitted model, and so the run, is the
        # same for a log that differs by ulps (the camera CSV's theta wrap, the file loop)
        fit = least_squares(
            residual,
            x0,
            bounds=([0.0, 0.0, 0.5], [1.0, 1.0, 1.5]),
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
        )
        return replace(self.model, tau_v=fit.x[0], tau_omega=fit.x[1], yaw_gain=fit.x[2])
