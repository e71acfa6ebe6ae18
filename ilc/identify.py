"""Identification of the lag model (ilc.lag) from one trial: commands and measured poses at
the control period, as an overhead camera gives them.

Data per period j (t_j = j dt, poses p_j = [x, y, theta] measured at t_j, command u_j held
over [t_j, t_{j+1})):

    mean speed     vbar_j = |p_{j+1} - p_j|_xy / (dt sinc(dtheta_j / 2))   (the chord of an
                   arc of turn dtheta_j, lengthened to the arc; sinc(a) = sin(a) / a)
    mean yaw rate  wbar_j = (theta_{j+1} - theta_j) / dt

Two separable least-squares fits (scipy.optimize.least_squares, bounded):

1. speed: (tau_v, delay_v) minimise sum_j (vbar_j - vhat_j(tau_v, delay_v))^2, vhat_j the
   exact period mean of the first-order lag with delay under zero-order hold
   (`period_mean_speed`); the start is the trial's (at rest: v = 0 and no earlier command).
2. yaw: (tau_delta, g) minimise sum_j (wbar_j - g / L vbar_j mean_j tan(delta(s)))^2, delta
   the steering lag's response to the steering commands (period mean of tan by Simpson's
   rule); for each tau_delta the best g is linear least squares, so only tau_delta is searched.

Each parameter comes with its standard error from the fit's Jacobian (sigma^2 (J'J)^-1,
sigma^2 the residual variance; NaN for a parameter at a bound; a time constant below 1 us is
0), and the model with its open-loop prediction error: the whole trial simulated from the
measured start (ilc.lag.simulate) against the measured poses, beside the same for the
kinematic bicycle (no lag), so one sees what the lags explain.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ilc.errors import JetracerError
from ilc.lag import LagModel, simulate

# Bounds of the fit, generous around the MuJoCo car's values (speed tau ~0.2 s, delay <=
# 30 ms, steering tau ~10-25 ms, yaw gain ~0.97): a fit at a bound says the data do not fit
# the model, and the report shows it.
TAU_V_MAX = 2.0  # s
DELAY_V_MAX = 0.3  # s
TAU_DELTA_MAX = 0.5  # s
YAW_GAIN_RANGE = (0.5, 1.5)  # 1
V_EPS = 1e-3  # m/s, below it the steering angle of a command is 0 (sim.vehicle.V_EPS)
MIN_SPEED_FIT = 0.05  # m/s, periods slower than this carry no yaw information


@dataclass(frozen=True)
class Identified:
    """The fitted lag model and how well it fits.

    model: the LagModel; stderr: standard error of each fitted parameter (same units);
    speed_residual (m/s) and yaw_residual (rad/s): RMS fit residuals per period;
    prediction_error (m): RMS position error of the open-loop prediction over the trial,
    kinematic_prediction_error (m) the same for the plain bicycle; n_periods: data used.
    """

    model: LagModel
    stderr: dict[str, float]
    speed_residual: float
    yaw_residual: float
    prediction_error: float
    kinematic_prediction_error: float
    n_periods: int

    def to_dict(self) -> dict[str, object]:
        return {
            "model": asdict(self.model),
            "stderr": dict(self.stderr),
            "speed_residual": self.speed_residual,
            "yaw_residual": self.yaw_residual,
            "prediction_error": self.prediction_error,
            "kinematic_prediction_error": self.kinematic_prediction_error,
            "n_periods": self.n_periods,
        }


def period_data(pose: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(vbar, wbar) (N - 1,) per period from poses (N, 3) (module docstring)."""
    p = np.asarray(pose, float)
    dth = np.diff(p[:, 2])
    chord = np.hypot(*np.diff(p[:, :2], axis=0).T)
    return chord / (dt * np.sinc(dth / (2 * np.pi))), dth / dt


