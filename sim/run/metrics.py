"""Slip and model-mismatch metrics of one trial (issue 6), from what the plant reported.

Every metric is computed only when its channels exist, so the kinematic plant reports the
kinematic residual (exactly 0 there) and saturation, the MuJoCo plant everything.
"""

from __future__ import annotations

import numpy as np

from ilc.trial import TrialData
from sim.robots.kinematic import arc_steps


def kinematic_residual(trial: TrialData) -> np.ndarray:
    """||x_{j+1} - arc(x_j, u_applied_j, dt)|| / dt per control period (S-1,): how far the
    plant moved from where the kinematic model (eq. 23), fed the input the car actually
    received, says it should be. m/s and rad/s in one norm, like the error norm (eq. 3)."""
    u = trial.extras.get("applied_input")
    if u is None:
        return np.zeros(0)
    dt = trial.dt
    x = trial.state
    pred = arc_steps(x[:-1], u[:-1, 0], u[:-1, 1], dt)
    return np.linalg.norm(x[1:] - pred, axis=1) / dt


_WEIGHTS: dict[bytes, tuple] = {}  # the last grid's difference weights (time_derivative)


def time_derivative(f: np.ndarray, t: np.ndarray) -> np.ndarray:
    """numpy.gradient(f, t, axis=0) for f (n, ...) sampled at t (n,), n >= 2, the same
    bits: numpy's formulas (second-order central differences inside, first-order at the
    ends; its uniform-spacing test on the differences of t), with the grid's weights
    computed once per grid instead of on every call (numpy.gradient re-derives them and
    costs ~25 us a call on this machine, mostly its own Python)."""
    key = t.tobytes()
    w = _WEIGHTS.get(key)
    if w is None:
        dx = np.diff(t)
        if (dx == dx[0]).all():
            w = (dx[0],)
        else:
            dx1, dx2 = dx[0:-1], dx[1:]
            shape = (-1,) + (1,) * (f.ndim - 1)
            a = (-(dx2) / (dx1 * (dx1 + dx2))).reshape(shape)
            b = ((dx2 - dx1) / (dx1 * dx2)).reshape(shape)
            c = (dx1 / (dx2 * (dx1 + dx2))).reshape(shape)
            w = (a, b, c, dx[0], dx[-1])
        _WEIGHTS.clear()
        _WEIGHTS[key] = w
    out = np.empty_like(f)
    if len(w) == 1:
        h = w[0]
        out[1:-1] = (f[2:] - f[:-2]) / (2.0 * h)
        out[0] = (f[1] - f[0]) / h
        out[-1] = (f[-1] - f[-2]) / h
    else:
        a, b, c, h0, hn = w
        if a.ndim != f.ndim:  # another rank of f on the same grid
            _WEIGHTS.clear()
            return time_derivative(f, t)
        out[1:-1] = a * f[:-2] + b * f[1:-1] + c * f[2:]
        out[0] = (f[1] - f[0]) / h0
        out[-1] = (f[-1] - f[-2]) / hn
    return out


def _finite(a: np.ndarray) -> np.ndarray:
    return a[np.isfinite(a)]


def _rms(a: np.ndarray, finite: bool = False) -> float:
    a = a if finite else _finite(a)
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def _peak(a: np.ndarray, finite: bool = False) -> float:
    a = np.abs(a if finite else _finite(a))
    return float(a.max()) if a.size else float("nan")


def mismatch_metrics(trial: TrialData) -> dict[str, float]:
    """Per-trial slip and mismatch figures (rad, m/s^2, 1), for summary.json and recording:
    sideslip RMS / peak and its excess over the kinematic sideslip, peak |slip angle| and
    |slip ratio| over the four wheels,
    kinematic residual RMS, peak lateral acceleration v * thetadot of the measured path.
    (Each channel's finite samples are taken once for its RMS and its peak.)"""
    ex = trial.extras
    out: dict[str, float] = {}
    if "sideslip" in ex:
        beta = _finite(ex["sideslip"])
        out["sideslip_rms"] = _rms(beta, finite=True)
        out["sideslip_peak"] = _peak(beta, finite=True)
    if "sideslip" in ex and "sideslip_kinematic" in ex:
        # The CoG of a kinematic bicycle has sideslip atan(l_r tan(delta) / L) without any
        # slip; what the tyres add is the excess.
        excess = _finite(ex["sideslip"] - ex["sideslip_kinematic"])
        out["sideslip_excess_rms"] = _rms(excess, finite=True)
        out["sideslip_excess_peak"] = _peak(excess, finite=True)
    if "slip_angle" in ex:
        alpha = _finite(ex["slip_angle"])
        out["slip_angle_peak"] = _peak(alpha, finite=True)
        out["slip_angle_rms"] = _rms(alpha, finite=True)
    if "slip_ratio" in ex:
        out["slip_ratio_peak"] = _peak(ex["slip_ratio"])
    res = kinematic_residual(trial)
    if res.size:
        out["kinematic_residual_rms"] = _rms(res)
    x = trial.state
    finite = np.all(np.isfinite(x), axis=1)
    if finite.sum() > 2:
        t, xf = trial.time[finite], x[finite]
        vel = time_derivative(xf, t)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        out["lateral_accel_peak"] = _peak(speed * vel[:, 2])
    return out
