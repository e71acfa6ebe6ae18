"""Reference trajectories: the paper's ellipse and Lissajous curve (Sec. 5), the U-shape of the
experiment (Sec. 6.2) and user waypoints, each driven over a chosen duration T.

A reference is a position p(t) = [x(t), y(t)] on [0, T] with analytic (or spline)
first and second time derivatives. The heading is the tangent angle atan2(ydot, xdot),
unwrapped so it is continuous (the paper's theta_ref, docs/theory.md §7).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ilc.errors import JetracerError

TWO_PI = 2.0 * np.pi
# Samples of the fine grid that fixes the 2pi branch of the unwrapped heading.
_BRANCH_GRID = 20001
# Below this path speed (m/s) the tangent heading is undefined.
MIN_PATH_SPEED = 1e-6

# p(t) -> (pos, vel, acc), each (S, 2), in m, m/s, m/s^2.
PathFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class ReferenceSamples:
    """A reference sampled on a grid: time (S,) s, state (S, 3) [x, y, theta] (theta
    unwrapped), speed (S,) m/s, omega (S,) rad/s, curvature (S,) 1/m, lateral and
    tangential acceleration (S,) m/s^2."""

    time: np.ndarray
    state: np.ndarray
    speed: np.ndarray
    omega: np.ndarray
    curvature: np.ndarray
    lateral_accel: np.ndarray
    tangential_accel: np.ndarray

    @property
    def inputs(self) -> np.ndarray:
        """The unicycle inputs that drive the reference exactly: (S, 2) [v, omega]."""
        return np.column_stack([self.speed, self.omega])


@dataclass(frozen=True)
class Reference:
    """A path in time over [0, duration] (s)."""

    name: str
    duration: float
    path: PathFn

    def sample(self, time: np.ndarray) -> ReferenceSamples:
        """Evaluate at times (s) in [0, duration]."""
        t = np.asarray(time, float)
        pos, vel, acc = self.path(t)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        if np.any(speed < MIN_PATH_SPEED):
            j = int(np.argmin(speed))
            raise JetracerError(
                f"reference '{self.name}' stops at t = {t[j]:.3f} s (speed {speed[j]:.2e} m/s), "
                "where its heading is undefined; use a path that keeps moving"
            )
        cross = vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]
        omega = cross / speed**2
        theta = np.arctan2(vel[:, 1], vel[:, 0]) + TWO_PI * self._branch(t, vel)
        return ReferenceSamples(
            time=t,
            state=np.column_stack([pos, theta]),
            speed=speed,
            omega=omega,
            curvature=omega / speed,
            lateral_accel=cross / speed,
            tangential_accel=(vel[:, 0] * acc[:, 0] + vel[:, 1] * acc[:, 1]) / speed,
        )

    def _branch(self, t: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Number of whole turns to add to atan2 at each t so theta is continuous.

        Found on a fine grid (np.unwrap there is safe), then applied to the requested
        times, so coarse grids get the same branch as fine ones.
        """
        fine = np.linspace(0.0, self.duration, _BRANCH_GRID)
        _, vf, _ = self.path(fine)
        raw = np.arctan2(vf[:, 1], vf[:, 0])
        unwrapped = np.unwrap(raw)
        approx = np.interp(t, fine, unwrapped)
        raw_t = np.arctan2(vel[:, 1], vel[:, 0])
        return np.round((approx - raw_t) / TWO_PI)