def period_mean_speed(
    v_cmd: np.ndarray, dt: float, tau: float, delay: float, v0: float = 0.0
) -> np.ndarray:
    """Mean speed over each period (N,) of the first-order lag with delay driven by the
    held commands v_cmd (N,), from speed v0 with v0 commanded before t = 0 (exact)."""
    n = int(math.floor(delay / dt + 1e-9))
    frac = delay - n * dt
    frac = 0.0 if frac < 1e-9 * dt else frac
    c = np.concatenate([np.full(n + 1, v0), np.asarray(v_cmd, float)])
    out = np.empty(len(v_cmd))
    v = float(v0)

    def seg(v: float, cmd: float, h: float) -> tuple[float, float]:
        """(end speed, integral of speed) over h s with a constant command."""
        if h <= 0:
            return v, 0.0
        if tau <= 0:
            return cmd, cmd * h
        a = math.exp(-h / tau)
        return cmd + (v - cmd) * a, cmd * h + (v - cmd) * tau * (1.0 - a)

    for j in range(len(out)):  # causality: period after period
        v, i1 = seg(v, c[j], frac)
        v, i2 = seg(v, c[j + 1], dt - frac)
        out[j] = (i1 + i2) / dt
    return out


_NODES = 17  # composite Simpson nodes per period for the mean of tan(delta(s))
_SIMPSON = np.r_[1.0, np.tile([4.0, 2.0], (_NODES - 3) // 2), 4.0, 1.0] / (3.0 * (_NODES - 1))


def _mean_tan_delta(d_cmd: np.ndarray, dt: float, tau: float, d0: float) -> np.ndarray:
    """Mean of tan(delta(s)) over each period for the steering lag driven by held commands
    d_cmd (N,) from delta = d0 (composite Simpson, 16 intervals: for tau >= dt / 50 its
    error is below 1e-6 relative; a tau below dt / 1000 is taken as 0, the jump at once)."""
    out = np.empty(len(d_cmd))
    if tau < 1e-3 * dt:
        return np.tan(np.asarray(d_cmd, float))
    decay = np.exp(-np.linspace(0.0, dt, _NODES) / tau)
    d = float(d0)
    for j, cmd in enumerate(d_cmd):  # causality: period after period
        path = cmd + (d - cmd) * decay
        out[j] = float(_SIMPSON @ np.tan(path))
        d = float(path[-1])
    return out


def _stderr(x: np.ndarray, lo: list[float], hi: list[float], jac: np.ndarray, resid: np.ndarray):
    """Standard errors sqrt(diag(sigma^2 (J'J)^-1)) of a bounded least-squares fit over the
    parameters off their bounds; a parameter at a bound gets NaN (the data push it there)."""
    x = np.asarray(x, float)
    free = (x > np.asarray(lo) + 1e-6) & (x < np.asarray(hi) - 1e-6)
    out = np.full(len(x), math.nan)
    if not free.any():
        return out
    J = jac[:, free]
    dof = max(len(resid) - int(free.sum()), 1)
    sigma2 = float(resid @ resid) / dof
    try:
        cov = np.linalg.inv(J.T @ J) * sigma2
    except np.linalg.LinAlgError:
        out[free] = math.inf
        return out
    out[free] = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return out


MIN_N = 8  # samples of one trial the fit needs at least (sim.config checks it up front)


def identify(
    pose: np.ndarray,
    command: np.ndarray,
    dt: float,
    wheelbase: float,
    v0: float = 0.0,
    omega0: float = 0.0,
    predict: bool = True,
) -> Identified:
    """Fit the LagModel to one trial: poses (N, 3) measured at t_j = j dt and the commands
    (N, 2) [v, omega] sent over [t_j, t_{j+1}) (the last row unused); the car starts at
    speed v0 and yaw rate omega0 (0, 0: at rest). predict: also simulate the trial open loop
    for the prediction errors (a diagnostic; NaN without it). See the module docstring."""
    from scipy.optimize import least_squares

    pose = np.asarray(pose, float)
    cmd = np.asarray(command, float)
    if pose.ndim != 2 or pose.shape[1] != 3 or cmd.shape != (len(pose), 2) or len(pose) < MIN_N:
        raise JetracerError(
            f"identification needs poses (N, 3) and commands (N, 2) of one trial, N >= {MIN_N}, "
            f"got {pose.shape} and {cmd.shape}"
        )
    finite = np.all(np.isfinite(pose), axis=1) & np.all(np.isfinite(cmd), axis=1)
    n_ok = int(np.argmin(finite)) if not finite.all() else len(pose)
    if n_ok < 8:
        raise JetracerError(
            f"identification needs at least 8 finite samples from the start, got {n_ok}"
        )
    pose, cmd = pose[:n_ok], cmd[:n_ok]
    vbar, wbar = period_data(pose, dt)
    u = cmd[:-1]
    v_cmd = u[:, 0]
    safe = np.abs(v_cmd) >= V_EPS
    d_cmd = np.where(safe, np.arctan(u[:, 1] * wheelbase / np.where(safe, v_cmd, 1.0)), 0.0)

    # 1. speed: coarse grid (the delay makes the cost non-convex), then bounded refinement
    def speed_resid(p: np.ndarray) -> np.ndarray:
        return period_mean_speed(v_cmd, dt, p[0], p[1], v0) - vbar

    grid = [(t, d) for t in (0.0, 0.05, 0.1, 0.2, 0.4, 0.8) for d in (0.0, 0.02, 0.05, 0.1)]
    best = min(grid, key=lambda p: float(np.sum(speed_resid(np.array(p)) ** 2)))
    fit_v = least_squares(
        speed_resid,
        np.array(best, float),
        bounds=([0.0, 0.0], [TAU_V_MAX, DELAY_V_MAX]),
        x_scale=[0.1, 0.03],
        diff_step=1e-4,
    )
    tau_v, delay_v = (float(x) if x > 1e-6 else 0.0 for x in fit_v.x)
    se_v = _stderr(fit_v.x, [0.0, 0.0], [TAU_V_MAX, DELAY_V_MAX], fit_v.jac, fit_v.fun)

    # 2. yaw: for each tau_delta the best yaw gain is linear; search tau_delta (1-D)
    use = vbar > MIN_SPEED_FIT
    d0 = math.atan(omega0 * wheelbase / v0) if v0 >= V_EPS else 0.0

    def yaw_fit(tau_d: float) -> tuple[float, np.ndarray]:
        x = vbar * _mean_tan_delta(d_cmd, dt, tau_d, d0) / wheelbase
        xs, ws = x[use], wbar[use]
        g = float(xs @ ws / (xs @ xs)) if xs @ xs > 0 else 1.0
        g = min(max(g, YAW_GAIN_RANGE[0]), YAW_GAIN_RANGE[1])
        return g, g * xs - ws

    def yaw_resid(p: np.ndarray) -> np.ndarray:
        return p[1] * (vbar * _mean_tan_delta(d_cmd, dt, p[0], d0) / wheelbase)[use] - wbar[use]

    taus = np.r_[0.0, np.geomspace(0.002, TAU_DELTA_MAX, 24)]
    tau_d0 = min(taus, key=lambda t: float(np.sum(yaw_fit(t)[1] ** 2)))
    g0, _ = yaw_fit(tau_d0)
    fit_w = least_squares(
        yaw_resid,
        np.array([tau_d0, g0]),
        bounds=([0.0, YAW_GAIN_RANGE[0]], [TAU_DELTA_MAX, YAW_GAIN_RANGE[1]]),
        x_scale=[0.01, 0.01],
        diff_step=1e-4,
    )
    tau_delta, yaw_gain = float(fit_w.x[0]) if fit_w.x[0] > 1e-6 else 0.0, float(fit_w.x[1])
    se_w = _stderr(
        fit_w.x, [0.0, YAW_GAIN_RANGE[0]], [TAU_DELTA_MAX, YAW_GAIN_RANGE[1]], fit_w.jac, fit_w.fun
    )

    model = LagModel(tau_v, delay_v, tau_delta, yaw_gain, wheelbase)
    commands = np.column_stack([v_cmd, d_cmd])
    x0 = np.array([*pose[0], v0, d0])

    def rms_pos(m: LagModel) -> float:
        if not predict:
            return math.nan
        states = simulate(m, commands, dt, x0, v_before=v0)
        return float(np.sqrt(np.mean(np.sum((states[:, :2] - pose[:, :2]) ** 2, axis=1))))

    return Identified(
        model=model,
        stderr={
            "tau_v": float(se_v[0]),
            "delay_v": float(se_v[1]),
            "tau_delta": float(se_w[0]),
            "yaw_gain": float(se_w[1]),
        },
        speed_residual=float(np.sqrt(np.mean(fit_v.fun**2))),
        yaw_residual=float(np.sqrt(np.mean(fit_w.fun**2))),
        prediction_error=rms_pos(model),
        kinematic_prediction_error=rms_pos(LagModel(wheelbase=wheelbase)),
        n_periods=len(vbar),
    )
