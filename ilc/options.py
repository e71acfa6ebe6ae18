"""Learning options of real ILC practice around the paper's D-type update (issue 6).

All are off by default, which leaves the paper's law (eq. 28) bit for bit. With options
the feedforward of trial k+1 for sector s (shape (sector, S, 2), as DLRPLaw.feedforward) is

    FF_s(t) = P( Q[ (1 - lambda) u_k + lambda u_1 + g K2_s edot_k(t + tau) ] )(t)    (O)

read inside out:

- edot_k(t + tau), phase lead tau >= 0 s: the derivative of the previous error read tau
  later. On the trial grid it is an index shift when tau is a multiple of dt (within
  1e-9 dt) and linear interpolation between samples otherwise; past the end, edot_k(T) is
  held. Compensates the lag between an input and the error it causes (here the
  integrator theta -> (x, y) and, with a camera, its latency).
- g K2_s, learning-gain scale g >= 0: the D-type gain scaled, K2 -> g K2 (K1 untouched).
- (1 - lambda) u_k + lambda u_1, forgetting factor lambda in [0, 1): the learned input
  pulled towards the first trial's input u_1 by lambda per trial (Heinzinger et al. 1992,
  IEEE TAC 37(1), "Stability of learning control with disturbances and uncertain initial
  conditions"). With e_k = 0 it gives u_{k+1} - u_1 = (1 - lambda) (u_k - u_1); it bounds
  what noise can accumulate, at the price of a non-zero error at the fixed point.
- Q, zero-phase low-pass: a digital Butterworth filter of order n and cutoff f_c (Hz)
  run forward and backward over the trial (scipy.signal.sosfiltfilt), per sector and
  channel. Its gain is |H|^2 with no phase, for the bilinear (prewarped) Butterworth

      |Q(f)| = 1 / (1 + (tan(pi f dt) / tan(pi f_c dt))^(2 n)),               (Q)

  so -6 dB at f_c. Edges: odd extension (2 u(0) - u(-t) before the start, likewise after
  the end; value and slope continuous, so a ramp passes unchanged) of
  min(S - 1, max(scipy's default, ceil(3 / (f_c dt)))) samples: three cutoff periods, over
  which the start-up transient of the filter decays.
  Cuts the high-frequency part of the update that the plant cannot follow and that
  noise excites (Bristow, Tharayil, Alleyne 2006, IEEE CSM 26(3), sec. "Q-filter").
- P, projection onto the inputs the car can execute: v clipped to [v_min, v_max], then
  omega to |omega| <= |v| tan(delta_max) / L, the same map the vehicle applies
  (ilc.limits, the one home of the map), so FF is what the car would receive. The feasible set is
  closed under P and P is idempotent; it is not the Euclidean-nearest point (v and omega
  have different units, no metric is natural). Without it, the error the limits make
  persistent keeps adding to FF trial after trial (wind-up).

- start rectification over a window h > 0 s (initial rectifying action): every trial starts
  at rest (Plant.reset), but the reference moves at t = 0 with the rate rdot_ref(0); a car
  with actuator lag cannot match that, so e_k near t = 0 holds a part no input can remove,
  and the D-type update integrates it trial after trial (wind-up). The learner therefore
  uses the error against a rectified reference that leaves at rest and joins y_ref at h
  with matched value and slope (the trajectory form of Sun & Wang 2002, Automatica 38(7),
  "Iterative learning control with initial rectifying action"):

      e_k -> e_k + phi(t),   phi(t) = -rdot_ref(0) t (1 - t/h)^2 for t < h, 0 after,    (R)

  so y_ref + phi has rate 0 at t = 0 and equals y_ref from h on; edot_k of (O) is the
  derivative of e_k + phi (same differentiator, ilc.trial.error_derivative), and
  rdot_ref(0) is the reference's rate at t = 0 by that differentiator too. Metrics still
  measure e_k against y_ref: the learned trial converges to y_ref + phi, whose distance
  from y_ref, |rdot_ref(0)| h 4/27 at most (at t = h/3), is the price; its RMS over the
  trial is |rdot_ref(0)| sqrt(h^3 / (105 T)).

Q and P act on the whole feedforward, after the correction is added; the current-trial
feedback K1_s (x - x_k) of the controller is added on top in the running trial, unfiltered
and unprojected (the plant's own limits clip the sum).

Scheduling the gains on the measured or the reference heading is DLRPLaw.schedule_on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ilc.errors import JetracerError
from ilc.fields import SHORTER_THAN_TRIAL, Bound, check_ranges, param
from ilc.limits import project


class VehicleLike(Protocol):
    """The car's input limits as the projection P needs them (sim.robots.vehicle.VehicleParams)."""

    wheelbase: float  # m
    delta_max: float  # rad
    v_min: float  # m/s
    v_max: float  # m/s


