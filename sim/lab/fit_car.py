"""A twin of the user's car: fit the MuJoCo car's physical parameters to logged trials
(`jetracer-ilc fit-car`).

Each logged trial is a camera log (t, x, y, theta: sim.lab.robot_loop.load_log; frames may be
missing, theta wrapped) of a schedule played open loop from rest (sim.run.schedule's CSV). The
MuJoCo car plays the same schedule from the log's start pose, and the car's parameters
minimise the weighted pose error at the log's frames (scipy.optimize.least_squares, trust
region, Jacobian by central differences of whole simulated trials):

    r = [(x_sim - x_log) / SIGMA_XY, (y_sim - y_log) / SIGMA_XY, wrap(th_sim - th_log) / SIGMA_TH]

SIGMA_XY = 2 mm and SIGMA_TH = 0.01 rad weigh metres against radians as a camera of that
noise does. Besides the car, each trial has its start pose offset (dx, dy, dtheta: the car
placed on the floor is not exactly the log's first frame): a rigid motion of the simulated
path (the floor is flat and uniform, so the MuJoCo trial moved by it is the trial started
there), applied after the simulation with its exact derivative, so it costs no trials.

What the poses can tell apart: the speed lag tau_v ~ m r^2 / (2 motor_kv) depends on chassis
mass and motor gain only through their ratio, the steering lag on servo_damping / servo_kp
only, so of each pair one is fitted (motor_kv, servo_damping) and the other held at the
model's value; steering_trim is fitted; tyre_friction only where the logs reach the grip
limit. Whether they do is decided from the data: at the solution, cov = s^2 (J'J)^-1 (s^2
the residual variance, J the weighted Jacobian); a parameter whose standard error exceeds
HOLD_FRACTION of its scale (its value; for the trim, TRIM_SCALE), or whose correlation with
another fitted parameter exceeds MAX_CORRELATION, is held at the model's value (the worst
one first) and the fit repeated; the report says which were held and why.

How many logged seconds reach a target standard error: logs like the fitted ones, added,
each add the same information J'J, so s.e. ~ T^-1/2 in the logged seconds T
(SECONDS_EXPONENT, measured by bench/fit_car_seconds.py); the report gives T (s.e. /
target)^2 per fitted key, the target given (--target) or the one at which the key alone
moves the poses on the logs by TARGET_SHIFT (1 cm) RMS. Beside each standard error, the
Newey-West one (newey_west_cov): residuals correlated along a log widen it; neither holds
the bias of what the model cannot be (the held mass).

Axes: frames (N,) of a log; fitted parameters (P,) in FITTED order, then 3 per trial.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ilc.errors import JetracerError

# m and rad, the camera noise the residual is weighed by: ellipse_camera's allowance for a
# real camera, about 5x the ArUco logger's 0.37 mm / 0.0018 rad RMS on ideal rendered
# frames (bench/logger_accuracy.py, docs/lab_programs.md); an allowance, not a measurement
SIGMA_XY = 0.002
SIGMA_TH = 0.01
#: the car keys the fit may change, in order; the others keep the scenario's / model's value
FITTED = ("motor_kv", "servo_damping", "steering_trim", "tyre_friction")
#: why the partner of each pair is held: the poses see only the ratio
PAIRED = {
    "chassis_mass": "the speed lag sees only m / motor_kv: motor_kv is fitted for both",
    "servo_kp": "the steering lag sees only servo_damping / servo_kp: servo_damping is fitted",
}
HOLD_FRACTION = 0.25  # a parameter with a standard error above this x its scale is held
MAX_CORRELATION = 0.99  # ... or with |correlation| above this with another fitted one
TRIM_SCALE = 0.02  # rad, the trim's scale (it may be 0): held if its s.e. > 5 mrad
#: scaled parameter z: value = z * unit (unit = the model's value; for the trim 0.01 rad)
TRIM_UNIT = 0.01
#: bounds of z (x the model's value; the trim in units of TRIM_UNIT: +-0.2 rad)
Z_BOUNDS = {
    "motor_kv": (0.2, 5.0),
    "servo_damping": (0.02, 20.0),
    "steering_trim": (-20.0, 20.0),
    "tyre_friction": (0.05, 5.0),
}
#: m, a trial's residual RMS position above which the report warns (17 x the camera noise's
#: sqrt(2) x 2 mm): the twin does not explain that log (a log paired with the wrong schedule)
POOR_FIT = 0.05
MAX_ITERATIONS = 30  # trust-region steps per fit (each one Jacobian: 2 trials per key)
FD_STEP = 1e-2  # central-difference step in z (1 % of a gain, 0.1 mrad of trim)
POSE_UNIT = (0.01, 0.01, 0.01)  # m, m, rad: scale of the start-pose offsets
#: b of s.e. ~ T^-b, T the logged seconds, when more logs like the fitted ones are added:
#: each adds the same information J'J (independent camera noise), so b = 1/2 (measured
#: 0.50-0.52: bench/fit_car_seconds.py, docs/robot_loop.md "Seconds of logs per parameter")
SECONDS_EXPONENT = 0.5
#: m, the default target: the standard error at which the parameter alone moves the twin's
#: poses on the fitted logs by 1 cm RMS beyond what their start poses absorb (a third of
#: issue 24's 3 cm for a twin's prediction)
TARGET_SHIFT = 0.01


@dataclasses.dataclass(frozen=True)
class LoggedTrial:
    """One logged trial: its camera frames inside the played trial, t (N,) s, pose (N, 3)
    [x, y, theta] (theta unwrapped), the schedule held on the plant's grid time (S,), u
    (S, 2) [v, omega], and where they came from."""

    log: Path
    schedule: Path
    t: np.ndarray
    pose: np.ndarray
    time: np.ndarray
    u: np.ndarray

    @property
    def start(self) -> np.ndarray:
        """The log's pose at t = 0 (linear between its first frames), [x, y, theta]."""
        return np.array([np.interp(0.0, self.t, self.pose[:, i]) for i in range(3)])

    @property
    def seconds(self) -> float:
        """The trial's logged duration (s): its grid's 0..T."""
        return float(self.time[-1] - self.time[0])