@dataclass(frozen=True)
class RunUpReference(Reference):
    """A path preceded by a run-up of `run_up` s: the car leaves at rest on a circular arc of
    the path's start curvature kappa_0 and reaches the path's start point, heading and speed
    v_0 at t = run_up, where the path itself begins (its time shifted by run_up).

    Speed over the run-up, x = t / run_up in [0, 1], a cubic Hermite blend:
        v(x) = v_0 (3 x^2 - 2 x^3) + a_0 run_up (x^3 - x^2),
    so v(0) = v'(0) = 0 (a smooth start from rest), v(1) = v_0 and v'(1) = a_0, the path's
    start tangential acceleration: speed and acceleration are continuous at the join, the
    heading and the curvature too (the arc has the path's own curvature, so the steering
    stays at the path's start angle throughout). Peak tangential acceleration 1.5 v_0 / run_up
    for a_0 = 0, lateral acceleration v^2 kappa_0 <= the path's at its start.
    """

    base: Reference | None = None
    run_up: float = 0.0
    start: tuple[float, ...] = ()  # (x0, y0, theta0, v0, a0, kappa0) of the base at t = 0

    def _lead(self, t: np.ndarray):
        """pos, vel, acc (each (n, 2)), speed, theta, omega, a_t over the run-up, t in [0, h]."""
        x0, y0, th0, v0, a0, k0 = self.start
        h = self.run_up
        x = np.clip(np.asarray(t, float) / h, 0.0, 1.0)
        c3 = -2.0 * v0 + a0 * h  # v = v0 (3x^2 - 2x^3) + a0 h (x^3 - x^2) = c2 x^2 + c3 x^3
        c2 = 3.0 * v0 - a0 * h
        v = c2 * x**2 + c3 * x**3
        at = (2.0 * c2 * x + 3.0 * c3 * x**2) / h
        # arc length still to go to the join: D(x) = h int_x^1 v
        dist = h * ((c2 / 3.0) * (1.0 - x**3) + (c3 / 4.0) * (1.0 - x**4))
        th = th0 - k0 * dist
        if abs(k0) > 1e-12:  # back along the arc of curvature k0 from the join
            px = x0 + (np.sin(th) - np.sin(th0)) / k0
            py = y0 - (np.cos(th) - np.cos(th0)) / k0
        else:
            px = x0 - dist * np.cos(th0)
            py = y0 - dist * np.sin(th0)
        ct, st = np.cos(th), np.sin(th)
        pos = np.column_stack([px, py])
        vel = np.column_stack([v * ct, v * st])
        lat = v**2 * k0
        acc = np.column_stack([at * ct - lat * st, at * st + lat * ct])
        return pos, vel, acc, v, th, v * k0, at

    def sample(self, time: np.ndarray) -> ReferenceSamples:
        t = np.asarray(time, float)
        lead = t < self.run_up
        on_path = self.base.sample(np.maximum(t[~lead] - self.run_up, 0.0))
        _, _, _, v, th, w, at = self._lead(t[lead])
        k0 = self.start[5]

        def join(lead_part, path_part):
            out = np.empty((len(t), *np.shape(path_part)[1:]))
            out[lead], out[~lead] = lead_part, path_part
            return out

        pos = self._lead(t[lead])[0]
        return ReferenceSamples(
            time=t,
            state=join(np.column_stack([pos, th]), on_path.state),
            speed=join(v, on_path.speed),
            omega=join(w, on_path.omega),
            curvature=join(np.full(lead.sum(), k0), on_path.curvature),
            lateral_accel=join(v**2 * k0, on_path.lateral_accel),
            tangential_accel=join(at, on_path.tangential_accel),
        )


def with_run_up(ref: Reference, run_up: float) -> Reference:
    """`ref` preceded by a run-up of run_up s from rest (RunUpReference); 0: ref itself."""
    if run_up == 0:
        return ref
    if not (np.isfinite(run_up) and run_up > 0):
        raise JetracerError(f"reference.run_up must be >= 0 s, got {run_up}")
    s0 = ref.sample(np.array([0.0]))
    start = (
        float(s0.state[0, 0]),
        float(s0.state[0, 1]),
        float(s0.state[0, 2]),
        float(s0.speed[0]),
        float(s0.tangential_accel[0]),
        float(s0.curvature[0]),
    )
    v0, a0 = start[3], start[4]
    if a0 * run_up >= 3.0 * v0:
        raise JetracerError(
            f"reference.run_up {run_up} s is too long for a path that accelerates at "
            f"{a0:.3g} m/s^2 from {v0:.3g} m/s at its start (the run-up's speed would go "
            f"negative); use run_up below {3.0 * v0 / a0:.3g} s"
        )

    def path(t):
        t = np.asarray(t, float)
        lead = t < run_up
        pos, vel, acc = (np.empty((len(t), 2)) for _ in range(3))
        p0, v0_, a0_ = ref.path(np.maximum(t[~lead] - run_up, 0.0))
        pos[~lead], vel[~lead], acc[~lead] = p0, v0_, a0_
        lp, lv, la, *_ = RunUpReference._lead(holder, t[lead])
        pos[lead], vel[lead], acc[lead] = lp, lv, la
        return pos, vel, acc

    holder = RunUpReference(ref.name, ref.duration + run_up, path, ref, float(run_up), start)
    return holder