@dataclass(frozen=True)
class LearningOptions:
    """Options of eq. (O) and (R): the options of the dlrp law (the scenario's
    [ilc.options] with ilc.law = "dlrp"; the old spelling [learning] is accepted). The
    defaults switch every one off: the paper's law, bit for bit."""

    q_filter_cutoff_hz: float | None = param(
        None,
        "Hz",
        "zero-phase Butterworth Q-filter on the learned input (absent = off)",
        gt=0.0,
        bound=Bound(1e-3, math.inf, "Hz: periods up to 1000 s"),
    )
    q_filter_order: int = param(
        2,
        "",
        "Butterworth order n of the Q-filter (gain |H|^2)",
        ge=1,
        bound=Bound(1, 10, "a Butterworth of higher order is ill-conditioned"),
    )
    gain_scale: float = param(
        1.0,
        "",
        "learning-gain scale g: K2 -> g K2",
        ge=0.0,
        bound=Bound(0.0, 100.0, "x the designed K2"),
    )
    forgetting: float = param(
        0.0,
        "",
        "forgetting lambda in [0, 1): u_k -> (1 - lambda) u_k + lambda u_1",
        ge=0.0,
        lt=1.0,
        # lambda = 1 would replace every learned input by u_1: no learning at all
        bound=Bound(0.0, 1.0, "a share of u_1 per trial; below 1, which forgets all"),
    )
    phase_lead: float = param(
        0.0,
        "s",
        "phase lead tau: the update uses edot_k(t + tau)",
        ge=0.0,
        # edot_k is held past the trial's end: a lead of a trial or more reads only that
        bound=SHORTER_THAN_TRIAL,
    )
    project_inputs: bool = param(
        False, "", "project the learned feedforward onto the speed and steering limits"
    )
    start_window: float | None = param(
        None,
        "s",
        "rectified start h (0 = off): for t < h the learner aims at a reference that leaves "
        "at rest and joins the path at h (eq. R of ilc/options.py); default (None): what the "
        "design model asks for, 4 (tau_v + delay_v) v(0) / v_peak with the lag model of "
        "[design] (ilc.objective.start_window), 0 for the kinematic model, the printed "
        "gains and a rolling start (a run-up starts at v(0) = 0, so 0 too)",
        ge=0.0,
        bound=SHORTER_THAN_TRIAL,  # eq. (R) needs h inside the trial
    )

    def __post_init__(self) -> None:
        if not isinstance(self.q_filter_order, int) or isinstance(self.q_filter_order, bool):
            raise JetracerError(
                f"ilc.options.q_filter_order must be an integer >= 1, got {self.q_filter_order!r}"
            )
        check_ranges(self, "ilc.options")

    @property
    def active(self) -> bool:
        """Whether any option changes the paper's law."""
        return (
            self.q_filter_cutoff_hz is not None
            or self.gain_scale != 1.0
            or self.forgetting != 0.0
            or self.phase_lead != 0.0
            or self.project_inputs
            or bool(self.start_window)
        )


def lead(signal: np.ndarray, time: np.ndarray, tau: float) -> np.ndarray:
    """signal(t + tau) on the grid `time` (S,), signal (S, C); the last sample is held past
    the end. Index shift when tau is a whole number of samples, else linear interpolation."""
    if tau == 0.0:
        return signal
    n = len(time)
    dt = float(time[1] - time[0])
    m = tau / dt
    if abs(m - round(m)) < 1e-9:
        return signal[np.minimum(np.arange(n) + round(m), n - 1)]
    f = np.minimum(np.arange(n) + m, n - 1)
    i = np.minimum(np.floor(f).astype(int), n - 2)
    frac = (f - i)[:, None]
    return signal[i] * (1.0 - frac) + signal[i + 1] * frac


