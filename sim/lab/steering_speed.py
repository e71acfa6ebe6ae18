"""Whether the steering characteristic depends on speed (the paper's "velocity-dependent
steering angle relation", Sec. 6.2), from logged constant-steering circles (`jetracer-ilc
calibrate`'s circle_left / circle_right: one lap at a low and one at a high speed).

Each held segment of a trial's played schedule (constant v and omega, omega != 0, at least
MIN_SEGMENT s) is one steady circle. Its first SETTLE s are left out (the speed and servo
lags), and of the frames left a geometric circle fit (centre, radius R: least squares on the
distance to the centre) gives the curvature the car drove, kappa = 1 / R (signed by the
turn), and a line through theta(t) its yaw rate; the measured speed is R |yaw rate|. Per
segment:

    delta_eff = atan(L kappa)     the steering angle the car drove (kinematic bicycle, eq. 23)
    L_eff = tan(delta_cmd) / kappa = L kappa_cmd / kappa   (L on a car that does not slip)

Standard errors: of the circle fit, s^2 (J'J)^-1 or the Newey-West one (residuals correlated
along the lap), whichever is larger; propagated to delta_eff and L_eff to first order.

A real car's steering depends on speed through the tyres: at lateral acceleration a_y = v^2
kappa each axle slips by alpha = F_y / C, and a front axle that slips more than the rear
(K_us > 0, understeer) turns wider at speed: L_eff = L + K_us v^2 (single-track model,
Rajamani 2012 ch. 3; sim/robots/jetracer/tyre.py), so delta_eff falls with v^2 kappa; a
servo that yields under the self-aligning torque adds to it. Between the low (lo) and the
high (hi) segment of a trial at one commanded angle:

    d = delta_eff,hi - delta_eff,lo,   z = d / sqrt(se_hi^2 + se_lo^2)
    K_us = (L_eff,hi - L_eff,lo) / (v_hi^2 - v_lo^2)    s^2/m

|z| > Z_95 (1.96): the two differ beyond their uncertainty at 95 %.

Axes: frames (N,) of a log; segments of one trial in schedule order.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from sim.lab.fit_car import LoggedTrial, newey_west_cov

MIN_SEGMENT = 2.0  # s, shortest held command taken as a circle (a lap of calibrate: 2.9 s+)
SETTLE = 1.0  # s left out at a segment's start: several speed / steering lags (0.1-0.3 s)
MIN_ARC = 1.0  # rad of the circle the fitted frames must cover
Z_95 = 1.96  # two-sided 95 % normal quantile


@dataclasses.dataclass(frozen=True)
class Segment:
    """One steady circle of a trial: its commanded and measured values."""

    t0: float  # s, the segment's first fitted frame
    t1: float  # s, its last
    v_cmd: float  # m/s
    delta_cmd: float  # rad, atan(L omega_cmd / v_cmd)
    kappa: float  # 1/m, signed by the turn
    kappa_se: float
    speed: float  # m/s, R |yaw rate|
    speed_se: float
    delta_eff: float  # rad, atan(L kappa)
    delta_eff_se: float
    l_eff: float  # m, L kappa_cmd / kappa
    l_eff_se: float
    fit_rms: float  # m, frames off the fitted circle
    frames: int

    @property
    def lateral_accel(self) -> float:
        """m/s^2, v^2 |kappa|."""
        return self.speed**2 * abs(self.kappa)


@dataclasses.dataclass(frozen=True)
class SpeedDependence:
    """The low- and high-speed circles of one trial at one commanded angle, compared."""

    trial: int  # 1-based, in the order given
    lo: Segment
    hi: Segment

    @property
    def difference(self) -> float:
        """rad, delta_eff,hi - delta_eff,lo (same sign convention as delta_cmd)."""
        return self.hi.delta_eff - self.lo.delta_eff

    @property
    def difference_se(self) -> float:
        return math.hypot(self.hi.delta_eff_se, self.lo.delta_eff_se)

    @property
    def z(self) -> float:
        return self.difference / self.difference_se

    @property
    def differs(self) -> bool:
        return abs(self.z) > Z_95

    @property
    def understeer_gradient(self) -> float:
        """s^2/m, (L_eff,hi - L_eff,lo) / (v_hi^2 - v_lo^2)."""
        return (self.hi.l_eff - self.lo.l_eff) / (self.hi.speed**2 - self.lo.speed**2)

    @property
    def understeer_gradient_se(self) -> float:
        return math.hypot(self.hi.l_eff_se, self.lo.l_eff_se) / (
            self.hi.speed**2 - self.lo.speed**2
        )


def _held_segments(trial: LoggedTrial) -> list[tuple[int, int]]:
    """Index ranges [i, j) of trial.time where u is held constant with omega != 0."""
    u = trial.u
    change = np.r_[0, np.flatnonzero(np.any(np.abs(np.diff(u, axis=0)) > 1e-9, axis=1)) + 1]
    ends = np.r_[change[1:], len(u)]
    return [(int(i), int(j)) for i, j in zip(change, ends, strict=True) if abs(u[i, 1]) > 1e-9]


def _circle(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geometric circle fit: p = [cx, cy, R], its covariance (the larger of s^2 (J'J)^-1 and
    Newey-West, per element of the diagonal's scale) and the residuals."""
    from scipy.optimize import least_squares

    from sim.validation.validate import fit_circle

    def res(p: np.ndarray) -> np.ndarray:
        return np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1]) - p[2]

    sol = least_squares(res, np.array(fit_circle(xy)), method="lm")
    J, r = sol.jac, sol.fun
    dof = max(len(r) - 3, 1)
    iid = float(r @ r) / dof * np.linalg.inv(J.T @ J)
    nw = newey_west_cov(J, r, [len(r)], rows_per_frame=1) * len(r) / dof
    cov = iid if iid[2, 2] >= nw[2, 2] else nw
    return sol.x, cov, r