def _check_duration(duration: float) -> float:
    if not (np.isfinite(duration) and duration > 0):
        raise JetracerError(
            f"reference duration must be a positive number of seconds, got {duration}"
        )
    return float(duration)


def ellipse(a: float = 2.0, b: float = 1.0, alpha_deg: float = 25.0, duration: float = TWO_PI):
    """Sec. 5.1: x = a cos s cos al - b sin s sin al, y = a cos s sin al + b sin s cos al,
    s = 2 pi t / T in [0, 2 pi]. Semi-axes a, b in m, rotation al in deg."""
    T = _check_duration(duration)
    if not (a > 0 and b > 0):
        raise JetracerError(f"ellipse semi-axes a, b must be > 0 m, got a={a}, b={b}")
    al = np.deg2rad(alpha_deg)
    k = TWO_PI / T
    ca, sa = np.cos(al), np.sin(al)

    def path(t):
        s = k * t
        c, n = np.cos(s), np.sin(s)
        pos = np.column_stack([a * c * ca - b * n * sa, a * c * sa + b * n * ca])
        vel = k * np.column_stack([-a * n * ca - b * c * sa, -a * n * sa + b * c * ca])
        acc = -(k**2) * pos
        return pos, vel, acc

    return Reference("ellipse", T, path)


def lissajous(a: float = 1.0, b: float = 2.0, delta: float = np.pi / 2, duration: float = TWO_PI):
    """Sec. 5.2: x = a sin(a s + delta), y = b sin(b s), s = 2 pi t / T in [0, 2 pi].
    a, b are both amplitudes (m) and frequencies (1/rad), as in the paper."""
    T = _check_duration(duration)
    if not (a > 0 and b > 0):
        raise JetracerError(f"lissajous a, b must be > 0, got a={a}, b={b}")
    k = TWO_PI / T

    def path(t):
        s = k * t
        pos = np.column_stack([a * np.sin(a * s + delta), b * np.sin(b * s)])
        vel = k * np.column_stack([a * a * np.cos(a * s + delta), b * b * np.cos(b * s)])
        acc = -(k**2) * np.column_stack([a**3 * np.sin(a * s + delta), b**3 * np.sin(b * s)])
        return pos, vel, acc

    return Reference("lissajous", T, path)


def u_shape(duration: float = 20.0):
    """Sec. 6.2 (signs reconstructed, docs/theory.md §7): x(s) = -0.5 (4 (s - 0.5))^2 + 2,
    y(s) = 2 / (1 + exp(-10 (s - 0.5))), s = t / T in [0, 1]. About 5.1 m long."""
    T = _check_duration(duration)
    k = 1.0 / T

    def path(t):
        s = k * t
        q = s - 0.5
        ex = np.exp(-10.0 * q)
        sig = 1.0 / (1.0 + ex)
        dsig = 10.0 * sig * (1.0 - sig)
        ddsig = 10.0 * dsig * (1.0 - 2.0 * sig)
        pos = np.column_stack([2.0 - 8.0 * q**2, 2.0 * sig])
        vel = k * np.column_stack([-16.0 * q, 2.0 * dsig])
        acc = k**2 * np.column_stack([np.full_like(q, -16.0), 2.0 * ddsig])
        return pos, vel, acc

    return Reference("u_shape", T, path)


WAYPOINT_MAX = 1e4  # m and s: the largest coordinate or time of a waypoint file
WAYPOINT_ROWS = 100_000  # most rows of a waypoint file