def check_q_filter_cutoff(cutoff: float | None, dt: float) -> None:
    """The Q-filter's cutoff (Hz; None: no filter) below the Nyquist frequency 1 / (2 dt) of
    the trial grid of period dt (s), the plant's control period: the one home of the rule,
    which the scenario check (sim.scenario.config.resolve) calls before anything runs."""
    nyquist = 0.5 / dt
    if cutoff is not None and not 0 < cutoff < nyquist:
        raise JetracerError(
            f"ilc.options.q_filter_cutoff_hz must lie in (0, {nyquist:.4g}) Hz, below the "
            f"Nyquist frequency 1 / (2 plant.control_period); got {cutoff}"
        )


def q_filter_sos(cutoff: float, order: int, dt: float) -> np.ndarray:
    """Second-order sections of the digital Butterworth low-pass (fs = 1/dt) behind Q."""
    check_q_filter_cutoff(cutoff, dt)
    from scipy.signal import butter  # imported on use: scipy.signal costs ~1 s to import

    return butter(order, cutoff, btype="low", fs=1.0 / dt, output="sos")


def q_filter(
    signal: np.ndarray, dt: float, cutoff: float, order: int, ends: str = "sample"
) -> np.ndarray:
    """Zero-phase Butterworth low-pass Q along the sample axis (-2) of (..., S, C); eq. (Q).

    Odd-extension padding of min(S - 1, max(scipy's default, ceil(3 / (cutoff dt))))
    samples at each end (module docstring). ends: the point the extension is odd about,
    "sample" the end sample itself (scipy's padtype="odd"), or "fit" the value at the end
    of the least-squares line through the m = min(S, max(3, ceil(1 / (cutoff dt)))) samples
    next to it (eq. QE): for "sample", Q returns each end sample unfiltered, as it came."""
    sos = q_filter_sos(cutoff, order, dt)
    n = signal.shape[-2]
    default = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
    padlen = min(n - 1, max(int(default), math.ceil(3.0 / (cutoff * dt))))
    if padlen < 1:
        raise JetracerError(f"the Q-filter needs a trial of at least 2 samples, got {n}")
    from scipy.signal import sosfiltfilt

    if ends == "sample":
        return sosfiltfilt(sos, signal, axis=-2, padtype="odd", padlen=padlen)
    if ends != "fit":
        raise ValueError(f"q_filter ends must be 'sample' or 'fit', got {ends!r}")
    x = np.asarray(signal, float)
    m = min(n, max(3, math.ceil(1.0 / (cutoff * dt))))
    head = _line_end(x[..., :m, :])
    tail = _line_end(x[..., : n - m - 1 : -1, :] if n > m else x[..., ::-1, :])
    before = 2.0 * head[..., None, :] - x[..., padlen:0:-1, :]
    after = 2.0 * tail[..., None, :] - x[..., n - 2 : n - 2 - padlen : -1, :]
    padded = np.concatenate([before, x, after], axis=-2)
    return sosfiltfilt(sos, padded, axis=-2, padtype=None)[..., padlen : padlen + n, :]


def _line_end(segment: np.ndarray) -> np.ndarray:
    """(..., C) the value at sample 0 of the least-squares line through segment (..., m, C)
    (samples 0..m-1): mean - slope * mean index."""
    m = segment.shape[-2]
    j = np.arange(m, dtype=float) - (m - 1) / 2.0
    mean = segment.mean(axis=-2)
    slope = np.einsum("j,...jc->...c", j, segment) / float(j @ j)
    return mean - slope * (m - 1) / 2.0


