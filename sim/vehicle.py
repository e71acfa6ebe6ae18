"""Vehicle geometry written once: the bicycle steering relation (eq. 24-25), Ackermann (eq. 21)
and the input limits of the Waveshare JetRacer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ilc.errors import JetracerError

G = 9.81  # m/s^2, standard gravity


@dataclass(frozen=True)
class VehicleParams:
    """Geometry and limits of the car (bicycle level)."""

    wheelbase: float = 0.15  # m, L; the paper, Sec. 3
    track: float = 0.16  # m, front track width D; estimate for the JetRacer chassis
    delta_max: float = np.deg2rad(30.0)  # rad, bicycle steering limit; docs/theory.md §2
    v_max: float = 2.5  # m/s, top speed; JetRacer estimate
    v_min: float = 0.0  # m/s, no reversing in the paper's experiments

    def __post_init__(self) -> None:
        for name in ("wheelbase", "track", "delta_max", "v_max"):
            if not getattr(self, name) > 0:
                raise JetracerError(f"vehicle {name} must be > 0, got {getattr(self, name)}")
        if not self.delta_max < np.pi / 2:
            raise JetracerError("vehicle delta_max must be below 90 deg")
        if self.v_min > self.v_max:
            raise JetracerError("vehicle v_min must not exceed v_max")

    @property
    def min_turn_radius(self) -> float:
        """m, L / tan(delta_max) at the rear axle."""
        return self.wheelbase / np.tan(self.delta_max)


V_EPS = 1e-3  # m/s; below this speed the steering angle is taken as 0 (no heading change)


def steering_from_omega(v, omega, wheelbase: float):
    """Bicycle angle delta = arctan(omega L / v) (eq. 25), guarded near v = 0.

    For |v| < V_EPS the ratio is undefined; delta = 0 is returned (the car cannot turn
    standing still, so any angle is as good and 0 keeps the servo still).
    """
    if type(v) is float and type(omega) is float:  # scalar fast path (per-step plant calls)
        return math.atan(omega * wheelbase / v) if abs(v) >= V_EPS else 0.0
    v = np.asarray(v, float)
    omega = np.asarray(omega, float)
    safe = np.abs(v) >= V_EPS
    out = np.where(safe, np.arctan(omega * wheelbase / np.where(safe, v, 1.0)), 0.0)
    return out if out.ndim else float(out)


def omega_from_steering(v, delta, wheelbase: float):
    """omega = v tan(delta) / L (eq. 24)."""
    return np.asarray(v, float) * np.tan(delta) / wheelbase


def ackermann_angles(delta, wheelbase: float, track: float):
    """Left and right front-wheel angles for bicycle angle delta (eq. 21), rad.

    The form arctan(L tan d / (L -+ (D/2) tan d)) is continuous at d = 0. For delta > 0
    (left turn) the left wheel is the inner one and turns more. Returns (left, right).
    """
    if type(delta) is float:  # scalar fast path (per-step plant calls), same formula
        t, half = math.tan(delta), 0.5 * track
        return (
            math.atan2(wheelbase * t, wheelbase - half * t),
            math.atan2(wheelbase * t, wheelbase + half * t),
        )
    t = np.tan(np.asarray(delta, float))
    half = 0.5 * track
    left = np.arctan2(wheelbase * t, wheelbase - half * t)
    right = np.arctan2(wheelbase * t, wheelbase + half * t)
    # arctan2 keeps the sign of the numerator; denominators stay > 0 for |delta| < the
    # angle where the inner wheel would be at 90 deg, far beyond any steering limit.
    return left, right


def apply_limits(v: float, omega: float, vehicle: VehicleParams) -> tuple[float, float, bool]:
    """Clip (v, omega) to the speed range and the steering limit |delta| <= delta_max.

    Returns (v, omega, saturated). With the steering limit |omega| <= v tan(delta_max)/L.
    """
    v_c = min(max(v, vehicle.v_min), vehicle.v_max)
    w_lim = abs(v_c) * np.tan(vehicle.delta_max) / vehicle.wheelbase
    w_c = min(max(omega, -w_lim), w_lim)
    return v_c, w_c, (v_c != v) or (w_c != omega)
