"""Identification of the lag model (ilc.lag) from logged trials: commands and measured poses
at the control period, as an overhead camera gives them. `identify` fits the four lags of
one trial (tau_v, delay_v, tau_delta, yaw gain; what the laws use today); `identify_trials`
fits what a real car has besides (steering trim, speed gain and dead band) to every trial
given at once, and says whether the model predicts well enough to learn from (`predicts_well`).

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

`identify_trials` (several trials, each from its own start) fits the same two separable
problems with the car's offsets in them (ilc.lag's D and b): speed (tau_v, delay_v, speed
gain k, dead band c0) on the drive's output D(v_cmd); yaw (tau_delta, g, trim b) on the
steering lag driven by delta_cmd + b from delta = b at rest (the servo holds its trim while
the car stands), with the fitted speed of each period as the regressor in place of vbar
(the camera's noise in vbar would bias g low: errors in the variables). The residuals of
all trials are stacked. A lag model's misfit on a real car leaves residuals correlated over
many periods, which makes sigma^2 (J'J)^-1 far too small; the standard errors here are the
Newey-West (1987) sandwich over each trial's correlation length (`_stderr_hac`).

When a model predicts badly enough to learn from (`predicts_well`): a law that inverts the
model, G_hat du = e, leaves the error e+ = e - G du = (G_hat - G) du; the step reduces the
error only if the model's error on the change du is smaller than the change it predicts,
||(G - G_hat) du|| < ||G_hat du||. Each trial measures that ratio along the input it played,
taking the change from the car standing at its start (u = 0) to the trial's input, on each
input's own channel (the steering turns the car, the speed moves it along):

    rho_k = max( RMS(theta_hat - theta) / RMS(theta_hat - theta_hat(0)),
                 RMS(s_hat - s) / RMS(s_hat) )            (s: distance travelled)

with the hats the model's open-loop prediction of trial k. rho_k >= 1 on some trial: the
model's error along a change that size is as large as the change, a model-based step is not
expected to reduce the error, and `predicts_well` is False. The threshold is that 1, not a
tuned number. rho < 1 is necessary, not sufficient: it looks along one input, the one
played, and takes the car as linear; a law far from its linearisation (metres off the
path) can diverge on a model with rho well below 1, so a law must still guard its steps.
`judge` applies the same test to any model on any logged trials.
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
V_EPS = 1e-3  # m/s, below it the steering angle of a command is 0 (sim.robots.vehicle.V_EPS)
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
    # identify_trials: per trial (in the order given) the open-loop prediction error (m RMS)
    # and the ratio rho_k of the module docstring, of this model and of the plain bicycle
    prediction_errors: tuple[float, ...] = ()
    prediction_ratios: tuple[float, ...] = ()
    kinematic_prediction_ratios: tuple[float, ...] = ()
    # parameters the trials cannot tell from another (`_fit_or_hold`), held at 0
    held: tuple[str, ...] = ()

    @property
    def n_trials(self) -> int:
        """Trials the model was fitted to (1 for `identify`)."""
        return max(len(self.prediction_errors), 1)

    @property
    def predicts_well(self) -> bool | None:
        """rho_k < 1 on every trial (module docstring); None without the predictions."""
        if not self.prediction_ratios or not all(map(math.isfinite, self.prediction_ratios)):
            return None
        return max(self.prediction_ratios) < 1.0

    @property
    def verdict(self) -> str:
        """One line: whether the model predicts well enough to learn from, and why."""
        ok = self.predicts_well
        if ok is None:
            return "not judged (no open-loop prediction)"
        k = int(np.argmax(self.prediction_ratios))
        rho = self.prediction_ratios[k]
        worst = f"worst rho = {rho:.3g} (trial {k + 1} of the {self.n_trials} given)"
        if ok:
            return f"predicts well: {worst} < 1"
        return (
            f"PREDICTS BADLY: {worst} >= 1: its error is as large as the motion it predicts, "
            "a model-based step is not expected to reduce the error"
        )

    def to_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "model": asdict(self.model),
            "stderr": dict(self.stderr),
            "speed_residual": self.speed_residual,
            "yaw_residual": self.yaw_residual,
            "prediction_error": self.prediction_error,
            "kinematic_prediction_error": self.kinematic_prediction_error,
            "n_periods": self.n_periods,
        }
        if self.prediction_errors:
            out |= {
                "n_trials": self.n_trials,
                "prediction_errors": list(self.prediction_errors),
                "prediction_ratios": list(self.prediction_ratios),
                "kinematic_prediction_ratios": list(self.kinematic_prediction_ratios),
                "held": list(self.held),
                "predicts_well": self.predicts_well,
                "verdict": self.verdict,
            }
        return out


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


def correlation_length(r: np.ndarray) -> int:
    """K: the lags over which the residuals r (n,) of one trial are correlated, the last lag
    of the initial positive sequence of their autocorrelation (Geyer 1992: the sums of
    adjacent pairs rho_2m + rho_2m+1 stay positive up to it); 0 for white residuals."""
    r = np.asarray(r, float) - float(np.mean(r))
    n = len(r)
    c0 = float(r @ r)
    if n < 4 or c0 <= 0:
        return 0
    spec = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[:n] / c0
    for m in range(1, n // 2):
        if acf[2 * m] + acf[2 * m + 1] <= 0:
            return 2 * m - 1
    return n // 2


def _stderr_hac(
    x: np.ndarray,
    lo: list[float],
    hi: list[float],
    jac: np.ndarray,
    resid: np.ndarray,
    segments: list[int],
) -> np.ndarray:
    """Standard errors that hold when the residuals are correlated in time, as a model's
    structural misfit makes them: the sandwich (J'J)^-1 S (J'J)^-1 with S the Newey-West
    (1987) estimate of the score's long-run covariance, Bartlett weights over each trial's
    own correlation length (`correlation_length`; trials are independent of each other),
    times n / (n - p). For white residuals it is `_stderr`'s sigma^2 (J'J)^-1. A parameter
    at a bound gets NaN."""
    x = np.asarray(x, float)
    free = (x > np.asarray(lo) + 1e-6) & (x < np.asarray(hi) - 1e-6)
    out = np.full(len(x), math.nan)
    if not free.any():
        return out
    J = jac[:, free]
    try:
        bread = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        out[free] = math.inf
        return out
    meat = np.zeros((J.shape[1], J.shape[1]))
    start = 0
    for n in segments:
        g = J[start : start + n] * resid[start : start + n, None]  # scores (n, p)
        k_max = correlation_length(resid[start : start + n])
        meat += g.T @ g
        for k in range(1, min(k_max, n - 1) + 1):
            gk = g[k:].T @ g[:-k]
            meat += (1.0 - k / (k_max + 1.0)) * (gk + gk.T)
        start += n
    n_all = len(resid)
    dof = n_all / max(n_all - int(free.sum()), 1)
    cov = bread @ meat @ bread * dof
    out[free] = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return out


MIN_N = 8  # samples of one trial the fit needs at least (ilc.laws.check_lag_options: up front)


def _finite_start(
    pose: np.ndarray, command: np.ndarray, of: str, start: str
) -> tuple[np.ndarray, np.ndarray]:
    """A trial's poses (N, 3) and commands (N, 2) up to its first non-finite row, refused
    (JetracerError naming `of` / `start`) when shaped otherwise or shorter than MIN_N."""
    pose = np.asarray(pose, float)
    cmd = np.asarray(command, float)
    if pose.ndim != 2 or pose.shape[1] != 3 or cmd.shape != (len(pose), 2) or len(pose) < MIN_N:
        raise JetracerError(
            f"identification needs poses (N, 3) and commands (N, 2) of {of}, N >= {MIN_N}, "
            f"got {pose.shape} and {cmd.shape}"
        )
    finite = np.all(np.isfinite(pose), axis=1) & np.all(np.isfinite(cmd), axis=1)
    n_ok = int(np.argmin(finite)) if not finite.all() else len(pose)
    if n_ok < MIN_N:
        raise JetracerError(
            f"identification needs at least {MIN_N} finite samples from {start}, got {n_ok}"
        )
    return pose[:n_ok], cmd[:n_ok]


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

    pose, cmd = _finite_start(pose, command, "one trial", "the start")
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


# Bounds of the car's offsets in identify_trials (generous: a fit at a bound says the data do
# not fit the model, and the report shows it)
TRIM_MAX = 0.2  # rad, |b|: 11 deg, a servo horn one spline off (sim.robots.params.CarParams)
SPEED_GAIN_RANGE = (0.3, 3.0)  # 1, k
DEAD_BAND_MAX = 0.5  # m/s, c0: the car's top speed is 2.5 m/s


@dataclass(frozen=True)
class LoggedTrial:
    """One logged trial for `identify_trials`: poses (N, 3) measured at t_j = j dt, the
    commands (N, 2) [v, omega] sent over [t_j, t_{j+1}) (the last row unused), and the
    car's speed (m/s) and yaw rate (rad/s) at t = 0 (0, 0: at rest)."""

    pose: np.ndarray
    command: np.ndarray
    v0: float = 0.0
    omega0: float = 0.0