def start_rectification(time: np.ndarray, reference: np.ndarray, window: float) -> np.ndarray:
    """phi of eq. (R) on the grid `time` (S,) for a reference (S, 3): (S, 3), zero from
    t = window (s) on; the reference's rate at t = 0 is np.gradient's second-order one-sided
    difference, as in ilc.trial.error_derivative."""
    time = np.asarray(time, float)
    reference = np.asarray(reference, float)
    if not 0 < window < time[-1] - time[0]:
        raise JetracerError(
            f"learning start_window must lie in (0, {time[-1] - time[0]:.4g}) s, the trial; "
            f"got {window}"
        )
    if reference.shape != (len(time), 3):
        raise JetracerError(
            f"start rectification needs the reference (S, 3) on the trial grid of {len(time)} "
            f"samples; got {reference.shape}"
        )
    if len(time) < 3:  # no derivative to learn from (ilc.trial.error_derivative is 0 too)
        return np.zeros_like(reference)
    rate0 = np.gradient(reference[:3], time[:3], axis=0, edge_order=2)[0]
    t = time - time[0]
    shape = np.where(t < window, t * (1.0 - t / window) ** 2, 0.0)
    return -shape[:, None] * rate0[None, :]


def learned_feedforward(
    u_k: np.ndarray,
    edot: np.ndarray,
    K2: np.ndarray,
    time: np.ndarray,
    options: LearningOptions,
    u_1: np.ndarray | None = None,
    leads: np.ndarray | None = None,
    vehicle: VehicleLike | None = None,
    q_ends: str = "sample",
) -> np.ndarray:
    """Eq. (O): the feedforward of trial k+1 for every sector, (sector, S, 2).

    u_k (S, 2) the previous trial's input, edot (S, 3) its error derivative, K2
    (sector, 2, 3), time (S,) s, u_1 (S, 2) the first trial's input (needed when
    forgetting > 0), vehicle the car's limits (needed with project_inputs), q_ends the
    Q-filter's ends (q_filter; "fit" where the error is a noisy camera's, eq. QE). leads
    (sector, 2), s: a designed lead per sector and input row (ilc.update.GainSchedule.lead),
    added to phase_lead for that row's correction. Every step that is off is skipped, so
    the default options return u_k + K2_s edot_k with the plain law's arithmetic.
    """
    o = options
    gain = K2 if o.gain_scale == 1.0 else o.gain_scale * K2
    if leads is not None:
        leads = np.asarray(leads, float)
        corr = np.empty((K2.shape[0], len(time), K2.shape[1]))
        shifted: dict[float, np.ndarray] = {}
        for s in range(K2.shape[0]):
            for i in range(K2.shape[1]):
                tau = o.phase_lead + float(leads[s, i])
                if tau not in shifted:
                    shifted[tau] = lead(edot, time, tau)
                corr[s, :, i] = shifted[tau] @ gain[s, i]
    elif o.phase_lead != 0.0:
        edot = lead(edot, time, o.phase_lead)
    base = u_k
    if o.forgetting != 0.0:
        if u_1 is None or np.shape(u_1) != np.shape(u_k):
            raise JetracerError(
                "learning forgetting needs the first trial's input u_1 with the shape of u_k "
                f"{np.shape(u_k)}; got {None if u_1 is None else np.shape(u_1)}"
            )
        base = (1.0 - o.forgetting) * u_k + o.forgetting * np.asarray(u_1, float)
    if leads is None:
        corr = np.einsum("sij,tj->sti", gain, edot)
    ff = base[None] + corr
    if o.q_filter_cutoff_hz is not None:
        dt = float(time[1] - time[0])
        ff = q_filter(ff, dt, o.q_filter_cutoff_hz, o.q_filter_order, ends=q_ends)
    if o.project_inputs:
        if vehicle is None:
            raise JetracerError("learning project_inputs needs the vehicle limits; none given")
        ff = project(ff, vehicle.v_min, vehicle.v_max, vehicle.delta_max, vehicle.wheelbase)
    return ff


@dataclass(frozen=True)
class CameraModel:
    """The measurement a law learns through (sim.robots.measurement's camera, as the law needs
    it): per-frame noise std of x and y (m) and of theta (rad), frame period (s), latency
    (s) and the share of frames lost. Derived from the scenario's [measurement]; not a key
    of its own."""

    noise_xy: float  # m, std per frame
    noise_theta: float  # rad, std per frame
    period: float  # s
    latency: float = 0.0  # s
    drop_rate: float = 0.0  # 1

    @property
    def noisy(self) -> bool:
        """Whether the frames carry noise (a camera without it leaves the paper's law)."""
        return self.noise_xy != 0.0 or self.noise_theta != 0.0

    def channel_noise(self) -> np.ndarray:
        """(2,) the non-repeating error variance each learned channel sees in the trial's
        mean square: 2 s_xy^2 for the speed channel (x and y), s_theta^2 for the yaw
        channel (theta)."""
        return np.array([2.0 * self.noise_xy**2, self.noise_theta**2])