def truncated(trial: LoggedTrial, seconds: float) -> LoggedTrial:
    """The trial's first `seconds` (whole control periods): its grid, schedule and frames up
    to there, as a log that stopped then (for SECONDS_EXPONENT's study)."""
    n = int(np.searchsorted(trial.time, trial.time[0] + seconds + 1e-9, side="right"))
    if n < 2 or n > len(trial.time):
        raise ValueError(f"cannot cut a {trial.seconds:.2f} s trial to {seconds} s")
    keep = trial.t <= trial.time[n - 1] + 1e-9
    return dataclasses.replace(
        trial, t=trial.t[keep], pose=trial.pose[keep], time=trial.time[:n], u=trial.u[:n]
    )


def camera_log(
    scenario, time: np.ndarray, u: np.ndarray, start: np.ndarray, trial: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """A simulated log of a car that stands in for the user's: the scenario's car (its
    plant.car keys) plays the inputs u (S, 2) [v, omega] held on the grid `time` (S,) from
    rest at `start`, seen by the camera of its [measurement] keys (sim.robots.measurement; noise
    seeded by scenario.seed and `trial`, lost frames left out, theta as the tracker reports
    it). Returns the frames that arrived: t (N,) s and pose (N, 3). Needs
    measurement.enabled, latency 0 (a lab's tracker stamps the capture time) and frames on
    the control grid."""
    from sim.run import build

    mc = scenario.measurement
    period = float(time[1] - time[0])
    if not mc.enabled or mc.latency != 0.0 or abs(mc.period - period) > 1e-9:
        raise JetracerError(
            "camera_log needs measurement.enabled = true, measurement.latency = 0 and "
            f"measurement.period = the control period ({period:g} s)"
        )
    plant = build.plant(scenario)
    steps = [plant.reset(np.asarray(start, float), trial)]
    for j in range(len(time) - 1):
        steps.append(plant.step(np.asarray(u[j], float)))
        if steps[-1].failed:
            raise JetracerError(f"the stand-in car failed at t = {time[j + 1]:.2f} s")
    seen = np.array([s.extras["camera_frame"] == 1.0 for s in steps])
    pose = np.array([s.extras["camera_pose"] for s in steps])
    return np.asarray(time, float)[seen], pose[seen]


def load_trial(
    log: Path, schedule: Path, control_period: float, wheelbase: float, max_gap: float = 0.3
) -> LoggedTrial:
    """A log and the schedule it played; the log must cover the trial (sim.lab.robot_loop's
    checks: no gap over max_gap s, both ends covered)."""
    from sim.lab.robot_loop import load_log, played_input, resample_log
    from sim.run.schedule import load_schedule
    from sim.scenario.references import time_grid

    sched = load_schedule(schedule)
    period = float(sched.time[-1] - sched.time[-2])
    duration = float(sched.time[-1]) + period
    time = time_grid(round(duration / control_period) * control_period, control_period)
    u = played_input(sched, time, wheelbase, str(schedule))
    t_log, pose_log = load_log(log)
    resample_log(t_log, pose_log, time, float(pose_log[0, 2]), max_gap, f"trial log {log}")
    inside = (t_log >= 0.0) & (t_log <= time[-1])
    pose = pose_log.copy()
    pose[:, 2] = np.unwrap(pose[:, 2])
    return LoggedTrial(Path(log), Path(schedule), t_log[inside], pose[inside], time, u)


class CarModel:
    """The scenario's MuJoCo car with some keys changed: plays a trial's schedule."""

    def __init__(self, scenario) -> None:
        from sim.robots import robot
        from sim.robots.jetracer.plant import MujocoPlant
        from sim.run import build

        if not robot(scenario.plant.kind).fitted:  # sim/robots: the car fit-car fits
            raise JetracerError(
                f"scenario {scenario.name} has plant.kind = {scenario.plant.kind!r}: the twin "
                "is the MuJoCo car; give a MuJoCo scenario (e.g. ellipse_robot)"
            )
        self.vehicle = scenario.vehicle
        self.params = build.plant_params(scenario)
        self.tyre = scenario.tyre
        self.base = self.params.car.given if self.params.car is not None else {}
        self._plant = MujocoPlant
        nominal = MujocoPlant(self.vehicle, self.params, self.tyre)
        #: every car key as the scenario's car has it (model file's values where not set)
        self.values = dataclasses.asdict(nominal.car)
        self.control_period = nominal.control_period
        self.simulations = 0

    def car(self, changes: dict[str, float]) -> dict[str, float]:
        """The car keys of the scenario's car with `changes` (what a car file holds)."""
        return {**self.base, **{k: float(v) for k, v in changes.items()}}

    def play(self, trial: LoggedTrial, changes: dict[str, float]) -> np.ndarray:
        """Poses (S, 3) of the car with `changes` playing the trial's schedule from rest at
        the log's start pose; a failed trial (the car flipped) holds its last pose."""
        from ilc.update import FeedforwardController
        from sim.robots.params import CarParams

        params = dataclasses.replace(self.params, car=CarParams(**self.car(changes)))
        plant = self._plant(self.vehicle, params, self.tyre)
        played = plant.play(FeedforwardController(trial.time, trial.u), trial.time, trial.start, 1)
        self.simulations += 1
        pose = np.asarray(played.pose, float)
        if len(pose) < len(trial.time):
            pose = np.vstack([pose, np.repeat(pose[-1:], len(trial.time) - len(pose), axis=0)])
        return pose


def _at_frames(trial: LoggedTrial, pose: np.ndarray) -> np.ndarray:
    """The simulated poses (S, 3) at the log's frame times (N, 3), linear between samples."""
    return np.column_stack([np.interp(trial.t, trial.time, pose[:, i]) for i in range(3)])


def _moved(trial: LoggedTrial, sim: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, ...]:
    """The simulated frames moved rigidly by offset (dx, dy, dth) about the start pose, and
    the derivatives of x, y w.r.t. dth (N,) each."""
    x0, y0, _ = trial.start
    dx, dy, dth = offset
    c, s = math.cos(dth), math.sin(dth)
    px, py = sim[:, 0] - x0, sim[:, 1] - y0
    moved = np.column_stack([x0 + dx + c * px - s * py, y0 + dy + s * px + c * py, sim[:, 2] + dth])
    return moved, -s * px - c * py, c * px - s * py


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def pose_errors(trial: LoggedTrial, frames: np.ndarray) -> tuple[float, float]:
    """RMS position error (m) and RMS heading error (rad) of poses at the log's frames."""
    d = frames - trial.pose
    return (
        float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))),
        float(np.sqrt(np.mean(_wrap(d[:, 2]) ** 2))),
    )