def waypoints(file: str | Path, duration: float | None = None):
    """A user path from a CSV of waypoints: columns (x, y) or (t, x, y), with or without a
    header row. Interpolated by a C2 cubic spline; without t the points are spaced by chord
    length and driven at constant parameter speed over `duration` (s)."""
    path_ = Path(file)
    if not path_.is_file():
        raise JetracerError(f"waypoint file {path_} not found; give a CSV of x,y or t,x,y rows")
    rows: list[list[float]] = []
    try:
        with path_.open(newline="") as fh:
            for n, row in enumerate(csv.reader(fh), start=1):
                if not row or all(not c.strip() for c in row):
                    continue
                try:
                    values = [float(c) for c in row]
                except ValueError:
                    if n == 1 and not rows:
                        continue  # header row
                    raise JetracerError(
                        f"{path_}:{n}: waypoint row {row} is not numeric; use x,y or t,x,y"
                    ) from None
                if not all(math.isfinite(v) and abs(v) <= WAYPOINT_MAX for v in values):
                    raise JetracerError(
                        f"{path_}:{n}: waypoint row {row} must hold finite numbers of at most "
                        f"{WAYPOINT_MAX:g} (m, s)"
                    )
                rows.append(values)
                if len(rows) > WAYPOINT_ROWS:
                    raise JetracerError(f"{path_}: more than {WAYPOINT_ROWS} waypoint rows")
    except UnicodeDecodeError:
        raise JetracerError(f"{path_} is not a UTF-8 text file of x,y or t,x,y rows") from None
    except csv.Error as exc:
        raise JetracerError(f"{path_} is not a CSV file: {exc}") from None
    if len(rows) < 4 or len({len(r) for r in rows}) != 1 or len(rows[0]) not in (2, 3):
        raise JetracerError(
            f"{path_}: need at least 4 rows of 2 (x,y) or 3 (t,x,y) numbers, all the same width"
        )
    arr = np.array(rows)
    if arr.shape[1] == 3:
        tt, xy = arr[:, 0] - arr[0, 0], arr[:, 1:]
        if np.any(np.diff(tt) <= 0):
            raise JetracerError(f"{path_}: the t column must increase strictly")
        if duration is not None and abs(duration - tt[-1]) > 1e-9:
            raise JetracerError(
                f"{path_} has a t column ending at {tt[-1]} s but duration = {duration}; "
                "drop one of them"
            )
        T = float(tt[-1])
    else:
        xy = arr
        if duration is None:
            raise JetracerError(f"{path_} has no t column: set reference.duration (s)")
        T = _check_duration(duration)
        chord = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
        if np.any(np.diff(chord) <= 0):
            raise JetracerError(f"{path_}: consecutive waypoints must differ")
        tt = chord / chord[-1] * T
    from scipy.interpolate import CubicSpline  # here: importing this module stays cheap

    spline = CubicSpline(tt, xy, bc_type="natural")
    d1, d2 = spline.derivative(1), spline.derivative(2)

    def path(t):
        return spline(t), d1(t), d2(t)

    return Reference("waypoints", T, path)


def time_grid(duration: float, dt: float) -> np.ndarray:
    """Uniform grid t_j = j dt on [0, T]; T must be a whole number of periods (to 1e-6 dt)."""
    n = duration / dt
    steps = int(round(n))
    if steps < 2:
        raise JetracerError(f"duration {duration} s is shorter than two control periods of {dt} s")
    if abs(n - steps) > 1e-6 * max(1.0, n):
        # Not a whole number of periods: the grid ends at the last whole period.
        steps = int(np.floor(n))
    return np.arange(steps + 1) * dt


def build_reference(cfg) -> Reference:
    """The Reference a [reference] config section describes (see sim.scenario.config)."""
    if cfg.kind == "ellipse":
        return ellipse(cfg.a, cfg.b, cfg.alpha_deg, cfg.duration)
    if cfg.kind == "lissajous":
        return lissajous(cfg.a, cfg.b, cfg.delta, cfg.duration)
    if cfg.kind == "u_shape":
        return u_shape(cfg.duration)
    if cfg.kind == "waypoints":
        return waypoints(cfg.file, cfg.duration)
    raise JetracerError(f"unknown reference kind '{cfg.kind}'")


def path_length(ref: Reference, samples: int = 20001) -> float:
    """Arc length of the path, m (trapezoidal on the speed)."""
    t = np.linspace(0.0, ref.duration, samples)
    _, vel, _ = ref.path(t)
    return float(np.trapezoid(np.hypot(vel[:, 0], vel[:, 1]), t))


def first_input(cfg_init, ref: ReferenceSamples) -> np.ndarray:
    """u_1 on the grid (S, 2) from an [initial_input] config section (resolved)."""
    if cfg_init.from_reference:
        return ref.inputs.copy()
    u = np.empty((len(ref.time), 2))
    u[:, 0] = cfg_init.v
    u[:, 1] = cfg_init.omega
    if cfg_init.omega_flip_at is not None:
        u[ref.time >= cfg_init.omega_flip_at, 1] *= -1.0
    return u
