"""The design objective: which of the gains the LMI allows the rig takes (docs/design_objective.md).

The LMI of Lemma 2 (ilc.lmi) is only non-strictly feasible for the paper's plant. It fixes
the pattern and the signs of K1, K2 and, per learnable channel, the interval 0 <= k <= 2
of the learning gain, but not the size of K1 (K1 = -K2 Z Y^-1 with Y free when At = 0).
This module decides those numbers by a stated objective on the *sampled* trial-to-trial
map of each learnable channel, evaluated on a design model that may include the car's
actuator lags.

Channel. At a heading vertex theta the learnable error directions of the paper's plant are
the heading n = [cos theta_c, sin theta_c, 0] (driven by v) and theta (driven by omega);
the normal to the heading is never learned (ilc.certificate). With the gains

    K2 = [[k_v n', 0], [0, 0, k_w]],   K1 = -[[c_v n', 0], [0, 0, c_w]]

each channel is the scalar loop of one command u to one output y with the model

    P(s) = g e^{-s d} / (s (tau s + 1))     (tau = 0: g e^{-s d} / s)            (P)

(v channel: g = cos(theta - theta_c) over the sector's headings, tau, d the speed lag and
delay; omega channel: g = the yaw gain, tau the steering lag, d = 0), held over each
control period dt (zero-order hold, delay split exactly into whole periods and a
fraction). The law u_{k+1} = u_k + K1 (x_{k+1} - x_k) + K2 edot_k(t + m dt) with the
central difference D(z) = (z - 1/z) / (2 dt) of ilc.trial.error_derivative and a lead of
m samples gives, per channel, e_{k+1} = T(z) e_k with

    T(z) = 1 - k z^m D(z) S(z),   S(z) = P(z) / (1 + c P(z)).                   (T)

Objective (per channel, robust over every vertex i of the sector and of the lag model):

    minimise   gamma
    over       0 <= k <= k_max (the LMI's interval), lead m in {0, .., max_lead}
    subject to |T_i(e^{j w dt})| <= gamma   for w in [w1, H w1]   (learning band)   (J1)
               |T_i(e^{j w dt})| <= 1       for w in (0, pi/dt]    (no growth)       (J2)
               decay rate of the current-trial loop >= alpha         (K1 size)        (J3)

with w1 = 2 pi / T the trial's fundamental and alpha = decay_per_trial / T. gamma is the
worst contraction per trial over the band the references occupy; (J2) makes every
frequency non-expansive on every vertex (robust monotone learning, what the phase lead
was set by hand for); (J3) sizes K1: gamma grows with c (the current-trial loop fights
what the update learns below its bandwidth, |T| -> 1 as w -> 0 for c > 0), so the
objective takes the smallest c the decay requirement allows. For fixed (m, c), T is
affine in k, so (J1)-(J2) are second-order cone constraints (an LMI of arrow form)
imposed on a frequency grid and solved by cvxpy; the result is then re-checked with
numpy on a 16 times denser grid including w = pi/dt.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ilc.errors import JetracerError

#: frequency points of the learning band (J1) and of the whole axis (J2) in the SOCP.
BAND_POINTS = 48
FULL_POINTS = 320
#: the numpy re-check uses this many times more points.
CHECK_REFINE = 16
#: (J2) counts as violated in the re-check above 1 + GROWTH_TOL (grid interpolation error).
GROWTH_TOL = 1e-3
#: gammas within this are ties; ties keep the smaller lead.
_TIE = 1e-6


@dataclass(frozen=True)
class DesignObjective:
    """The objective's data: the trial, the sampling and the stated requirements.

    duration: trial length T (s; from the reference). period: control period dt (s; the
    plant's sample and hold). harmonics: H, the learning band is [w1, H w1] with
    w1 = 2 pi / T (10: the band of the rig's references, docs/design_objective.md).
    decay_per_trial: alpha T, the current-trial loop must make a trial-to-trial state
    difference decay at rate alpha = decay_per_trial / T (1: one e-fold per trial).
    max_lead: the largest lead m (samples) searched; None: ceil((tau + d) / dt) + 2 of
    the slowest vertex (a lead beyond the model's own lag only adds phase).
    k_max: the LMI's interval for k.
    """

    duration: float
    period: float
    harmonics: int = 10
    decay_per_trial: float = 1.0
    max_lead: int | None = None
    k_max: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise JetracerError(f"design duration must be > 0 s, got {self.duration}")
        if not (math.isfinite(self.period) and 0 < self.period < self.duration):
            raise JetracerError(
                f"design period must lie in (0, duration) s, got {self.period} for a "
                f"{self.duration} s trial"
            )
        if isinstance(self.harmonics, bool) or not (
            isinstance(self.harmonics, int) and self.harmonics >= 1
        ):
            raise JetracerError(f"design harmonics must be an integer >= 1, got {self.harmonics}")
        if not (math.isfinite(self.decay_per_trial) and self.decay_per_trial > 0):
            raise JetracerError(f"design decay_per_trial must be > 0, got {self.decay_per_trial}")
        if self.max_lead is not None and not (
            isinstance(self.max_lead, int) and self.max_lead >= 0
        ):
            raise JetracerError(f"design max_lead must be an integer >= 0, got {self.max_lead}")

    @property
    def w1(self) -> float:
        """The trial's fundamental 2 pi / T (rad/s)."""
        return 2.0 * math.pi / self.duration

    @property
    def alpha(self) -> float:
        """Required decay rate of the current-trial loop (1/s)."""
        return self.decay_per_trial / self.duration

    @property
    def nyquist(self) -> float:
        return math.pi / self.period

    def band(self, refine: int = 1) -> np.ndarray:
        """Frequencies of (J1), rad/s."""
        hi = min(self.harmonics * self.w1, self.nyquist)
        return np.geomspace(self.w1, hi, BAND_POINTS * refine)

    def full(self, refine: int = 1) -> np.ndarray:
        """Frequencies of (J2), rad/s: (0, pi/dt], log-spaced from w1/100, Nyquist included."""
        return np.geomspace(self.w1 / 100.0, self.nyquist, FULL_POINTS * refine)


@dataclass(frozen=True)
class ChannelVertex:
    """One vertex of a channel's model (P): gain g (output per command, e.g. m/s per m/s),
    lag tau (s, >= 0), delay d (s, >= 0)."""

    gain: float
    tau: float = 0.0
    delay: float = 0.0


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """exp(A h) and int_0^h exp(A s) ds B (Van Loan's block exponential)."""
    import scipy.linalg  # ~0.3 s to import: only when a design is solved

    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * h)
    return E[:n, :n], E[:n, n:]


@functools.lru_cache(maxsize=1024)
def discrete_channel(v: ChannelVertex, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of (P) under zero-order hold with the delay d = n dt + d' split exactly:
    the lag sees u_{j-n-1} for the first d' of period j and u_{j-n} for the rest; the past
    commands are states of a delay line."""
    if v.tau > 0:
        A = np.array([[0.0, v.gain], [0.0, -1.0 / v.tau]])
        B = np.array([[0.0], [1.0 / v.tau]])
    else:
        A = np.zeros((1, 1))
        B = np.array([[v.gain]])
    nx = A.shape[0]
    n = int(math.floor(v.delay / dt + 1e-9))
    frac = v.delay - n * dt
    if frac < 1e-9 * dt:
        frac = 0.0
    Phi, _ = _zoh(A, B, dt)
    Pa, Ga = _zoh(A, B, frac)
    Pb, Gb = _zoh(A, B, dt - frac)
    G_old = Pb @ Ga  # coefficient of u_{j-n-1}
    G_new = Gb  # coefficient of u_{j-n}
    h = n + (1 if frac > 0 else 0)
    N = nx + h
    Ad = np.zeros((N, N))
    Bd = np.zeros((N, 1))
    Ad[:nx, :nx] = Phi
    terms = [(n, G_new)] + ([(n + 1, G_old)] if frac > 0 else [])
    for lag, G in terms:
        if lag == 0:
            Bd[:nx] += G
        else:
            Ad[:nx, nx + lag - 1 : nx + lag] += G
    if h:
        Bd[nx, 0] = 1.0
        for i in range(1, h):
            Ad[nx + i, nx + i - 1] = 1.0
    Cd = np.zeros((1, N))
    Cd[0, 0] = 1.0
    for a in (Ad, Bd, Cd):
        a.setflags(write=False)  # cached: shared by every caller
    return Ad, Bd, Cd


def _closed(v: ChannelVertex, dt: float, c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    A, B, C = discrete_channel(v, dt)
    return A - c * (B @ C), B, C


def decay_rate(v: ChannelVertex, dt: float, c: float) -> float:
    """-ln(rho(A - c B C)) / dt (1/s): how fast the current-trial loop u = -c y + r lets a
    trial-to-trial state difference decay (0 for c = 0, the integrator; < 0: unstable)."""
    A, _, _ = _closed(v, dt, c)
    rho = float(np.abs(np.linalg.eigvals(A)).max())
    return -math.log(max(rho, 1e-300)) / dt


def learning_response(
    v: ChannelVertex, dt: float, c: float, lead: int, omegas: np.ndarray
) -> np.ndarray:
    """L(e^{j w dt}) = z^m D(z) S(z) of (T) at the frequencies omegas (rad/s)."""
    A, B, C = _closed(v, dt, c)
    z = np.exp(1j * np.asarray(omegas, float) * dt)
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    S = (C[None] @ np.linalg.solve(M, np.broadcast_to(B, (len(z), n, 1))))[:, 0, 0]
    D = (z - 1.0 / z) / (2.0 * dt)
    return z**lead * D * S


def bandwidth(v: ChannelVertex, dt: float, c: float, omegas: np.ndarray) -> float:
    """-3 dB bandwidth (rad/s) of the current-trial loop c S(z): the first w where
    |c S| < 1/sqrt 2 (0 for c = 0)."""
    if c == 0.0:
        return 0.0
    A, B, C = _closed(v, dt, c)
    z = np.exp(1j * omegas * dt)
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    S = (C[None] @ np.linalg.solve(M, np.broadcast_to(B, (len(z), n, 1))))[:, 0, 0]
    below = np.nonzero(np.abs(c * S) < 1.0 / math.sqrt(2.0))[0]
    return float(omegas[below[0]]) if below.size else float(omegas[-1])


def min_feedback(vertices: Sequence[ChannelVertex], dt: float, alpha: float) -> float:
    """The smallest c with decay_rate >= alpha at every vertex where the channel acts
    (gain > 0; at a zero or reversed gain no c makes it decay) (J3), by bisection; the slow
    pole is about -c g, so the search starts from alpha / min g."""
    acting = [v for v in vertices if v.gain > 1e-9]
    if not acting:
        return 0.0
    gmin = min(v.gain for v in acting)

    unique = sorted(set(acting), key=lambda v: (v.gain, -v.tau, -v.delay))

    def ok(c: float) -> bool:  # the smallest gain binds first: checked first
        return all(decay_rate(v, dt, c) >= alpha for v in unique)

    lo, hi = 0.0, 2.0 * alpha / gmin
    while not ok(hi):
        hi *= 2.0
        if hi > 1e3:
            raise JetracerError(
                f"no current-trial gain reaches the decay rate {alpha:.3g} 1/s on this model"
            )
    while hi - lo > 1e-12 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


@dataclass(frozen=True)
class ChannelDesign:
    """The objective's choice for one channel and the evidence.

    k: learning gain (K2 entry). c: current-trial gain (-K1 entry, 1/s). lead: m samples,
    lead_s = m dt. gamma: (J1) as solved; gamma_check, growth_check: worst |T| over the
    band and over (0, pi/dt] on the dense re-check grid, all vertices. contraction_w1:
    worst |T| at w1. decay: slowest decay rate of the current-trial loop (1/s).
    bandwidth: smallest -3 dB bandwidth of the current-trial loop over the vertices (rad/s).
    learnable: False when the LMI pattern leaves the channel out (k = c = 0).
    """

    name: str
    learnable: bool
    k: float
    c: float
    lead: int
    lead_s: float
    gamma: float
    gamma_check: float
    growth_check: float
    contraction_w1: float
    decay: float
    bandwidth: float
    vertices: tuple[ChannelVertex, ...]
    solver: str

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "learnable": self.learnable,
            "k": self.k,
            "c": self.c,
            "lead_samples": self.lead,
            "lead_s": self.lead_s,
            "gamma": self.gamma,
            "gamma_check": self.gamma_check,
            "growth_check": self.growth_check,
            "contraction_w1": self.contraction_w1,
            "decay_rate": self.decay,
            "bandwidth": self.bandwidth,
            "vertices": [[v.gain, v.tau, v.delay] for v in self.vertices],
        }


def growth_limit(Lf: np.ndarray, k_max: float) -> float:
    """The largest k in [0, k_max] with |1 - k L| <= 1 at every point of Lf: (J2) in closed
    form. |1 - k L|^2 <= 1 iff k |L|^2 <= 2 Re L, so k <= 2 Re L / |L|^2 where L != 0, and
    no k > 0 at a point with Re L <= 0 < |L|."""
    mag2 = np.abs(Lf) ** 2
    live = mag2 > 1e-24
    if np.any(live & (Lf.real <= 0.0)):
        return 0.0
    if not np.any(live):
        return float(k_max)
    return float(min(k_max, np.min(2.0 * Lf.real[live] / mag2[live])))


def _solve_k(Lb: np.ndarray, Lf: np.ndarray, k_max: float, solvers: Sequence[str]):
    """min gamma s.t. |1 - k Lb| <= gamma (second-order cones: the norm of
    (1 - k Re Lb, -k Im Lb)), 0 <= k <= k_hi with k_hi = growth_limit(Lf): the SOCP of
    (J1)-(J2) on the grid, handed to the solver as data (ilc.conic), x = (k, gamma)."""
    from ilc import conic

    k_hi = growth_limit(Lf, k_max)
    if k_hi <= 0.0:
        return 0.0, float(np.abs(1 - 0 * Lb).max()), "none (k = 0 forced by J2)"
    n = len(Lb)
    # one 3-cone per frequency: (gamma, 1 - k Re L, -k Im L)
    a = np.tile([0.0, 1.0, 0.0], n)
    A = np.zeros((n, 3, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = -Lb.real
    A[:, 2, 0] = -Lb.imag
    cones = [conic.Cone("soc", a[3 * i : 3 * i + 3], A[i]) for i in range(n)]
    cones.append(conic.Cone("nonneg", np.array([0.0, k_hi]), np.array([[1.0, 0.0], [-1.0, 0.0]])))
    errors = []
    for name in solvers:
        try:
            sol = conic.solve(np.array([0.0, 1.0]), cones, name)
        except conic.SolverFailed as exc:
            errors.append(f"{name}: {exc}")
            continue
        if sol.status in conic.OK:
            return float(np.clip(sol.x[0], 0.0, k_hi)), float(sol.x[1]), name
        errors.append(f"{name}: {sol.status}")
    raise JetracerError("the design objective's SOCP failed (" + "; ".join(errors) + ")")


def design_channel(
    name: str,
    vertices: Sequence[ChannelVertex],
    objective: DesignObjective,
    solvers: Sequence[str] = ("CLARABEL", "SCS"),
    learnable: bool = True,
) -> ChannelDesign:
    """(J1)-(J3) for one channel over its vertices (module docstring)."""
    o = objective
    vertices = tuple(vertices)
    dt = o.period
    if not learnable or not vertices:
        return ChannelDesign(
            name, False, 0.0, 0.0, 0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, vertices, ""
        )
    c = min_feedback(vertices, dt, o.alpha)
    wb, wf = o.band(), o.full()
    wb2, wf2 = o.band(CHECK_REFINE), o.full(CHECK_REFINE)
    w1 = np.array([o.w1])
    # the lead only multiplies by z^m: one response per vertex and grid
    grids = (wb, wf, wb2, wf2, w1)
    base = [np.concatenate([learning_response(v, dt, c, 0, w) for v in vertices]) for w in grids]
    zs = [np.tile(np.exp(1j * w * dt), len(vertices)) for w in grids]
    max_lead = o.max_lead
    if max_lead is None:
        max_lead = max(math.ceil((v.tau + v.delay) / dt - 1e-9) for v in vertices) + 2
    best = None
    for m in range(max_lead + 1):
        k, gamma, solver = _solve_k(zs[0] ** m * base[0], zs[1] ** m * base[1], o.k_max, solvers)
        if best is None or gamma < best[1] - _TIE:
            best = (m, gamma, k, solver)
    m, gamma, k, solver = best
    if k == 0.0:
        # nothing learned: K1 = -K2 Z Y^-1 (section 1) is zero on the channel too
        c, m = 0.0, 0
        base = [
            np.concatenate([learning_response(v, dt, 0.0, 0, w) for v in vertices]) for w in grids
        ]
    # numpy re-check on a denser grid (solver status is not proof)
    g_chk = float(np.abs(1 - k * zs[2] ** m * base[2]).max())
    grow = float(np.abs(1 - k * zs[3] ** m * base[3]).max())
    c_w1 = float(np.abs(1 - k * zs[4] ** m * base[4]).max())
    if grow > 1.0 + GROWTH_TOL:
        raise JetracerError(
            f"the design objective's {name} channel grows by {grow:.4g} per trial between "
            "the grid points of (J2); the frequency grid is too coarse for this model"
        )
    return ChannelDesign(
        name=name,
        learnable=True,
        k=k,
        c=c,
        lead=m,
        lead_s=m * dt,
        gamma=gamma,
        gamma_check=g_chk,
        growth_check=grow,
        contraction_w1=c_w1,
        decay=min(decay_rate(v, dt, c) for v in vertices),
        bandwidth=min(bandwidth(v, dt, c, wf2) for v in vertices),
        vertices=vertices,
        solver=solver,
    )


# ---------------------------------------------------------------------------------------
# The design model: the paper's LPV model with the car's actuator lags, per heading sector.


@dataclass(frozen=True)
class LagRange:
    """The lag model of ilc.lag (speed lag tau_v with delay delay_v, steering lag
    tau_delta, yaw gain) as a box of intervals (lo, hi): the design holds at every corner.
    The default is the kinematic model (no lag, yaw gain 1), the paper's."""

    tau_v: tuple[float, float] = (0.0, 0.0)  # s
    delay_v: tuple[float, float] = (0.0, 0.0)  # s
    tau_delta: tuple[float, float] = (0.0, 0.0)  # s
    yaw_gain: tuple[float, float] = (1.0, 1.0)  # 1
    pose_delay: tuple[float, float] = (0.0, 0.0)  # s, age of the measured pose (camera)

    def __post_init__(self) -> None:
        for name in ("tau_v", "delay_v", "tau_delta", "yaw_gain", "pose_delay"):
            raw = getattr(self, name)
            if isinstance(raw, int | float):
                raw = (raw, raw)
            lo, hi = (float(x) for x in raw)
            positive = name == "yaw_gain"
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise JetracerError(f"design lag {name} must be [lo, hi] with lo <= hi, got {raw}")
            if (positive and lo <= 0) or (not positive and lo < 0):
                bound = "> 0" if positive else ">= 0"
                raise JetracerError(f"design lag {name} must be {bound}, got {raw}")
            object.__setattr__(self, name, (lo, hi))

    @classmethod
    def of(cls, model: object) -> LagRange:
        """The single point of a LagModel (ilc.lag): every interval of zero width."""
        return cls(
            (model.tau_v,) * 2, (model.delay_v,) * 2, (model.tau_delta,) * 2, (model.yaw_gain,) * 2
        )

    @property
    def kinematic(self) -> bool:
        return (
            self.pose_delay == (0.0, 0.0)
            and self.tau_v == (0.0, 0.0)
            and self.delay_v == (0.0, 0.0)
            and self.tau_delta == (0.0, 0.0)
            and self.yaw_gain == (1.0, 1.0)
        )

    def speed_vertices(self) -> list[tuple[float, float]]:
        """(tau_v, delay) corners, each once; delay = delay_v + pose_delay."""
        return sorted(
            {(t, d + p) for t in self.tau_v for d in self.delay_v for p in self.pose_delay}
        )

    def steering_vertices(self) -> list[tuple[float, float, float]]:
        """(yaw_gain, tau_delta, pose_delay) corners, each once."""
        return sorted(
            {(g, t, p) for g in self.yaw_gain for t in self.tau_delta for p in self.pose_delay}
        )

    def to_dict(self) -> dict:
        keys = ("tau_v", "delay_v", "tau_delta", "yaw_gain", "pose_delay")
        return {k: list(getattr(self, k)) for k in keys}


#: headings per sector at which the speed channel's heading gain cos(theta - theta_c) is
#: sampled (plus the polytope vertices); as ilc.certificate.SECTOR_GRID.
HEADINGS_PER_SECTOR = 9


def start_window(lag: LagRange, v_start: float, v_peak: float) -> float:
    """The rectified start (ilc.options eq. R) that the lag model asks for, s.

    On [0, h) the learner aims at y_ref + phi, whose rate rises from 0 with the
    acceleration 4 rdot(0) / h at t = 0. The speed lag (tau_v, then the delay d) needs
    the command v_cmd = v + (tau_v + d) vdot to follow it, so v_cmd(0) = 4 (tau_v + d)
    v(0) / h; asking no more than the path's own peak speed v_peak at t = 0 gives

        h = 4 (tau_v + d)_max v(0) / v_peak     (0 without a speed lag: kinematic).
    """
    lagv = lag.tau_v[1] + lag.delay_v[1]  # the pose delay is no lag of the car
    if lagv <= 0 or v_peak <= 0:
        return 0.0
    return 4.0 * lagv * abs(v_start) / v_peak


_CACHE: dict[tuple, ChannelDesign] = {}


def sector_channels(
    lo: float,
    hi: float,
    vertices: Sequence[float],
    theta_c: float | None,
    learn_theta: bool,
    objective: DesignObjective,
    lag: LagRange,
    solvers: Sequence[str] = ("CLARABEL", "SCS"),
) -> tuple[ChannelDesign, ChannelDesign]:
    """The two channel designs of one heading sector [lo, hi): speed along the LMI's
    direction n(theta_c) (None: the LMI leaves position out) and yaw rate (learn_theta).

    Speed-channel vertices: heading gains cos(theta - theta_c) over HEADINGS_PER_SECTOR
    headings of the sector and the polytope vertices, times the (tau_v, delay_v +
    pose_delay) corners; yaw-channel vertices: the (yaw_gain, tau_delta, pose_delay)
    corners. A measured pose that is pose_delay old delays the error the update and K1
    see, which is a delay in (P) of both channels.
    """
    if theta_c is None:
        v_vert: tuple[ChannelVertex, ...] = ()
    else:
        heads = sorted({*map(float, vertices), *np.linspace(lo, hi, HEADINGS_PER_SECTOR).tolist()})
        # rounded so that sectors related by symmetry share one (cached) channel design
        gains = sorted({round(math.cos(h - theta_c), 9) for h in heads})
        v_vert = tuple(ChannelVertex(g, t, d) for g in gains for t, d in lag.speed_vertices())
    w_vert = (
        tuple(ChannelVertex(g, t, p) for g, t, p in lag.steering_vertices()) if learn_theta else ()
    )
    out = []
    for name, verts in (("speed", v_vert), ("yaw", w_vert)):
        key = (name, verts, objective, tuple(solvers))
        if key not in _CACHE:
            _CACHE[key] = design_channel(name, verts, objective, solvers, learnable=bool(verts))
        out.append(_CACHE[key])
    return out[0], out[1]


def channel_gains(
    theta_c: float | None, speed: ChannelDesign, yaw: ChannelDesign
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K1, K2 (2, 3) and the lead (2,) s of the channel designs:
    K2 = [[k_v n', 0], [0, 0, k_w]], K1 = -[[c_v n', 0], [0, 0, c_w]], n = n(theta_c)."""
    K1, K2 = np.zeros((2, 3)), np.zeros((2, 3))
    if theta_c is not None and speed.learnable:
        n = np.array([math.cos(theta_c), math.sin(theta_c)])
        K2[0, :2] = speed.k * n
        K1[0, :2] = -speed.c * n
    if yaw.learnable:
        K2[1, 2] = yaw.k
        K1[1, 2] = -yaw.c
    return K1 + 0.0, K2 + 0.0, np.array([speed.lead_s, yaw.lead_s])