def _trial_data(trial: LoggedTrial, wheelbase: float, dt: float) -> dict[str, object]:
    """The per-period data of one trial (identify's first steps): vbar, wbar, commands in
    (v, delta), the start's bicycle angle."""
    pose, cmd = _finite_start(trial.pose, trial.command, "each trial", "each trial's start")
    vbar, wbar = period_data(pose, dt)
    v_cmd = cmd[:-1, 0]
    safe = np.abs(v_cmd) >= V_EPS
    d_cmd = np.where(safe, np.arctan(cmd[:-1, 1] * wheelbase / np.where(safe, v_cmd, 1.0)), 0.0)
    v0, w0 = float(trial.v0), float(trial.omega0)
    d0 = math.atan(w0 * wheelbase / v0) if v0 >= V_EPS else 0.0
    return {"pose": pose, "vbar": vbar, "wbar": wbar, "v_cmd": v_cmd, "d_cmd": d_cmd,
            "v0": v0, "d0": d0, "use": vbar > MIN_SPEED_FIT}  # fmt: skip


def _distance(pose: np.ndarray) -> np.ndarray:
    """m, the distance travelled along poses (N, 3) from the first: the sum of the chords."""
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(pose[:, :2], axis=0).T))]


def _ratio(predicted: np.ndarray, measured: np.ndarray) -> float:
    """RMS(predicted - measured) / RMS(predicted - predicted[0]): the model's error on a
    channel over the motion it predicts there (inf when it predicts none)."""
    moved = float(np.sqrt(np.mean((predicted - predicted[0]) ** 2)))
    err = float(np.sqrt(np.mean((predicted - measured) ** 2)))
    return err / moved if moved > 0 else math.inf