@dataclasses.dataclass(frozen=True)
class Estimate:
    """One car key: its value, standard error (nan where held) and whether it was fitted."""

    key: str
    value: float
    stderr: float
    fitted: bool
    why: str
    #: the Newey-West standard error (residuals correlated along each log; nan where held)
    stderr_nw: float = math.nan


@dataclasses.dataclass(frozen=True)
class FitResult:
    """A fitted twin: the estimates (FITTED order), the car keys to write, the correlation
    matrix of the fitted ones, per-trial RMS errors (position m, heading rad), the holdout's
    (None without one), the simulations run, the wall time (s) and whether the last fit
    met its tolerances within MAX_ITERATIONS."""

    estimates: tuple[Estimate, ...]
    car: dict[str, float]
    correlation: np.ndarray
    fitted_keys: tuple[str, ...]
    residuals: tuple[tuple[float, float], ...]
    residual_sigma: float
    holdout: dict[str, float] | None
    simulations: int
    wall_time: float
    held_pairs: dict[str, str]
    converged: bool = True
    #: s, the logged seconds fitted (sum of the trials' durations)
    seconds: float = 0.0
    #: per fitted key: (target standard error, where it came from: "--target" or the
    #: TARGET_SHIFT rule)
    targets: dict[str, tuple[float, str]] = dataclasses.field(default_factory=dict)

    def seconds_for(self, key: str) -> float:
        """The logged seconds that bring the key's standard error to its target, with more
        logs like these (s.e. ~ T^-SECONDS_EXPONENT); nan if the key was held."""
        e, (target, _) = self.estimate(key), self.targets.get(key, (math.nan, ""))
        if not e.fitted or not math.isfinite(e.stderr) or not target > 0:
            return math.nan
        return self.seconds * (e.stderr / target) ** (1.0 / SECONDS_EXPONENT)

    def estimate(self, key: str) -> Estimate:
        return next(e for e in self.estimates if e.key == key)