def camera_q_cutoff(camera: CameraModel) -> float | None:
    """The Q-filter cutoff (Hz) a noisy camera asks for, 1 / (8 P) for frames every P s
    (eq. C); None for a camera without noise (nothing to filter: the paper's law)."""
    if camera.noise_xy == 0.0 and camera.noise_theta == 0.0:
        return None
    return 1.0 / (8.0 * camera.period)


def noise_ratio_gain(error: np.ndarray, camera: CameraModel) -> np.ndarray:
    """(2,) learning-gain factors g = max(0, 1 - R / Sigma) per learned channel (eq. G):
    R the camera's non-repeating error variance (CameraModel.channel_noise), Sigma the
    measured error's mean square over the trial, position (x, y) for the speed channel,
    theta for the yaw channel. (Mishra and Alleyne, ACC 2010: the gain that minimises the
    trial's error covariance falls with the share of it that does not repeat.)"""
    sigma = channel_mean_square(error)
    noise = camera.channel_noise()
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(sigma > 0, 1.0 - noise / sigma, 0.0)
    return np.clip(g, 0.0, 1.0)


def channel_mean_square(error: np.ndarray) -> np.ndarray:
    """(2,) the measured error's mean square over the trial per learned channel: position
    e_x^2 + e_y^2 (m^2) for the speed channel, e_theta^2 (rad^2) for the yaw channel."""
    e = np.asarray(error, float)
    return np.array([np.mean(e[:, 0] ** 2 + e[:, 1] ** 2), np.mean(e[:, 2] ** 2)])


FLOOR_SHARE = 0.1  # the camera's least share of a channel's mean square at the noise floor


def falling_gain(sigma: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """(2,) the learning-gain factors of trial k's update per learned channel (eq. GA).

    sigma (k, 2): every trial's measured mean square so far (channel_mean_square), the
    newest last; noise (2,): the camera's non-repeating variance R per channel
    (CameraModel.channel_noise). G_j = clip(1 - R / sigma_j, 0, 1) is eq. (G). While no
    floor is seen the factor is G_k. The noise floor of a channel is the first trial j
    whose error is above the one before while the camera's noise is at least FLOOR_SHARE
    of the mean square of some channel (R / sigma_j >= 0.1): the design's no-growth bound
    (J2) keeps the repeating part from growing, so a rise there is the noise's share; a rise
    far above the noise is the learner's own transient, not the floor. From the floor on the
    factor is min(G_k, a / (n + a)), n = k - j the trials since it (stochastic
    approximation: a gain falling as 1/n averages the noise instead of learning it), with
    a = 1 / gamma_min: gamma_min = 1 - the largest RMS ratio sqrt(sigma_i / sigma_{i-1}) < 1
    measured before the floor, the slowest contraction per trial the learner showed (a
    gamma >= 1 keeps a 1/n gain from stalling a mode that contracts by gamma)."""
    s = np.asarray(sigma, float)
    r = np.asarray(noise, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(s > 0, r / s, 1.0)
    g = np.clip(1.0 - share[-1], 0.0, 1.0)
    k = len(s)
    near = np.any(share >= FLOOR_SHARE, axis=1)  # (k,) trials within the noise's reach
    for c in range(s.shape[1]):
        rises = np.flatnonzero((s[1:, c] > s[:-1, c]) & near[1:])
        if rises.size == 0:
            continue
        j = int(rises[0]) + 1  # the floor trial's index (0-based)
        before = s[:j, c]
        with np.errstate(divide="ignore", invalid="ignore"):
            rms = np.sqrt(before[1:] / before[:-1])
        rms = rms[np.isfinite(rms) & (rms < 1.0)]
        gamma = 1.0 - float(rms.max()) if rms.size else 1.0
        a = 1.0 / max(gamma, 1e-3)
        g[c] = min(g[c], a / ((k - 1 - j) + a))
    return g