def _prediction(m: LagModel, d: dict, dt: float) -> tuple[float, float]:
    """(RMS position error, rho) of the open-loop prediction of one trial's data d
    (`_trial_data`); rho the larger of the two channels' (module docstring): heading (the
    steering's effect) and distance travelled (the speed's)."""
    pose = d["pose"]
    commands = np.column_stack([d["v_cmd"], d["d_cmd"]])
    x0 = np.array([*pose[0], d["v0"], d["d0"] + m.steering_offset])
    states = simulate(m, commands, dt, x0, v_before=d["v0"])
    err = float(np.sqrt(np.mean(np.sum((states[:, :2] - pose[:, :2]) ** 2, axis=1))))
    return err, max(_ratio(states[:, 2], pose[:, 2]), _ratio(_distance(states), _distance(pose)))


def judge(
    model: LagModel, trials: list[LoggedTrial] | tuple[LoggedTrial, ...], dt: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(prediction errors, rho) per trial of any lag model on logged trials (module
    docstring): e.g. a law's current model on the trial it has just seen; a rho >= 1 says
    the model predicts that trial badly."""
    out = [_prediction(model, _trial_data(t, model.wheelbase, dt), dt) for t in trials]
    return tuple(e for e, _ in out), tuple(r for _, r in out)


def _fit_or_hold(resid, x0, lo, hi, x_scale, segments, held: int):
    """Bounded least squares of resid from x0 with `_stderr_hac` standard errors; when the
    data cannot determine parameter `held` (its standard error infinite or wider than its
    whole range [lo, hi]: a constant steering cannot tell a trim from a yaw gain, one speed
    cannot tell a dead band from a speed gain) the fit is done again with it held at 0.
    (x, stderr, residuals, whether it was held)."""
    from scipy.optimize import least_squares

    fit = least_squares(resid, x0, bounds=(lo, hi), x_scale=x_scale, diff_step=1e-4)
    se = _stderr_hac(fit.x, lo, hi, fit.jac, fit.fun, segments)
    if not (se[held] == math.inf or se[held] > hi[held] - lo[held]):
        return fit.x, se, fit.fun, False
    keep = [i for i in range(len(x0)) if i != held]

    def full(q: np.ndarray) -> np.ndarray:
        return np.insert(np.asarray(q, float), held, 0.0)

    sub = least_squares(
        lambda q: resid(full(q)),
        np.asarray(x0, float)[keep],
        bounds=([lo[i] for i in keep], [hi[i] for i in keep]),
        x_scale=[x_scale[i] for i in keep],
        diff_step=1e-4,
    )
    se_sub = _stderr_hac(
        sub.x, [lo[i] for i in keep], [hi[i] for i in keep], sub.jac, sub.fun, segments
    )
    return full(sub.x), np.insert(se_sub, held, math.nan), sub.fun, True


def identify_trials(
    trials: list[LoggedTrial] | tuple[LoggedTrial, ...],
    dt: float,
    wheelbase: float,
    predict: bool = True,
) -> Identified:
    """Fit the whole LagModel (the lags, the yaw gain, the steering trim, the speed gain and
    dead band) to every trial given at once, with standard errors, each trial's open-loop
    prediction error and the verdict of the module docstring. See the module docstring."""

    if not trials:
        raise JetracerError("identification needs at least one logged trial")
    data = [_trial_data(t, wheelbase, dt) for t in trials]

    # 1. speed: (tau_v, delay_v, k, c0) on D(v_cmd) = k sign max(|v_cmd| - c0, 0)
    def speed_resid(p: np.ndarray) -> np.ndarray:
        tau, delay, k, c0 = p
        out = []
        for d in data:
            v = d["v_cmd"]
            drive = k * np.sign(v) * np.maximum(np.abs(v) - c0, 0.0)
            out.append(period_mean_speed(drive, dt, tau, delay, d["v0"]) - d["vbar"])
        return np.concatenate(out)

    def gain_for(tau: float, delay: float) -> float:  # the best k at c0 = 0 (linear)
        x = np.concatenate([period_mean_speed(d["v_cmd"], dt, tau, delay, 0.0) for d in data])
        y = np.concatenate([d["vbar"] for d in data])
        k = float(x @ y / (x @ x)) if x @ x > 0 else 1.0
        return min(max(k, SPEED_GAIN_RANGE[0]), SPEED_GAIN_RANGE[1])

    grid = [(t, d) for t in (0.0, 0.05, 0.1, 0.2, 0.4, 0.8) for d in (0.0, 0.02, 0.05, 0.1)]
    starts = [np.array([t, d, gain_for(t, d), 0.0]) for t, d in grid]
    best = min(starts, key=lambda p: float(np.sum(speed_resid(p) ** 2)))
    lo_v = [0.0, 0.0, SPEED_GAIN_RANGE[0], 0.0]
    hi_v = [TAU_V_MAX, DELAY_V_MAX, SPEED_GAIN_RANGE[1], DEAD_BAND_MAX]
    x_v, se_v, fun_v, hold_v = _fit_or_hold(
        speed_resid, best, lo_v, hi_v, [0.1, 0.03, 0.1, 0.01], [len(d["vbar"]) for d in data], 3
    )
    tau_v, delay_v, speed_gain, dead_band = (float(x) for x in x_v)
    tau_v, delay_v = (x if x > 1e-6 else 0.0 for x in (tau_v, delay_v))
    dead_band = dead_band if dead_band > 1e-6 else 0.0
    # the fitted speed of every period: the yaw fit's regressor instead of the measured vbar,
    # whose camera noise would bias the yaw gain low (errors in the variables)
    start = 0
    for d in data:
        n = len(d["vbar"])
        d["vhat"] = d["vbar"] + fun_v[start : start + n]
        d["use"] = d["vhat"] > MIN_SPEED_FIT
        start += n

    # 2. yaw: (tau_delta, g, b): wbar = g vhat mean tan(delta) / L, delta the steering lag
    # driven by delta_cmd + b from delta(0) = d0 + b
    def regressors(tau_d: float, b: float) -> list[np.ndarray]:
        return [
            d["vhat"] * _mean_tan_delta(d["d_cmd"] + b, dt, tau_d, d["d0"] + b) / wheelbase
            for d in data
        ]

    def yaw_resid(p: np.ndarray) -> np.ndarray:
        xs = regressors(p[0], p[2])
        return np.concatenate(
            [p[1] * x[d["use"]] - d["wbar"][d["use"]] for x, d in zip(xs, data, strict=True)]
        )

    wy = np.concatenate([d["wbar"][d["use"]] for d in data])

    def linear_start(tau_d: float) -> np.ndarray:
        """(tau_d, g, b) with g, g b by linear least squares on tan(delta + b) ~ tan(delta)
        + b sec^2(delta), the trim's first order."""
        t = np.concatenate([x[d["use"]] for x, d in zip(regressors(tau_d, 0.0), data, strict=True)])
        vl = np.concatenate([d["vhat"][d["use"]] / wheelbase for d in data])
        tn = t / np.where(vl > 0, vl, 1.0)
        A = np.column_stack([t, vl * (1.0 + tn**2)])
        (g, gb), *_ = np.linalg.lstsq(A, wy, rcond=None)
        g = min(max(float(g), YAW_GAIN_RANGE[0]), YAW_GAIN_RANGE[1])
        return np.array([tau_d, g, min(max(float(gb) / g, -TRIM_MAX), TRIM_MAX)])

    taus = np.r_[0.0, np.geomspace(0.002, TAU_DELTA_MAX, 24)]
    start = min((linear_start(t) for t in taus), key=lambda p: float(np.sum(yaw_resid(p) ** 2)))
    lo_w = [0.0, YAW_GAIN_RANGE[0], -TRIM_MAX]
    hi_w = [TAU_DELTA_MAX, YAW_GAIN_RANGE[1], TRIM_MAX]
    x_w, se_w, fun_w, hold_w = _fit_or_hold(
        yaw_resid, start, lo_w, hi_w, [0.01, 0.01, 0.001], [int(d["use"].sum()) for d in data], 2
    )
    tau_delta = float(x_w[0]) if x_w[0] > 1e-6 else 0.0
    yaw_gain, trim = float(x_w[1]), float(x_w[2])

    model = LagModel(
        tau_v, delay_v, tau_delta, yaw_gain, wheelbase,
        steering_offset=trim, speed_gain=speed_gain, dead_band=dead_band,
    )  # fmt: skip
    kinematic = LagModel(wheelbase=wheelbase)

    fitted = [_prediction(model, d, dt) if predict else (math.nan, math.nan) for d in data]
    plain = [_prediction(kinematic, d, dt) if predict else (math.nan, math.nan) for d in data]
    n_periods = sum(len(d["vbar"]) for d in data)

    def rms_over_trials(errors: list[tuple[float, float]]) -> float:
        weights = [len(d["pose"]) for d in data]
        return float(np.sqrt(np.average([e**2 for e, _ in errors], weights=weights)))

    return Identified(
        model=model,
        stderr={
            "tau_v": float(se_v[0]),
            "delay_v": float(se_v[1]),
            "speed_gain": float(se_v[2]),
            "dead_band": float(se_v[3]),
            "tau_delta": float(se_w[0]),
            "yaw_gain": float(se_w[1]),
            "steering_offset": float(se_w[2]),
        },
        speed_residual=float(np.sqrt(np.mean(fun_v**2))),
        yaw_residual=float(np.sqrt(np.mean(fun_w**2))),
        prediction_error=rms_over_trials(fitted),
        kinematic_prediction_error=rms_over_trials(plain),
        n_periods=n_periods,
        prediction_errors=tuple(e for e, _ in fitted),
        prediction_ratios=tuple(r for _, r in fitted),
        kinematic_prediction_ratios=tuple(r for _, r in plain),
        held=tuple(name for name, h in (("dead_band", hold_v), ("steering_offset", hold_w)) if h),
    )