class _Problem:
    """The least-squares problem over the keys `keys` (scaled z) and each trial's start
    offsets; simulations cached by z."""

    def __init__(self, model: CarModel, trials: Sequence[LoggedTrial], keys: Sequence[str]):
        self.model, self.trials, self.keys = model, list(trials), tuple(keys)
        self.unit = np.array([TRIM_UNIT if k == "steering_trim" else model.values[k] for k in keys])
        self._cache: dict[bytes, list[np.ndarray]] = {}

    def changes(self, z: np.ndarray) -> dict[str, float]:
        return dict(zip(self.keys, (z * self.unit).tolist(), strict=True))

    def sims(self, z: np.ndarray) -> list[np.ndarray]:
        key = np.asarray(z, float).tobytes()
        if key not in self._cache:
            ch = self.changes(z)
            self._cache[key] = [_at_frames(tr, self.model.play(tr, ch)) for tr in self.trials]
            if len(self._cache) > 64:
                self._cache.pop(next(iter(self._cache)))
        return self._cache[key]

    def split(self, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        p = len(self.keys)
        offs = [x[p + 3 * i : p + 3 * i + 3] * POSE_UNIT for i in range(len(self.trials))]
        return x[:p], offs

    def residual(self, x: np.ndarray) -> np.ndarray:
        z, offs = self.split(x)
        out = []
        for tr, sim, off in zip(self.trials, self.sims(z), offs, strict=True):
            moved, _, _ = _moved(tr, sim, off)
            d = moved - tr.pose
            out.append(np.column_stack([d[:, :2] / SIGMA_XY, _wrap(d[:, 2]) / SIGMA_TH]).ravel())
        return np.concatenate(out)

    def jacobian(self, x: np.ndarray, step: float = FD_STEP) -> np.ndarray:
        z, offs = self.split(x)
        p = len(self.keys)
        cols = []
        for i in range(p):
            zp, zm = z.copy(), z.copy()
            zp[i] += step
            zm[i] -= step
            xp, xm = x.copy(), x.copy()
            xp[:p], xm[:p] = zp, zm
            cols.append((self.residual(xp) - self.residual(xm)) / (2 * step))
        n_rows = [3 * len(tr.t) for tr in self.trials]
        J = np.zeros((sum(n_rows), p + 3 * len(self.trials)))
        if p:
            J[:, :p] = np.column_stack(cols)
        row = 0
        for i, (tr, sim, off) in enumerate(zip(self.trials, self.sims(z), offs, strict=True)):
            _, dxdth, dydth = _moved(tr, sim, off)
            n = len(tr.t)
            c = p + 3 * i
            block = np.zeros((n, 3, 3))
            block[:, 0, 0] = POSE_UNIT[0] / SIGMA_XY
            block[:, 1, 1] = POSE_UNIT[1] / SIGMA_XY
            block[:, 0, 2] = dxdth * POSE_UNIT[2] / SIGMA_XY
            block[:, 1, 2] = dydth * POSE_UNIT[2] / SIGMA_XY
            block[:, 2, 2] = POSE_UNIT[2] / SIGMA_TH
            J[row : row + 3 * n, c : c + 3] = block.reshape(3 * n, 3)
            row += 3 * n
        return J


def _covariance(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, float]:
    """cov = s^2 (J'J)^-1 by the SVD of J, s^2 = r'r / (rows - columns). A direction J does
    not see (singular value below 1e-10 of the largest) has infinite variance: the
    parameters with weight in it get an infinite variance, the rest the pseudo-inverse's."""
    dof = max(J.shape[0] - J.shape[1], 1)
    s2 = float(r @ r) / dof
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    seen = sv > 1e-10 * sv.max()
    cov = (vt[seen].T / sv[seen] ** 2) @ vt[seen]
    blind = np.any(np.abs(vt[~seen]) > 1e-6, axis=0)
    cov[blind, :] = cov[:, blind] = np.nan
    cov[blind, blind] = np.inf
    return s2 * cov, s2


def newey_west_cov(
    J: np.ndarray, r: np.ndarray, blocks: Sequence[int], rows_per_frame: int = 3
) -> np.ndarray:
    """The Newey-West (1987) covariance of least-squares estimates, (J'J)^-1 S (J'J)^-1,
    for residuals correlated in time: S = sum over the logs (`blocks`: each log's number of
    frames, in J's row order) of G_0 + sum_{l=1..L} (1 - l / (L + 1)) (G_l + G_l'), G_l =
    sum_t g_t g_{t-l}', g_t = J_t' r_t the score of frame t (its rows_per_frame rows); L =
    floor(4 (N / 100)^(2/9)) per log of N frames (Newey and West 1994's rule). Where the
    residuals are uncorrelated it is s^2 (J'J)^-1 up to sampling (s^2 = r'r / rows)."""
    p = J.shape[1]
    S = np.zeros((p, p))
    row = 0
    for n in blocks:
        rows = slice(row, row + rows_per_frame * n)
        g = (J[rows] * r[rows, None]).reshape(n, rows_per_frame, p).sum(axis=1)
        lags = int(math.floor(4.0 * (n / 100.0) ** (2.0 / 9.0)))
        S += g.T @ g
        for lag in range(1, min(lags, n - 1) + 1):
            G = g[lag:].T @ g[:-lag]
            S += (1.0 - lag / (lags + 1.0)) * (G + G.T)
        row += rows_per_frame * n
    inv = np.linalg.pinv(J.T @ J)
    return inv @ S @ inv


def _verdict(
    keys: Sequence[str],
    z: np.ndarray,
    unit: np.ndarray,
    J: np.ndarray,
    r: np.ndarray,
    noise_only: bool = False,
) -> tuple[np.ndarray, np.ndarray, int | None, str, float]:
    """Standard errors (P,) (the keys' units) and correlations (P, P) of the fitted keys at
    scaled values z (value = z * unit; J is w.r.t. z and the start offsets), the index of the
    one to hold (None: all resolved) and why, and s^2. noise_only: s^2 = 1, the camera's
    noise alone (the residual is weighed by it)."""
    cov, s2 = _covariance(J, r)
    if noise_only:
        cov, s2 = cov / s2, 1.0
    p = len(keys)
    var = np.diag(cov)[:p]
    se = np.sqrt(var) * unit
    values = z * unit
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov[:p, :p] / np.sqrt(np.outer(var, var))
    scale = np.array(
        [TRIM_SCALE if k == "steering_trim" else abs(v) for k, v in zip(keys, values, strict=True)]
    )
    ratio = np.where(np.isfinite(se), se / scale, np.inf)
    if p and ratio.max() > HOLD_FRACTION:
        w = int(np.argmax(ratio))
        if not np.isfinite(se[w]):
            return se, corr, w, "the logged poses do not depend on it at its start value", s2
        where = "at the model's value, from the camera noise alone" if noise_only else ""
        why = f"standard error {se[w]:.3g} > {HOLD_FRACTION:g} x {scale[w]:.3g} {where}"
        return se, corr, w, why.strip(), s2
    if p > 1:
        off = np.abs(np.nan_to_num(corr, nan=1.0)) - np.eye(p)
        if off.max() > MAX_CORRELATION:
            i, j = np.unravel_index(int(np.argmax(off)), off.shape)
            w = int(i if ratio[i] >= ratio[j] else j)
            other = keys[int(j if w == i else i)]
            return (
                se,
                corr,
                w,
                f"correlation {off[i, j]:.3f} with {other} (> {MAX_CORRELATION})",
                s2,
            )
    return se, corr, None, "", s2


def _shift_targets(prob: _Problem, J: np.ndarray) -> np.ndarray:
    """Per fitted key (P,): the change of its value that moves the simulated poses at the
    logs' frames by TARGET_SHIFT RMS (position), net of what each trial's start offset
    absorbs (its column projected off that trial's 3 offset columns)."""
    p = len(prob.keys)
    out = np.full(p, np.inf)
    blocks, row = [], 0
    for i, tr in enumerate(prob.trials):
        blocks.append((slice(row, row + 3 * len(tr.t)), slice(p + 3 * i, p + 3 * i + 3)))
        row += 3 * len(tr.t)
    frames = sum(len(tr.t) for tr in prob.trials)
    for k in range(p):
        sq = 0.0
        for rows, offs in blocks:
            col, A = J[rows, k], J[rows, offs]
            left = col - A @ np.linalg.lstsq(A, col, rcond=None)[0]
            pos = left.reshape(-1, 3)[:, :2] * SIGMA_XY / prob.unit[k]  # m per unit value
            sq += float(np.sum(pos**2))
        rms = math.sqrt(sq / frames)
        if rms > 0:
            out[k] = TARGET_SHIFT / rms
    return out


def noise_stderr(
    scenario, trials: Sequence[LoggedTrial], values: dict[str, float], step: float = FD_STEP
) -> dict[str, float]:
    """The standard errors the camera's noise alone leaves (s = 1: the screen's) on the keys
    of `values` (car key -> value) at those values, the start offsets zero, with the
    Jacobian's central-difference step `step` (in the scaled z: a share of the model's
    value, TRIM_UNIT for the trim): how the s.e. depends on where and how J is taken."""
    model = CarModel(scenario)
    keys = [k for k in FITTED if k in values]
    prob = _Problem(model, trials, keys)
    z = np.array([values[k] for k in keys]) / prob.unit
    x = np.r_[z, np.zeros(3 * len(trials))]
    se = _verdict(keys, z, prob.unit, prob.jacobian(x, step), prob.residual(x), True)[0]
    return dict(zip(keys, se.tolist(), strict=True))


def parse_targets(items: Sequence[str]) -> dict[str, float]:
    """`--target KEY=SE` items -> {key: standard error}; KEY one of FITTED, SE > 0 in the
    key's unit."""
    out: dict[str, float] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip().removeprefix("plant.car.")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not sep or key not in FITTED or not (math.isfinite(value) and value > 0):
            raise JetracerError(
                f"--target {item!r}: give KEY=SE, KEY one of {', '.join(FITTED)} and SE > 0 "
                "in its unit (e.g. --target steering_trim=0.001)"
            )
        out[key] = value
    return out


def fit_car(
    scenario,
    trials: Sequence[LoggedTrial],
    holdout: LoggedTrial | None = None,
    candidates: Sequence[str] = FITTED,
    targets: dict[str, float] | None = None,
) -> FitResult:
    """Fit `candidates` (car keys, FITTED order) of the scenario's MuJoCo car to the logged
    trials; hold the ones the data cannot resolve (module docstring) and predict the
    holdout. targets: standard errors to reach per key (default: the TARGET_SHIFT rule);
    the result says how many logged seconds reach them (FitResult.seconds_for)."""
    from scipy.optimize import least_squares

    t0 = _time.perf_counter()
    model = CarModel(scenario)
    keys = [k for k in FITTED if k in candidates]
    held: dict[str, str] = {}
    z0 = {k: (model.values[k] / TRIM_UNIT if k == "steering_trim" else 1.0) for k in keys}
    # Screen at the start: columns whose standard error the camera's noise alone (s = 1 in
    # the weighted residual) leaves above HOLD_FRACTION of the scale are held before the
    # fit (a flat direction only makes the trust region wander); J is computed once.
    prob = _Problem(model, trials, keys)
    x0 = np.r_[[z0[k] for k in keys], np.zeros(3 * len(trials))]
    J0, r0 = prob.jacobian(x0), prob.residual(x0)
    cols = list(range(len(keys)))
    while cols:
        sub = cols + list(range(len(keys), J0.shape[1]))
        sel = [keys[i] for i in cols]
        verdict = _verdict(sel, x0[cols], prob.unit[cols], J0[:, sub], r0, noise_only=True)
        if verdict[2] is None:
            break
        held[sel[verdict[2]]] = verdict[3]
        cols.pop(verdict[2])
    keys = [keys[i] for i in cols]
    while True:
        prob = _Problem(model, trials, keys)
        p = len(keys)
        x0 = np.r_[[z0[k] for k in keys], np.zeros(3 * len(trials))]
        lo = np.r_[[Z_BOUNDS[k][0] for k in keys], np.full(3 * len(trials), -np.inf)]
        hi = np.r_[[Z_BOUNDS[k][1] for k in keys], np.full(3 * len(trials), np.inf)]
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        sol = least_squares(
            prob.residual, x0, jac=prob.jacobian, bounds=(lo, hi), method="trf",
            x_scale=1.0, xtol=1e-4, ftol=1e-6, max_nfev=MAX_ITERATIONS,
        )  # fmt: skip
        z = sol.x[:p]
        J = prob.jacobian(sol.x)
        se, corr, worst, why, s2 = _verdict(keys, z, prob.unit, J, sol.fun)
        if worst is None:
            break
        held[keys[worst]] = why
        z0 = {k: float(zi) for k, zi in zip(keys, z, strict=True) if k != keys[worst]}
        keys = [k for k in keys if k != keys[worst]]
    changes = prob.changes(z)
    residuals = []
    z_, offs = prob.split(sol.x)
    for tr, sim, off in zip(trials, prob.sims(z_), offs, strict=True):
        residuals.append(pose_errors(tr, _moved(tr, sim, off)[0]))
    estimates = []
    fitted_se = dict(zip(keys, se.tolist(), strict=True))
    nw = newey_west_cov(J, sol.fun, [len(tr.t) for tr in trials])
    nw_se = dict(zip(keys, (np.sqrt(np.diag(nw))[: len(keys)] * prob.unit).tolist(), strict=True))
    for k in FITTED:
        if k in changes:
            estimates.append(Estimate(k, changes[k], fitted_se[k], True, "", nw_se[k]))
        else:
            why = held.get(k, "not a candidate of this fit")
            estimates.append(Estimate(k, float(model.values[k]), math.nan, False, why))
    pred = predict(model, changes, holdout) if holdout is not None else None
    shift = _shift_targets(prob, J) if keys else np.zeros(0)
    goals = {
        k: ((targets[k], "--target") if targets and k in targets else (float(g), "1 cm"))
        for k, g in zip(keys, shift, strict=True)
    }
    goals.update({k: (v, "--target") for k, v in (targets or {}).items() if k not in goals})
    return FitResult(
        estimates=tuple(estimates),
        car=model.car(changes),
        correlation=corr,
        fitted_keys=tuple(keys),
        residuals=tuple(residuals),
        residual_sigma=math.sqrt(s2),
        holdout=pred,
        simulations=model.simulations,
        wall_time=_time.perf_counter() - t0,
        held_pairs=dict(PAIRED),
        converged=bool(sol.status > 0),
        seconds=float(sum(tr.seconds for tr in trials)),
        targets=goals,
    )


def predict(model: CarModel, changes: dict[str, float], trial: LoggedTrial) -> dict[str, float]:
    """The twin's error on a trial it was not fitted to: RMS position (m) and heading (rad)
    error from the log's start frame as it is, and with only the start pose fitted (3
    numbers, the car fixed: where the car was put on the floor is not the car)."""
    from scipy.optimize import least_squares

    sim = _at_frames(trial, model.play(trial, changes))

    def res(off: np.ndarray) -> np.ndarray:
        d = _moved(trial, sim, off * POSE_UNIT)[0] - trial.pose
        return np.column_stack([d[:, :2] / SIGMA_XY, _wrap(d[:, 2]) / SIGMA_TH]).ravel()

    off = least_squares(res, np.zeros(3), method="lm").x * POSE_UNIT
    raw = pose_errors(trial, sim)
    aligned = pose_errors(trial, _moved(trial, sim, off)[0])
    return {
        "position_rms": aligned[0],
        "heading_rms": aligned[1],
        "position_rms_log_start": raw[0],
        "heading_rms_log_start": raw[1],
    }


def car_toml(result: FitResult, command: str) -> str:
    """The car file: the plant.car keys of the twin (those of the scenario's car, the fitted
    ones replaced), with the fit's report as comments."""
    lines = [
        "# A twin of a logged car: jetracer-ilc fit-car (sim/lab/fit_car.py).",
        f"# {command}",
        '# Use: --set plant.car="THIS_FILE" (or plant.car = "THIS_FILE" in a scenario).',
        "# Estimates (value +- standard error; held keys keep the model's value):",
    ]
    lines += ["# " + ln.strip() for ln in summary_lines(result)]
    lines += [f"{k} = {v!r}" for k, v in result.car.items()]
    return "\n".join(lines) + "\n"


def summary_lines(result: FitResult) -> list[str]:
    """The fit's report: printed by the command, and the car file's comment (car_toml)."""
    out = []
    for e in result.estimates:
        if e.fitted:
            out.append(f"  {e.key:14s} {e.value:.6g} +- {e.stderr:.2g}")
        else:
            out.append(f"  {e.key:14s} held at {e.value:.6g} ({e.why})")
    for k, why in result.held_pairs.items():
        out.append(f"  {k:14s} held: {why}")
    for i, (pos, th) in enumerate(result.residuals, 1):
        out.append(f"  fit residual, trial {i}: {100 * pos:.2f} cm RMS position, {th:.4f} rad")
    if result.holdout is not None:
        h = result.holdout
        out.append(
            f"  held-out trial: {100 * h['position_rms']:.2f} cm RMS position (start pose "
            f"fitted), {100 * h['position_rms_log_start']:.2f} cm from its first frame"
        )
    k = result.fitted_keys
    pairs = [
        f"{k[i]}/{k[j]} {result.correlation[i, j]:+.2f}"
        for i in range(len(k))
        for j in range(i + 1, len(k))
    ]
    if pairs:
        out.append("  correlations: " + ", ".join(pairs))
    nw = [e for e in result.estimates if e.fitted and math.isfinite(e.stderr_nw)]
    if nw:
        out.append(
            "  Newey-West s.e. (residuals correlated along a log): "
            + ", ".join(f"{e.key} {e.stderr_nw:.2g} ({e.stderr_nw / e.stderr:.2g} x)" for e in nw)
        )
    if result.targets:
        out.append(
            f"  logged seconds for a target standard error ({result.seconds:.1f} s fitted; "
            f"s.e. ~ T^-{SECONDS_EXPONENT:g} with more logs like these):"
        )
    for key, (target, source) in result.targets.items():
        se = result.estimate(key).stderr
        if not result.estimate(key).fitted:
            out.append(f"    {key:14s} target {target:.2g} (--target): held, no standard error")
            continue
        why = "--target" if source == "--target" else f"moves these logs {TARGET_SHIFT * 100:g} cm"
        need = result.seconds_for(key)
        if se <= target:
            verdict = f"reached (s.e. {se / target:.2g} x the target)"
        else:
            verdict = f"{need:.0f} s ({se / target:.2g} x the target now)"
        out.append(f"    {key:14s} target {target:.2g} ({why}): {verdict}")
    for i, (pos, _) in enumerate(result.residuals, 1):
        if pos > POOR_FIT:
            out.append(
                f"  WARNING: trial {i}'s residual {100 * pos:.1f} cm is far above the camera's "
                "noise: the twin does not explain that log (is it paired with the schedule it "
                "played, and does it start at rest at t = 0?)"
            )
    if not result.converged:
        out.append(
            f"  NOT CONVERGED in {MAX_ITERATIONS} steps: the estimates are the last step's; "
            "check the logs match their schedules and start at rest"
        )
    out.append(f"  {result.simulations} simulated trials, {result.wall_time:.1f} s")
    return out
