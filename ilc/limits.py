"""The input-limit map of a bicycle-steered robot, written once: what the car can execute of
an input [v, omega] (m/s, rad/s).

    v     -> clip(v, v_min, v_max)
    omega -> clip(omega, -w_lim, w_lim),   w_lim = |v| tan(delta_max) / L   (with the clipped v)

i.e. the speed range, then the steering limit |delta| <= delta_max through omega =
v tan(delta) / L (eq. 24). The plants apply it per sample (`clip`; sim.robots.vehicle.apply_limits
passes the car's limits), the learning options' projection P and the file loop's schedule
apply it to whole trials (`project`), the MuJoCo car's fast path asks whether an input is
left unchanged (`inside`). The three are the same arithmetic in the same order, so they
give the same bits (tests/test_vehicle.py compares them).
"""

from __future__ import annotations

import numpy as np


def clip(
    v: float, omega: float, v_min: float, v_max: float, delta_max: float, wheelbase: float
) -> tuple[float, float, bool]:
    """(v, omega, saturated) of one input within the limits; saturated: a limit changed it."""
    v_c = min(max(v, v_min), v_max)
    w_lim = abs(v_c) * np.tan(delta_max) / wheelbase
    w_c = min(max(omega, -w_lim), w_lim)
    return v_c, w_c, (v_c != v) or (w_c != omega)


def project(u: np.ndarray, v_min: float, v_max: float, delta_max: float, wheelbase: float):
    """(..., 2) inputs [v, omega] within the limits, `clip` of every row."""
    u = np.asarray(u, float)
    v = np.clip(u[..., 0], v_min, v_max)
    w_lim = np.abs(v) * np.tan(delta_max) / wheelbase
    w = np.clip(u[..., 1], -w_lim, w_lim)
    return np.stack([v, w], axis=-1)


def inside(v, omega, v_min: float, v_max: float, tan_delta_max: float, wheelbase: float):
    """Whether `clip` leaves (v, omega) unchanged, for floats or arrays (elementwise);
    tan_delta_max = tan(delta_max), computed once by the caller (the same float `clip`
    computes)."""
    w_lim = abs(v) * tan_delta_max / wheelbase
    return (v_min <= v) & (v <= v_max) & (-w_lim <= omega) & (omega <= w_lim)
