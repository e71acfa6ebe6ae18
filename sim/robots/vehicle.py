"""Vehicle geometry written once: the bicycle steering relation (eq. 24-25), Ackermann (eq. 21)
and the input limits of the Waveshare JetRacer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ilc.fields import Bound, check_ranges, param
from ilc.limits import clip

G = 9.81  # m/s^2, standard gravity


@dataclass(frozen=True)
class VehicleParams:
    """Geometry and limits of the car (bicycle level): the scenario's [vehicle] section.

    delta_max (rad), v_max and v_min (m/s) are derived once here, as the plants and laws
    use them: delta_max = steering_limit_deg in radians, v_max = speed_max, v_min = 0 (no
    reversing in the paper's experiments)."""

    wheelbase: float = param(0.15, "m", "L, the paper", gt=0.0, bound=Bound(1e-3, 10.0, "m"))
    track: float = param(
        0.16, "m", "front track width D (JetRacer estimate)", gt=0.0, bound=Bound(1e-3, 10.0, "m")
    )
    steering_limit_deg: float = param(
        30.0,
        "deg",
        "bicycle steering limit delta_max (mujoco: at most 31.9, where the car's inner "
        "front wheel reaches its servo's 0.75 rad range)",
        gt=0.0,
        lt=90.0,
        # tan(delta_max) sets the tightest turn L / tan(delta_max): 0.1 deg turns no tighter
        # than 570 L, and past atan(2 L / D) (62 deg for this car) the inner front wheel of
        # eq. (21) would turn past 90 deg
        bound=Bound(0.1, 60.0, "deg: a car's front wheels turn 30 to 45 deg"),
    )
    speed_max: float = param(
        2.5, "m/s", "top speed (JetRacer estimate)", gt=0.0, bound=Bound(1e-3, 100.0, "m/s")
    )
    wheel_radius: float = param(
        0.033,
        "m",
        "tyre radius (JetRacer estimate; the exported wheel speed is v / r)",
        gt=0.0,
        bound=Bound(1e-3, 1.0, "m"),
    )
    delta_max: float = field(init=False, repr=False, compare=False, metadata={"internal": True})
    v_max: float = field(init=False, repr=False, compare=False, metadata={"internal": True})
    v_min: float = field(init=False, repr=False, compare=False, metadata={"internal": True})

    def __post_init__(self) -> None:
        check_ranges(self, "vehicle")
        object.__setattr__(self, "delta_max", float(np.deg2rad(self.steering_limit_deg)))
        object.__setattr__(self, "v_max", float(self.speed_max))
        object.__setattr__(self, "v_min", 0.0)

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
    """Clip (v, omega) to the speed range and the steering limit |delta| <= delta_max
    (ilc.limits.clip with the car's limits): |omega| <= v tan(delta_max)/L.

    Returns (v, omega, saturated).
    """
    return clip(v, omega, vehicle.v_min, vehicle.v_max, vehicle.delta_max, vehicle.wheelbase)