def segment(trial: LoggedTrial, i: int, j: int, wheelbase: float) -> Segment | None:
    """The steady circle of trial.time[i:j] (None: too short or too little arc once settled)."""
    t_start, t_end = trial.time[i], trial.time[j - 1]
    if t_end - t_start < MIN_SEGMENT - 1e-9:
        return None
    keep = (trial.t >= t_start + SETTLE) & (trial.t <= t_end + 1e-9)
    if keep.sum() < 10:
        return None
    t, pose = trial.t[keep], trial.pose[keep]
    v_cmd, w_cmd = float(trial.u[i, 0]), float(trial.u[i, 1])
    p, cov, r = _circle(pose[:, :2])
    A = np.c_[t - t.mean(), np.ones(len(t))]
    (w, _), *_ = np.linalg.lstsq(A, pose[:, 2], rcond=None)
    th_res = pose[:, 2] - A @ np.array([w, pose[:, 2].mean()])
    w_se = math.sqrt(float(th_res @ th_res) / max(len(t) - 2, 1) / float(A[:, 0] @ A[:, 0]))
    if abs(w) * (t[-1] - t[0]) < MIN_ARC:
        return None
    R, R_se = float(p[2]), math.sqrt(float(cov[2, 2]))
    sign = 1.0 if w > 0 else -1.0
    kappa, kappa_se = sign / R, R_se / R**2
    L = wheelbase
    kappa_cmd = w_cmd / v_cmd
    delta_eff = math.atan(L * kappa)
    return Segment(
        t0=float(t[0]),
        t1=float(t[-1]),
        v_cmd=v_cmd,
        delta_cmd=math.atan(L * kappa_cmd),
        kappa=kappa,
        kappa_se=kappa_se,
        speed=R * abs(w),
        speed_se=math.hypot(R_se * w, R * w_se),
        delta_eff=delta_eff,
        delta_eff_se=L * kappa_se / (1.0 + (L * kappa) ** 2),
        l_eff=L * kappa_cmd / kappa,
        l_eff_se=L * abs(kappa_cmd) * kappa_se / kappa**2,
        fit_rms=float(np.sqrt(np.mean(r**2))),
        frames=int(keep.sum()),
    )


def speed_dependence(
    trials: Sequence[LoggedTrial], wheelbase: float
) -> tuple[SpeedDependence, ...]:
    """Per trial with circles at two or more speeds at one commanded angle: its slowest and
    fastest circle compared. Trials without such circles give nothing."""
    out = []
    for n, trial in enumerate(trials, 1):
        segs = [s for i, j in _held_segments(trial) if (s := segment(trial, i, j, wheelbase))]
        by_angle: dict[float, list[Segment]] = {}
        for s in segs:
            by_angle.setdefault(round(s.delta_cmd, 6), []).append(s)
        for group in by_angle.values():
            group.sort(key=lambda s: s.v_cmd)
            if len(group) >= 2 and group[-1].v_cmd > group[0].v_cmd + 1e-9:
                out.append(SpeedDependence(n, group[0], group[-1]))
    return tuple(out)


def report_lines(results: Sequence[SpeedDependence]) -> list[str]:
    """fit-car's section on the steering characteristic against speed."""
    if not results:
        return []
    out = ["  steering against speed (constant-steering circles, low against high speed):"]
    for c in results:
        out.append(
            f"    trial {c.trial}, command {math.degrees(c.lo.delta_cmd):+.2f} deg: driven "
            f"{math.degrees(c.lo.delta_eff):+.3f} +- {math.degrees(c.lo.delta_eff_se):.3f} deg "
            f"at {c.lo.speed:.2f} m/s ({c.lo.lateral_accel:.2f} m/s^2), "
            f"{math.degrees(c.hi.delta_eff):+.3f} +- {math.degrees(c.hi.delta_eff_se):.3f} deg "
            f"at {c.hi.speed:.2f} m/s ({c.hi.lateral_accel:.2f} m/s^2)"
        )
        verdict = (
            "differs beyond its uncertainty (|z| > 1.96, 95 %)"
            if c.differs
            else "no speed dependence resolved (|z| <= 1.96)"
        )
        out.append(
            f"      difference {math.degrees(c.difference):+.3f} +- "
            f"{math.degrees(c.difference_se):.3f} deg, z = {c.z:+.1f}: {verdict}; "
            f"K_us = {c.understeer_gradient:+.4f} +- {c.understeer_gradient_se:.4f} s^2/m "
            f"(L_eff {c.lo.l_eff:.4f} -> {c.hi.l_eff:.4f} m)"
        )
    return out
