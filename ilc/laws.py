"""Baseline learning laws a user would pick instead of the paper's DLRP law, the table of
every law and the one factory that reads it.

Every law implements `ilc.update.LearningLaw` (a `name` and `controller(prev, reference)`).
This module holds Arimoto-type ILC with learning matrices in the reference heading frame
and an optional current-trial feedback like the paper's K1 (`ArimotoLaw`), norm-optimal
ILC on the lifted linearisation of eq. (23) (`NormOptimalLaw`: closed form or, with input
limits, a QP) and pure pursuit with the reference speed, the floor a user gets without ILC
(`PurePursuitLaw`). `LAWS` declares each law once (name, options dataclass, learning
models, builder, what a run makes for it, the paper's `ilc.update.DLRPLaw` among them);
`make_law` builds any of them, and the law list, `LAW_OPTIONS` and `LAW_MODELS` are read
from it.

All laws work on the uniform trial grid t_j = j dt, j = 0..S-1, with the conventions of
the package docstring. ilc/ does not import sim/: the factory takes any reference with
`time`, `state`, `inputs` (sim.scenario.references.ReferenceSamples) and any vehicle with
`wheelbase`, `delta_max`, `v_min`, `v_max` (sim.robots.vehicle.VehicleParams).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol

import numpy as np

from ilc.errors import JetracerError
from ilc.fields import LONGEST_TRIAL, Bound, param
from ilc.lifted import LTVModel, lifted_unicycle, unicycle_model
from ilc.options import LearningOptions, VehicleLike
from ilc.trial import TrialData
from ilc.update import (
    DLRPLaw,
    FeedforwardController,
    GainSchedule,
    LawBase,
    LearningLaw,
    _UniformTable,
    seen_state,
)

if TYPE_CHECKING:  # ilc.noilc imports cvxpy: loaded only when a norm-optimal law is built
    from ilc.lag import LagModel
    from ilc.noilc import NOILCQP, InputPolytope, NOILCStep

Frame = Literal["body", "world"]
Linearize = Literal["reference", "previous"]


class ReferenceLike(Protocol):
    """What the factory needs of a sampled reference (sim.scenario.references.ReferenceSamples)."""

    time: np.ndarray  # (S,) s
    state: np.ndarray  # (S, 3) [x, y, theta]

    @property
    def inputs(self) -> np.ndarray: ...  # (S, 2) [v, omega] driving the reference


def heading_frame(theta: np.ndarray) -> np.ndarray:
    """T(theta) (S, 3, 3): world error [e_x, e_y, e_theta] -> [e_long, e_lat, e_theta].

    e_long = cos(th) e_x + sin(th) e_y (along the reference heading, positive when the car
    lags), e_lat = -sin(th) e_x + cos(th) e_y (to the left of the reference heading).
    """
    th = np.asarray(theta, float)
    c, s = np.cos(th), np.sin(th)
    T = np.zeros((th.size, 3, 3))
    T[:, 0, 0], T[:, 0, 1] = c, s
    T[:, 1, 0], T[:, 1, 1] = -s, c
    T[:, 2, 2] = 1.0
    return T


def arimoto_update(
    u: np.ndarray,
    e: np.ndarray,
    gamma_p: np.ndarray,
    gamma_d: np.ndarray | None = None,
    dt: float = 1.0,
    lead: int = 1,
) -> np.ndarray:
    """P/PD-type update on a sampled trial (Arimoto et al. 1984; Bristow et al. 2006, eq. 8):

        u_{k+1}(t_j) = u_k(t_j) + Gamma_p e_k(t_{j+l})
                       + Gamma_d (e_k(t_{j+l}) - e_k(t_{j+l-1})) / dt

    with l = `lead` samples (l = 1 for a plant of relative degree one under zero-order hold,
    whose e(t_{j+1}) is the first sample u(t_j) moves). Indices past the end are held at the
    last sample. u (S, m), e (S, p); gamma (m, p) or time-varying (S, m, p), the entry at
    the sample of the error it multiplies; gamma_p in input units per error unit, gamma_d
    in s times that. Works for any m, p (the linear test plants use it directly).
    """
    u, e = np.asarray(u, float), np.asarray(e, float)
    S, m = u.shape
    p = e.shape[1]
    j = np.arange(S)
    i1 = np.clip(j + lead, 0, S - 1)
    i0 = np.clip(j + lead - 1, 0, S - 1)
    gp = np.broadcast_to(np.asarray(gamma_p, float), (S, m, p))
    out = u + np.einsum("sij,sj->si", gp[i1], e[i1])
    if gamma_d is not None:
        gd = np.broadcast_to(np.asarray(gamma_d, float), (S, m, p))
        out += np.einsum("sij,sj->si", gd[i1], (e[i1] - e[i0]) / dt)
    return out


class FeedbackILCController:
    """u(t) = u_ff(t) + K(t) (x - x_k(t)): learned feedforward plus current-trial feedback
    on the trial-to-trial state difference (the form of the paper's K1 term, eq. 28).

    ff (S, 2), prev_state (S, 3), K (S, 2, 3); all linearly interpolated on the grid.
    """

    def __init__(
        self, time: np.ndarray, ff: np.ndarray, prev_state: np.ndarray, K: np.ndarray
    ) -> None:
        dt = float(time[1] - time[0])
        self._ff = _UniformTable(dt, np.asarray(ff, float))
        self._prev = np.asarray(prev_state, float)
        self._K = np.asarray(K, float).reshape(len(time), 6)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        i, frac = self._ff.index(t)
        dx = np.asarray(x, float) - self._ff.at(i, frac, self._prev)
        K = self._ff.at(i, frac, self._K).reshape(2, 3)
        return self._ff.at(i, frac) + K @ dx


def _zeros23() -> np.ndarray:
    return np.zeros((2, 3))


@dataclass(frozen=True)
class ArimotoLaw(LawBase):
    """P-type (gamma_d = 0) or PD-type ILC (Arimoto, Kawamura and Miyazaki 1984):

        u_{k+1}(t_j) = u_k(t_j) + Gamma_p(t) e_k(t_{j+l}) + Gamma_d(t) edot_k(t_{j+l})
                       + K(t) (x_{k+1}(t_j) - x_k(t_j)),

    edot_k the backward difference at t_{j+l} (`arimoto_update`), l = `lead` samples.

    frame "body": the matrices act on the error in the reference heading frame,
    Gamma(t) = Gamma_body T(theta_ref(t)) (`heading_frame`): columns [e_long, e_lat,
    e_theta], so row v = [k_long, 0, 0] turns the along-track error into speed and row
    omega = [0, k_lat, k_head] the lateral and heading errors into turn rate. frame
    "world": columns [e_x, e_y, e_theta] as for the paper's K2.

    Defaults of the factory (2, 3), body frame, rows [v, omega]:
    "p":  gamma_p = [[0.5, 0, 0], [0, 0, 0.5]] (units of [[1/s, -, -], [-, rad/(m s),
          1/s]], the same for every gamma_p below): along-track error -> v, heading
          error -> omega, the two relative-degree-one channels; the lateral error is left
          to the coupling theta -> (x, y), as in the paper's K2.
    "pd": gamma_p = [[0.1, 0, 0], [0, 0, 0.1]] (1/s), gamma_d = [[0.5, 0, 0], [0, 0.2, 0.5]]
          (-, rad/m, -). The D part on e_long and e_theta is Arimoto's D-type on a
          relative-degree-one (integrator) channel, |1 - CB Gamma_d| = 0.5: it removes about
          half of that error per trial at every frequency; e_lat gets a smaller D weight.
    P on an integrator channel is not monotone: |1 - gamma/(i w)| > 1 at every frequency
    w, so the error can grow for a while before the finite horizon makes it converge
    (Bristow, Tharayil and Alleyne 2006, sec. III); keep gamma_p T of order one for a trial
    of T seconds, or add current-trial feedback.

    feedback K_body (2, 3) (body or world frame as above), default 0: current-trial
    feedback on x_{k+1} - x_k; like the paper's K1 it must be negative (damping), e.g.
    [[-1, 0, 0], [0, -1, -1]]. It vanishes once trials repeat, so the learned input is
    pure feedforward.
    """

    schedule: ClassVar[GainSchedule | None] = None  # no heading-sector gains

    gamma_p: np.ndarray
    gamma_d: np.ndarray = field(default_factory=_zeros23)
    feedback: np.ndarray = field(default_factory=_zeros23)
    frame: Frame = "body"
    lead: int = 1
    name: str = "p"

    def __post_init__(self) -> None:
        for key in ("gamma_p", "gamma_d", "feedback"):
            M = np.asarray(getattr(self, key), float)
            if M.shape != (2, 3) or not np.all(np.isfinite(M)):
                raise JetracerError(f"law '{self.name}': {key} must be a finite 2x3 matrix")
            object.__setattr__(self, key, M)
        if self.frame not in ("body", "world"):
            raise JetracerError(f"law '{self.name}': frame must be 'body' or 'world'")
        if not (isinstance(self.lead, int) and self.lead >= 0):
            raise JetracerError(f"law '{self.name}': lead must be an integer >= 0 samples")

    def gains(self, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gamma_p(t), Gamma_d(t), K(t) in the world frame, each (S, 2, 3)."""
        S = len(reference)
        if self.frame == "world":
            T = np.broadcast_to(np.eye(3), (S, 3, 3))
        else:
            T = heading_frame(np.asarray(reference, float)[:, 2])
        return tuple(M @ T for M in (self.gamma_p, self.gamma_d, self.feedback))

    def feedforward(self, prev: TrialData, reference: np.ndarray) -> np.ndarray:
        """u_k + Gamma_p e_k + Gamma_d edot_k, shifted by the lead, shape (S, 2)."""
        gp, gd, _ = self.gains(reference)
        return arimoto_update(prev.input, prev.error, gp, gd, prev.dt, self.lead)

    def controller(
        self, prev: TrialData, reference: np.ndarray
    ) -> FeedforwardController | FeedbackILCController:
        ff = self.feedforward(prev, reference)
        if not np.any(self.feedback):
            return FeedforwardController(prev.time, ff)
        _, _, K = self.gains(reference)
        return FeedbackILCController(prev.time, ff, seen_state(prev), K)


@dataclass(frozen=True)
class NormOptimalLaw(LawBase):
    """Norm-optimal ILC (Amann, Owens and Rogers 1996) on the linearised unicycle.

    Model: eq. (23) linearised along a trajectory, A(t) = [[0, 0, -v sin th],
    [0, 0, v cos th], [0, 0, 0]], B(t) = B(th), discretised exactly for the zero-order-hold
    step (the Jacobian of the exact arc, `ilc.lifted.unicycle_arc_jacobians`), lifted to
    e = e0 - G du over outputs t_1..t_{S-1} and inputs t_0..t_{S-2}. Update (ilc.noilc):

        u_{k+1} = u_k + argmin_du ||e_k - G du||_Q^2 + ||du||_R^2 + ||u_k + du||_S^2,

    e_k the measured error of trial k. The last input sample (never applied under ZOH)
    copies the one before it.

    q (3,) weights on [e_x, e_y, e_theta] per sample (1/m^2, 1/m^2, 1/rad^2), default
    [1, 1, 1]; r (2,) on [dv, domega] per sample ((s/m)^2, (s/rad)^2), default
    [1e-3, 1e-3]. For an integrator channel G has singular values ~ 1/w at frequency w
    (rad/s), so a mode contracts per trial by 1/(1 + q / (r w^2)): the default q/r = 1000
    halves the error per trial up to about sqrt(q/r) ~ 30 rad/s and leaves higher
    frequencies (model error, noise) nearly alone. Per-sample sums, so the same weights
    mean the same on any sample period. s (2,) on [v, omega], default 0 (with s > 0 the
    error no longer goes to zero: the fixed point trades error against input size).

    linearize "reference" (default): along the reference states and the inputs that drive
    it; G and the Cholesky factor are built once. "previous": along the last trial's
    measured states and inputs, rebuilt every trial (a Newton-type ILC, more robust to a
    far first trial, about 0.1 s per trial for 400 samples).

    limits: None (closed form) or per-sample constraints on u_{k+1} (`vehicle_polytope`:
    v_min <= v <= v_max, |omega| <= v tan(delta_max)/L, exact in v); then the update is a
    QP solved by cvxpy with `solver`.
    """

    schedule: ClassVar[GainSchedule | None] = None  # no heading-sector gains

    reference_state: np.ndarray
    reference_input: np.ndarray
    dt: float
    q: np.ndarray = field(default_factory=lambda: np.array([1.0, 1.0, 1.0]))
    r: np.ndarray = field(default_factory=lambda: np.array([1e-3, 1e-3]))
    s: np.ndarray = field(default_factory=lambda: np.zeros(2))
    linearize: Linearize = "reference"
    limits: InputPolytope | None = None
    solver: str = "CLARABEL"
    name: str = "noilc"
    lag: LagModel | None = None
    identify: bool = False
    model_name: str = "unicycle"
    start_speed: float = 0.0
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for key, n, positive in (("q", 3, False), ("r", 2, True), ("s", 2, False)):
            w = np.asarray(getattr(self, key), float)
            if w.shape != (n,) or not np.all(np.isfinite(w)):
                raise JetracerError(f"law 'noilc': {key} must be {n} finite numbers")
            if np.any(w <= 0) if positive else np.any(w < 0):
                raise JetracerError(
                    f"law 'noilc': {key} must be {'> 0' if positive else '>= 0'}, got {w.tolist()}"
                )
            object.__setattr__(self, key, w)
        if self.linearize not in ("reference", "previous"):
            raise JetracerError("law 'noilc': linearize must be 'reference' or 'previous'")
        xs = np.asarray(self.reference_state, float)
        us = np.asarray(self.reference_input, float)
        if xs.ndim != 2 or xs.shape[1] != 3 or us.shape != (len(xs), 2) or len(xs) < 3:
            raise JetracerError("law 'noilc': reference state (S, 3) and input (S, 2), S >= 3")
        object.__setattr__(self, "reference_state", xs)
        object.__setattr__(self, "reference_input", us)

    def lag_model(self, lag: LagModel) -> LTVModel:
        """The lag model (ilc.lag) along the reference in this law's (v, omega): its discrete
        LTV model in the commands (v, delta) with B_j times d(v, delta)/d(v, omega) at the
        reference's commands (the plant's delta = arctan(omega L / v), eq. 25; v floored at
        0.05 m/s, where the derivative stays finite)."""
        from ilc.lag import discrete_model, trajectory_from_path

        t = np.arange(len(self.reference_state)) * self.dt
        v, w = self.reference_input[:, 0], self.reference_input[:, 1]
        lags, cmds = trajectory_from_path(lag, t, v, w)
        xs = np.column_stack([self.reference_state, lags])
        model = discrete_model(lag, xs[:-1], cmds[:-1], self.dt, self.start_speed)
        vc = np.maximum(cmds[:-1, 0], 0.05)
        wc = vc * np.tan(cmds[:-1, 1]) / lag.wheelbase
        L = lag.wheelbase
        den = vc**2 + (wc * L) ** 2
        D = np.zeros((len(vc), 2, 2))
        D[:, 0, 0] = 1.0
        D[:, 1, 0] = -wc * L / den  # d delta / d v
        D[:, 1, 1] = vc * L / den  # d delta / d omega
        return LTVModel(model.A, np.einsum("jnm,jmk->jnk", model.B, D), model.C)

    def solver_for(self, state: np.ndarray, inputs: np.ndarray) -> NOILCStep | NOILCQP:
        """The update du(e, u) for the model linearised along a trial's state (S, 3) and
        input (S, 2) (its steps 0..S-2): closed form on G, or the constrained QP. With a lag
        model (ilc.model "bicycle" or "lag") along the reference, `lag_model`."""
        from ilc.noilc import NOILCQP, NOILCStep

        if self.lag is not None:
            model = self.lag_model(self._cache.get("lag", self.lag))
            if self.limits is None:
                return NOILCStep(model.lifted(), self.q, self.r, self.s)
            return NOILCQP(model, self.q, self.r, self.s, self.limits, self.solver)
        if self.limits is None:
            return NOILCStep(
                lifted_unicycle(state[:-1], inputs[:-1], self.dt), self.q, self.r, self.s
            )
        model = unicycle_model(state[:-1], inputs[:-1], self.dt)
        return NOILCQP(model, self.q, self.r, self.s, self.limits, self.solver)

    def _update(self, prev: TrialData) -> NOILCStep | NOILCQP:
        if self.identify and "lag" not in self._cache:  # the lags fitted to trial 1
            from ilc.identify import identify

            applied = prev.extras.get("applied_input", prev.input)
            w0 = float(self.reference_input[0, 1]) if self.start_speed > 0 else 0.0
            self._cache["lag"] = identify(
                prev.state, applied, self.dt, self.lag.wheelbase, self.start_speed, w0, False
            ).model
            self._cache["fit_pose"], self._cache["fit_command"] = (
                np.array(prev.state),
                np.array(applied),
            )
        if self.linearize == "previous":
            return self.solver_for(prev.state, prev.input)
        if "reference" not in self._cache:
            self._cache["reference"] = self.solver_for(self.reference_state, self.reference_input)
        return self._cache["reference"]

    def next_input(self, prev: TrialData) -> np.ndarray:
        """u_{k+1} (S, 2) from trial k."""
        if len(prev.time) != len(self.reference_state):
            raise JetracerError(
                f"law 'noilc' was built for {len(self.reference_state)} samples, "
                f"the trial has {len(prev.time)}"
            )
        from ilc.noilc import one_blas_thread

        with one_blas_thread():  # bit-identical for any BLAS thread count
            du = self._update(prev)(prev.error[1:].ravel(), prev.input[:-1].ravel())
        u = np.array(prev.input, float)
        u[:-1] += du.reshape(-1, 2)
        u[-1] = u[-2]
        return u

    def controller(self, prev: TrialData, reference: np.ndarray) -> FeedforwardController:
        del reference  # the model holds it (linearize="reference") or uses the last trial
        return FeedforwardController(prev.time, self.next_input(prev))

    def memory(self) -> dict[str, np.ndarray]:
        """The lag model identified from trial 1 and that trial's pose and commands
        (ilc.memory); nothing for a law that identifies nothing (the model is its own)."""
        from ilc.memory import pack

        out: dict[str, np.ndarray] = {}
        for key in ("lag", "fit_pose", "fit_command"):
            out.update(pack(key, self._cache.get(key)))
        return out

    def restore(self, memory: dict[str, np.ndarray]) -> None:
        from ilc.memory import refuse_foreign, unpack, unpack_onto

        refuse_foreign(self.name, memory, ("lag", "fit_pose", "fit_command"))
        if unpack(memory, "lag"):
            if self.lag is None:
                raise JetracerError(
                    f"the saved state holds a lag model, which law '{self.name}' on the "
                    f"{self.model_name} model does not use; it was written for another law"
                )
            self._cache.clear()
            self._cache["lag"] = unpack_onto(self.lag, memory, "lag")
        for key in ("fit_pose", "fit_command"):
            if key in memory:
                self._cache[key] = np.array(memory[key])


class PurePursuitController:
    """Pure pursuit on the reference path with the reference speed (no learning).

    v = v_ref(t). Steering: the closest reference point to the car within +-window
    samples of the time index, then the first point ahead of it at least L_d from the car
    (L_d = max(lookahead_min, lookahead_time v_ref(t))); with alpha the bearing of that
    point from the car's heading and l its distance, curvature kappa = 2 sin(alpha) / l
    (Coulter 1992), clipped to +-kappa_max = tan(delta_max)/L; omega = v kappa, which is
    v tan(delta)/L with delta = arctan(L kappa) (eq. 24).
    """

    def __init__(
        self,
        time: np.ndarray,
        reference: np.ndarray,
        speed: np.ndarray,
        kappa_max: float,
        lookahead_min: float,
        lookahead_time: float,
        window: int,
    ) -> None:
        dt = float(time[1] - time[0])
        self._speed = _UniformTable(dt, np.asarray(speed, float)[:, None])
        self._path = np.asarray(reference, float)[:, :2]
        self._kmax = kappa_max
        self._lmin, self._ltime = lookahead_min, lookahead_time
        self._window = window

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        i, frac = self._speed.index(t)
        v = float(self._speed.at(i, frac)[0])
        S, W = len(self._path), self._window
        lo, hi = max(0, i - W), min(S, i + W + 1)
        d2 = np.sum((self._path[lo:hi] - x[:2]) ** 2, axis=1)
        near = lo + int(np.argmin(d2))
        ahead = self._path[near : min(S, near + 2 * W + 1)] - x[:2]
        dist = np.hypot(ahead[:, 0], ahead[:, 1])
        look = max(self._lmin, self._ltime * v)
        far = np.flatnonzero(dist >= look)
        k = int(far[0]) if far.size else len(dist) - 1
        gx, gy = ahead[k]
        ell = dist[k]
        if ell < 1e-9:
            return np.array([v, 0.0])
        alpha = np.arctan2(gy, gx) - x[2]
        kappa = min(max(2.0 * np.sin(alpha) / ell, -self._kmax), self._kmax)
        return np.array([v, v * kappa])


@dataclass(frozen=True)
class PurePursuitLaw(LawBase):
    """The no-learning floor: every trial, including the first, runs the same pure-pursuit
    tracker (`PurePursuitController`); nothing is learned between trials.

    speed (S,) m/s: v_ref on the trial grid; kappa_max (1/m) = tan(delta_max)/L;
    lookahead_min 0.25 m and lookahead_time 0.25 s: L_d = max(0.25 m, 0.25 s * v_ref),
    about one car length at 1 m/s; search_window 1 s: the
    closest point is searched within +-1 s of the reference time, so crossing paths
    (Lissajous) do not make it jump to the other branch.
    """

    schedule: ClassVar[GainSchedule | None] = None  # no heading-sector gains

    speed: np.ndarray
    dt: float
    kappa_max: float
    lookahead_min: float = 0.25
    lookahead_time: float = 0.25
    search_window: float = 1.0
    name: str = "feedback"

    def __post_init__(self) -> None:
        for key in ("lookahead_min", "lookahead_time", "search_window", "kappa_max"):
            val = getattr(self, key)
            if not (np.isfinite(val) and val > 0):
                raise JetracerError(f"law 'feedback': {key} must be > 0, got {val}")

    def tracker(self, time: np.ndarray, reference: np.ndarray) -> PurePursuitController:
        window = max(1, int(round(self.search_window / self.dt)))
        return PurePursuitController(
            time,
            reference,
            self.speed,
            self.kappa_max,
            self.lookahead_min,
            self.lookahead_time,
            window,
        )

    def first_controller(
        self, time: np.ndarray, first_input: np.ndarray, reference: np.ndarray
    ) -> PurePursuitController:
        del first_input  # the tracker ignores u_1
        return self.tracker(time, reference)

    def controller(self, prev: TrialData, reference: np.ndarray) -> PurePursuitController:
        return self.tracker(prev.time, reference)


# ---------------------------------------------------------------------------------------
# Options of each law (the scenario's [ilc.options], typed by ilc.law) and the one factory

_LAG_KEYS = ("tau_v", "delay_v", "tau_delta", "yaw_gain")
Matrix = tuple[tuple[float, ...], ...]  # a 2x3 matrix as TOML writes it: [[..], [..]]


def _m(rows: np.ndarray) -> Matrix:
    return tuple(tuple(float(x) for x in row) for row in rows)


_ZERO23: Matrix = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
_FRAME_DOC = "body (columns e_long, e_lat, e_theta in the reference heading frame) | world"
_FEEDBACK_DOC = "current-trial feedback K (2x3, rows v, omega; negative = damping), default 0"
_LEAD_DOC = "samples l: the update reads the error at t_{j+l}"
_IDENTIFY_DOC = (
    "fit the lag model to trial 1 (default: true for ilc.model = 'lag' when no lag key is "
    "given, else false)"
)
_LAG_DOC = "%s of ilc.model = 'lag' (ilc.lag.LagModel; default: identified from trial 1)"
# Physical bounds of the law options (ilc.fields.Bound; the scenario reader applies them)
# learning and feedback gains per second: |gain| dt of order one already overshoots
_GAIN = Bound(-100.0, 100.0, "per-second gains of order one (defaults 0.1 to 0.5)")
# the error is read l samples ahead, held at the trial's end: more than a trial reads nothing
_LEAD = Bound(0, 1_000_000, "samples: 1 for relative degree one; fewer than the trial's")
# only the ratios of the norm-optimal weights count; 1e6 keeps the solve well conditioned
_WEIGHT = Bound(0.0, 1e6, "relative weights (defaults 1 and 1e-3): only their ratios count")
# the MuJoCo car's identified lags (sim.scenario.config.MUJOCO_LAG): 0.23 s speed, 0.03 s steering
_LAG_S = Bound(0.0, 10.0, "s: the car's speed lag is about 0.23 s, its steering lag 0.03 s")


def _check_matrices(obj: Any, law: str, keys: tuple[str, ...]) -> None:
    for key in keys:
        object.__setattr__(obj, key, _m(_matrix(law, key, getattr(obj, key))))
    lead = getattr(obj, "lead", 0)
    if isinstance(lead, bool) or not isinstance(lead, int) or lead < 0:
        raise JetracerError(
            f"[ilc] lead for law '{law}' must be an integer >= 0 (samples), got {lead!r}"
        )
    _choice(law, "frame", obj.frame, ("body", "world"))


@dataclass(frozen=True)
class POptions:
    """Options of law "p" (ArimotoLaw with gamma_d = 0)."""

    gamma_p: Matrix = param(
        _m(np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 0.5]])),
        "1/s, rad/(m s), 1/s",
        "P learning matrix Gamma_p (2x3, rows v, omega); see ArimotoLaw",
        bound=_GAIN,
    )
    feedback: Matrix = param(_ZERO23, "", _FEEDBACK_DOC, bound=_GAIN)
    frame: str = param("body", "", _FRAME_DOC)
    lead: int = param(1, "", _LEAD_DOC, bound=_LEAD)

    def __post_init__(self) -> None:
        _check_matrices(self, "p", ("gamma_p", "feedback"))


@dataclass(frozen=True)
class PDOptions:
    """Options of law "pd" (ArimotoLaw)."""

    gamma_p: Matrix = param(
        _m(np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.1]])),
        "1/s, rad/(m s), 1/s",
        "P learning matrix Gamma_p (2x3, rows v, omega); see ArimotoLaw",
        bound=_GAIN,
    )
    gamma_d: Matrix = param(
        _m(np.array([[0.5, 0.0, 0.0], [0.0, 0.2, 0.5]])),
        "-, rad/m, -",
        "D learning matrix Gamma_d (2x3, rows v, omega); see ArimotoLaw",
        bound=_GAIN,
    )
    feedback: Matrix = param(_ZERO23, "", _FEEDBACK_DOC, bound=_GAIN)
    frame: str = param("body", "", _FRAME_DOC)
    lead: int = param(1, "", _LEAD_DOC, bound=_LEAD)

    def __post_init__(self) -> None:
        _check_matrices(self, "pd", ("gamma_p", "gamma_d", "feedback"))


@dataclass(frozen=True)
class _LagOptions:
    """The keys of a law that learns on the lag model (ilc.model = "lag"): the model's
    parameters, or identify it from trial 1 (`_lag_model`)."""

    identify: bool | None = param(None, "", _IDENTIFY_DOC)
    tau_v: float | None = param(None, "s", _LAG_DOC % "speed lag", bound=_LAG_S)
    delay_v: float | None = param(None, "s", _LAG_DOC % "speed delay", bound=_LAG_S)
    tau_delta: float | None = param(None, "s", _LAG_DOC % "steering lag", bound=_LAG_S)
    yaw_gain: float | None = param(
        None,
        "",
        _LAG_DOC % "yaw gain",
        bound=Bound(1e-3, 10.0, "yaw rate over the kinematic one, about 1"),
    )


@dataclass(frozen=True)
class NOILCOptions(_LagOptions):
    """Options of law "noilc" (NormOptimalLaw)."""

    q: tuple[float, ...] = param(
        (1.0, 1.0, 1.0),
        "1/m^2, 1/m^2, 1/rad^2",
        "error weights on [e_x, e_y, e_theta] per sample",
        bound=_WEIGHT,
    )
    r: tuple[float, ...] = param(
        (1e-3, 1e-3),
        "(s/m)^2, (s/rad)^2",
        "input-change weights on [dv, domega] per sample",
        bound=_WEIGHT,
    )
    s: tuple[float, ...] = param(
        (0.0, 0.0), "", "input-size weights on [v, omega] (0: none)", bound=_WEIGHT
    )
    linearize: str = param(
        "reference", "", "reference (G built once) | previous (along the last trial)"
    )
    limits: bool = param(False, "", "constrain u_{k+1} to the vehicle limits (a QP)")
    solver: str = param("CLARABEL", "", "QP solver with limits: CLARABEL | OSQP")

    def __post_init__(self) -> None:
        for key, n in (("q", 3), ("r", 2), ("s", 2)):
            object.__setattr__(
                self, key, tuple(float(x) for x in _vector("noilc", key, getattr(self, key), n))
            )
        _choice("noilc", "linearize", self.linearize, ("reference", "previous"))
        if not isinstance(self.limits, bool):
            raise JetracerError(
                f"[ilc] limits for law 'noilc' must be true or false, got {self.limits!r}"
            )
        _choice("noilc", "solver", self.solver, ("CLARABEL", "OSQP"))
        _check_lag_keys(self, "noilc")


@dataclass(frozen=True)
class _BoxOptions(_LagOptions):
    """The step and safeguard keys noilc_box and noilc_wheels share (ilc.model_ilc)."""

    r_scale: float | None = param(
        None,
        "",
        "step weight relative to the model's gain (default 0.1, ilc.model_ilc)",
        bound=Bound(1e-6, 1e6, "x the model's gain; 0.1 by default"),
    )
    reject_ratio: float | None = param(
        None,
        "",
        "a trial above this x the best RMS error is not learned from (default 1.2)",
        bound=Bound(1.0, 1e6, "x the best RMS error; 1e6 rejects nothing"),
    )
    min_step: float | None = param(
        None,
        "",
        "smallest step fraction after repeated rejections (default 1/16)",
        bound=Bound(1e-6, 1.0, "a fraction of the full step"),
    )


@dataclass(frozen=True)
class NoilcBoxOptions(_BoxOptions):
    """Options of law "noilc_box" (ilc.model_ilc.BoxNOILCLaw and its Safeguards). None: the
    default that follows from the car and the floor, stated per key."""

    q_theta: float | None = param(
        None,
        "m^2/rad^2",
        "heading weight relative to position (default L^2, the wheelbase)",
        bound=Bound(1e-6, 1e6, "m^2/rad^2: L^2 = 0.02 by default; only ratios count"),
    )
    launch_time: float | None = param(
        None,
        "s",
        "length of the capped launch window (default 0.3, ~1.5 speed lags)",
        bound=Bound(0.0, LONGEST_TRIAL, "s: a window of the trial, which lasts at most an hour"),
    )
    launch_accel: float | None = param(
        None,
        "m/s^2",
        "lateral acceleration the launch may ask (default half of mu g, mu = plant.friction)",
        bound=Bound(1e-3, 100.0, "m/s^2: mu g is 9.8 on a dry floor"),
    )

    def __post_init__(self) -> None:
        _check_optional_numbers(
            self, "noilc_box", ("launch_time", "launch_accel", "reject_ratio", "min_step")
        )
        for key in ("q_theta", "r_scale"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _number("noilc_box", key, getattr(self, key)))
        _check_lag_keys(self, "noilc_box")


@dataclass(frozen=True)
class NoilcWheelsOptions(_BoxOptions):
    """Options of law "noilc_wheels" (ilc.wheel_ilc.WheelBoxNOILCLaw): noilc_box's on a
    differential-drive robot; tau_delta is the yaw-rate lag, delay_v must be 0 (the model
    has no dead time)."""

    q_theta: float | None = param(
        None,
        "m^2/rad^2",
        "heading weight relative to position (default b^2, the track)",
        bound=Bound(1e-6, 1e6, "m^2/rad^2: b^2 = 0.0144 by default; only ratios count"),
    )

    def __post_init__(self) -> None:
        _check_optional_numbers(self, "noilc_wheels", ("reject_ratio", "min_step"))
        for key in ("q_theta", "r_scale"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _number("noilc_wheels", key, getattr(self, key)))
        _check_lag_keys(self, "noilc_wheels")
        if self.delay_v not in (None, 0, 0.0):
            raise JetracerError(
                "[ilc] law 'noilc_wheels' models no speed delay (the wheel loops have none); "
                "drop delay_v"
            )


@dataclass(frozen=True)
class FeedbackOptions:
    """Options of law "feedback" (PurePursuitLaw)."""

    lookahead_min: float = param(
        0.25,
        "m",
        "shortest look-ahead distance L_d",
        bound=Bound(1e-3, 100.0, "m: pure pursuit looks a car length to a few metres ahead"),
    )
    lookahead_time: float = param(
        0.25,
        "s",
        "look-ahead time: L_d = max(min, time v_ref)",
        bound=Bound(1e-3, 100.0, "s: L_d = time x v_ref, a fraction of a second of path"),
    )
    search_window: float = param(
        1.0,
        "s",
        "closest point searched within +- this of t",
        bound=Bound(1e-3, LONGEST_TRIAL, "s: a window of the trial, which lasts at most an hour"),
    )

    def __post_init__(self) -> None:
        for key in ("lookahead_min", "lookahead_time", "search_window"):
            object.__setattr__(self, key, _number("feedback", key, getattr(self, key)))


def _matrix(name: str, key: str, value: Any) -> np.ndarray:
    try:
        M = np.asarray(value, float)
    except (TypeError, ValueError):
        M = None
    if M is None or M.shape != (2, 3) or not np.all(np.isfinite(M)):
        raise JetracerError(
            f"[ilc] {key} for law '{name}' must be a 2x3 array of numbers "
            f"(rows v, omega; columns e_x|e_long, e_y|e_lat, e_theta), got {value!r}"
        )
    return M


def _vector(name: str, key: str, value: Any, n: int) -> np.ndarray:
    try:
        w = np.asarray(value, float)
    except (TypeError, ValueError):
        w = None
    if w is None or w.shape != (n,) or not np.all(np.isfinite(w)):
        raise JetracerError(f"[ilc] {key} for law '{name}' must be {n} numbers, got {value!r}")
    return w


def _number(name: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise JetracerError(f"[ilc] {key} for law '{name}' must be a number > 0, got {value!r}")
    return float(value)


def _choice(name: str, key: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise JetracerError(
            f"[ilc] {key} for law '{name}' must be one of {', '.join(allowed)}; got {value!r}"
        )
    return str(value)


# Default learning matrices (body frame) of ArimotoLaw: (gamma_p, gamma_d) per law.
DEFAULT_GAINS: dict[str, tuple[np.ndarray, np.ndarray]] = {
    "p": (np.array(POptions().gamma_p), np.zeros((2, 3))),
    "pd": (np.array(PDOptions().gamma_p), np.array(PDOptions().gamma_d)),
}


GRAVITY = 9.81  # m/s^2


def _check_optional_numbers(opts: Any, name: str, keys: tuple[str, ...]) -> None:
    """Each of `keys` of the options `opts` of law `name` is None (not given) or a number."""
    for key in keys:
        value = getattr(opts, key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise JetracerError(f"[ilc] {key} for law '{name}' must be a number, got {value!r}")


def _check_lag_keys(opts: Any, name: str) -> None:
    if opts.identify is not None and not isinstance(opts.identify, bool):
        raise JetracerError(f"[ilc] identify for law '{name}' must be true or false")
    _check_optional_numbers(opts, name, _LAG_KEYS)


def law_model(name: str, model: str | None) -> str:
    """The learning model of law `name` (LAW_MODELS): `model`, or the law's default when
    None; a model the law cannot use raises JetracerError naming the ones it can."""
    model = model or LAW_MODELS[name][0]
    if model not in LAW_MODELS[name]:
        raise JetracerError(
            f"ilc.model '{model}' does not apply to law '{name}'; use "
            + " or ".join(LAW_MODELS[name])
        )
    return model


def _given_lags(opts: Any) -> dict[str, Any]:
    """The lag keys (tau_v, delay_v, tau_delta, yaw_gain) the options give."""
    return {k: getattr(opts, k) for k in _LAG_KEYS if getattr(opts, k) is not None}


def lag_identifies(model: str, opts: Any) -> bool:
    """Whether a law on learning model `model` with options `opts` (a law with lag keys)
    fits its lag model to trial 1: `identify` when given, else exactly for model "lag" with
    no lag key given."""
    return (
        opts.identify if opts.identify is not None else (model == "lag" and not _given_lags(opts))
    )


def check_lag_options(name: str, model: str, opts: Any, samples: int | None = None) -> None:
    """The lag keys and `identify` of law `name` on learning model `model`, checked where
    the law is built (`_lag_model`) and, with the trial's `samples`, by the scenario check
    (sim.scenario.config.resolve) before anything runs: the one home of these rules. A law without
    lag keys passes."""
    if not isinstance(opts, _LagOptions):
        return
    given, identify = _given_lags(opts), lag_identifies(model, opts)
    if model == "unicycle":
        if opts.identify is not None or given:
            raise JetracerError(
                "[ilc] identify and the lag keys apply to ilc.model = 'lag' or 'bicycle'"
            )
        return
    if model == "bicycle" and (given or identify):
        raise JetracerError(
            f"[ilc] law '{name}' with model 'bicycle' has no lags to give or identify; "
            "use ilc.model = 'lag'"
        )
    if given and identify:
        raise JetracerError(f"[ilc] give the lag keys of law '{name}' or identify = true, not both")
    from ilc.identify import MIN_N  # the fit of trial 1 (ilc.identify) needs MIN_N samples

    if identify and samples is not None and samples < MIN_N:
        raise JetracerError(
            f"ilc.model = 'lag' identifies the car's lags from trial 1, which needs {MIN_N} "
            f"samples; this trial has {samples}: shorten plant.control_period, lengthen the "
            "trial, or give the lags (ilc.options.tau_v, delay_v, tau_delta, yaw_gain)"
        )


def _lag_model(name: str, model: str, opts: Any, wheelbase: float):
    """(LagModel, identify) of a model-based law: "bicycle" is the kinematic LagModel;
    "lag" takes tau_v, delay_v, tau_delta, yaw_gain from the options when given, else it is
    identified from trial 1 (`lag_identifies`; the rules: `check_lag_options`)."""
    from ilc.lag import LagModel

    check_lag_options(name, model, opts)
    given = _given_lags(opts)
    lag = LagModel(wheelbase=wheelbase, **{k: float(v) for k, v in given.items()})
    return lag, lag_identifies(model, opts)


def _check_grid(reference: ReferenceLike, dt: float) -> None:
    t = np.asarray(reference.time, float)
    if len(t) < 3 or abs((t[1] - t[0]) - dt) > 1e-9 * max(1.0, dt):
        step = t[1] - t[0] if len(t) > 1 else float("nan")
        raise JetracerError(
            f"the reference is sampled every {step:g} s but the trial period is {dt:g} s; "
            "sample it on the trial grid (sim.scenario.references.time_grid(duration, dt))"
        )


def law_options(name: str, options: Any = None) -> Any:
    """The options dataclass of law `name` from an instance, a mapping of its keys (the
    [ilc.options] table) or None (the defaults); unknown names or keys raise JetracerError
    naming them."""
    if name not in LAW_OPTIONS:
        raise JetracerError(
            f"[ilc] law = {name!r} is unknown; choose one of {', '.join(LAW_NAMES)}"
        )
    cls = LAW_OPTIONS[name]
    if isinstance(options, cls):
        return options
    if options is not None and not isinstance(options, Mapping):
        raise JetracerError(
            f"[ilc] options of law '{name}' must be a {cls.__name__} or a table, got {options!r}"
        )
    opts = dict(options or {})
    keys = [f.name for f in dataclasses.fields(cls)]
    bad = sorted(set(opts) - set(keys))
    if bad:
        raise JetracerError(
            f"[ilc] key {bad[0]!r} is not an option of law '{name}' (its options: "
            f"{', '.join(keys)})"
        )
    return cls(**opts)


@dataclass(frozen=True)
class LawRequest:
    """What `make_law` was given, the law's options and learning model resolved: the one
    argument of every law's builder (`LawEntry.build`)."""

    name: str
    options: Any  # the law's options dataclass (LawEntry.options)
    reference: ReferenceLike
    vehicle: VehicleLike
    dt: float  # s
    model: str  # the learning model (one of LawEntry.models)
    schedule: GainSchedule | None  # K1, K2 per heading sector (LawEntry.gains)
    schedule_on: str
    first_input: np.ndarray | None  # (S, 2) u_1
    start_window: float  # s
    start_speed: float  # m/s
    friction: float  # the floor's nominal mu
    # (track b m, wheel radius r m, wheel-speed limit rad/s) of a differential-drive robot
    wheels: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class LawEntry:
    """One learning law, declared once: its name (ilc.law), what it is in a few words (the
    scenario key table and docs/laws.md read it), its options dataclass ([ilc.options]),
    the learning models it can use (ilc.model: the paper's LPV unicycle, the kinematic
    bicycle in the car's (v, delta), the bicycle behind the car's identified lags,
    ilc.lag; "none": a model-free law; the first is the default), its builder, and what a
    run must make for it beside the reference and the car."""

    name: str
    what: str
    options: type
    models: tuple[str, ...]
    build: Callable[[LawRequest], LearningLaw]
    cls: str  # the law's class (where its equations are), for the docs
    gains: bool = False  # takes the heading-sector gains K1, K2 (the LMI design or the paper's)
    camera: bool = False  # takes the camera's model and the Q-filter its noise asks for
    lifted: bool = False  # learns on a dense lifted model of the whole trial (sim.scenario.bounds)
    learns: bool = True  # False: a law that repeats itself every trial (the feedback floor)


def _build_dlrp(req: LawRequest) -> LearningLaw:
    on = _choice(req.name, "schedule_on", req.schedule_on, ("measured", "reference"))
    opts = req.options
    if opts.start_window is None:
        opts = dataclasses.replace(opts, start_window=float(req.start_window))
    return DLRPLaw(
        req.schedule,  # type: ignore[arg-type]  (make_law refuses a law with gains and none)
        schedule_on=on,  # type: ignore[arg-type]
        options=opts,
        first_input=req.first_input,
        vehicle=req.vehicle if opts.project_inputs else None,
    )


def _build_arimoto(req: LawRequest) -> LearningLaw:
    opts = req.options
    gd = opts.gamma_d if req.name == "pd" else _ZERO23
    return ArimotoLaw(
        np.array(opts.gamma_p),
        np.array(gd),
        np.array(opts.feedback),
        frame=opts.frame,  # type: ignore[arg-type]
        lead=opts.lead,
        name=req.name,
    )


def _kappa_max(vehicle: VehicleLike) -> float:
    """The largest path curvature tan(delta_max) / L (1/m)."""
    return float(np.tan(vehicle.delta_max) / vehicle.wheelbase)


def _build_noilc(req: LawRequest) -> LearningLaw:
    from ilc.noilc import vehicle_polytope

    opts, vehicle = req.options, req.vehicle
    kw: dict[str, Any] = {}
    if req.model != "unicycle":
        lag, identify = _lag_model(req.name, req.model, opts, vehicle.wheelbase)
        if opts.linearize == "previous":
            raise JetracerError(
                "[ilc] law 'noilc' with model 'bicycle' or 'lag' linearises along the "
                "reference; drop linearize = 'previous'"
            )
        kw.update(lag=lag, identify=identify, model_name=req.model, start_speed=req.start_speed)
    else:
        check_lag_options(req.name, req.model, opts)  # no lag keys on the unicycle
    return NormOptimalLaw(
        np.asarray(req.reference.state, float),
        np.asarray(req.reference.inputs, float),
        req.dt,
        q=np.array(opts.q),
        r=np.array(opts.r),
        s=np.array(opts.s),
        linearize=opts.linearize,  # type: ignore[arg-type]
        limits=vehicle_polytope(vehicle.v_min, vehicle.v_max, _kappa_max(vehicle))
        if opts.limits
        else None,
        solver=opts.solver,
        **kw,
    )


def _build_noilc_box(req: LawRequest) -> LearningLaw:
    from ilc.model_ilc import BoxNOILCLaw, Safeguards

    opts, vehicle = req.options, req.vehicle
    lag, identify = _lag_model(req.name, req.model, opts, vehicle.wheelbase)
    sg = {"launch_accel": 0.5 * req.friction * GRAVITY}
    for key in ("launch_time", "launch_accel", "reject_ratio", "min_step"):
        if getattr(opts, key) is not None:
            sg[key] = getattr(opts, key)
    weights = {"q_theta": vehicle.wheelbase**2 if opts.q_theta is None else opts.q_theta}
    if opts.r_scale is not None:
        weights["r_scale"] = opts.r_scale
    inputs = np.asarray(req.reference.inputs, float)
    return BoxNOILCLaw(
        np.asarray(req.reference.time, float),
        np.asarray(req.reference.state, float),
        inputs[:, 0],
        inputs[:, 1],
        lag,
        vehicle.v_min,
        vehicle.v_max,
        vehicle.delta_max,
        identify=identify,
        model_name=req.model,
        safeguards=Safeguards(**{k: float(v) for k, v in sg.items()}),
        start_speed=req.start_speed,
        **weights,
    )


def _build_noilc_wheels(req: LawRequest) -> LearningLaw:
    from ilc.model_ilc import Safeguards
    from ilc.wheel_ilc import WheelBoxNOILCLaw, WheelLag

    opts = req.options
    if req.wheels is None:
        raise JetracerError(
            "[ilc] law 'noilc_wheels' learns in a differential-drive robot's wheel speeds; "
            "use it with plant.kind = 'diffdrive'"
        )
    track, radius, w_max = req.wheels
    check_lag_options(req.name, req.model, opts)
    given = _given_lags(opts)
    lag = WheelLag(
        tau_v=float(given.get("tau_v", 0.0)),
        tau_omega=float(given.get("tau_delta", 0.0)),
        yaw_gain=float(given.get("yaw_gain", 1.0)),
        track=float(track),
        radius=float(radius),
    )
    # no launch cap (ilc.wheel_ilc); the trust region as noilc_box's
    sg: dict[str, float] = {"launch_time": 0.0}
    for key in ("reject_ratio", "min_step"):
        if getattr(opts, key) is not None:
            sg[key] = float(getattr(opts, key))
    inputs = np.asarray(req.reference.inputs, float)
    return WheelBoxNOILCLaw(
        np.asarray(req.reference.time, float),
        np.asarray(req.reference.state, float),
        inputs[:, 0],
        inputs[:, 1],
        lag,  # type: ignore[arg-type]
        -float(w_max) * radius,
        float(w_max) * radius,
        0.0,
        identify=lag_identifies(req.model, opts),
        model_name=req.model,
        q_theta=float(track) ** 2 if opts.q_theta is None else opts.q_theta,
        r_scale=0.1 if opts.r_scale is None else opts.r_scale,
        safeguards=Safeguards(**sg),
        start_speed=req.start_speed,
        w_max=float(w_max),
    )


def _build_feedback(req: LawRequest) -> LearningLaw:
    opts = req.options
    speed = np.asarray(req.reference.inputs, float)[:, 0]
    return PurePursuitLaw(
        speed,
        req.dt,
        _kappa_max(req.vehicle),
        lookahead_min=opts.lookahead_min,
        lookahead_time=opts.lookahead_time,
        search_window=opts.search_window,
    )


# Every law, once; the law list, its options and models below are read from here.
LAWS: dict[str, LawEntry] = {
    e.name: e
    for e in (
        LawEntry(
            "dlrp",
            "the paper's D-type law with current-trial feedback, eq. 28, gains per heading sector",
            LearningOptions,
            ("unicycle",),
            _build_dlrp,
            "ilc.update.DLRPLaw",
            gains=True,
            camera=True,
        ),
        LawEntry(
            "p",
            "P-type ILC in the reference's heading frame",
            POptions,
            ("none",),
            _build_arimoto,
            "ilc.laws.ArimotoLaw",
        ),
        LawEntry(
            "pd",
            "PD-type ILC in the reference's heading frame",
            PDOptions,
            ("none",),
            _build_arimoto,
            "ilc.laws.ArimotoLaw",
        ),
        LawEntry(
            "noilc",
            "norm-optimal ILC on the lifted linearised model",
            NOILCOptions,
            ("unicycle", "bicycle", "lag"),
            _build_noilc,
            "ilc.laws.NormOptimalLaw",
            lifted=True,
        ),
        LawEntry(
            "noilc_box",
            "norm-optimal in (v, delta) with the limits as a box and safeguards",
            NoilcBoxOptions,
            ("lag", "bicycle"),
            _build_noilc_box,
            "ilc.model_ilc.BoxNOILCLaw",
            lifted=True,
        ),
        LawEntry(
            "noilc_wheels",
            "noilc_box in a differential-drive robot's wheel speeds, its wheel limit the box",
            NoilcWheelsOptions,
            ("lag", "unicycle"),
            _build_noilc_wheels,
            "ilc.wheel_ilc.WheelBoxNOILCLaw",
            lifted=True,
        ),
        LawEntry(
            "feedback",
            "pure pursuit every trial, no learning: the floor",
            FeedbackOptions,
            ("none",),
            _build_feedback,
            "ilc.laws.PurePursuitLaw",
            learns=False,
        ),
    )
}
LAW_NAMES = tuple(LAWS)
# The options dataclass of each law: the one typed route from [ilc.options] to a law.
LAW_OPTIONS: dict[str, type] = {name: e.options for name, e in LAWS.items()}
# The learning models each law can use (ilc.model; the first is the default).
LAW_MODELS: dict[str, tuple[str, ...]] = {name: e.models for name, e in LAWS.items()}


def make_law(
    name: str,
    *,
    schedule: GainSchedule | None = None,
    reference: ReferenceLike,
    vehicle: VehicleLike,
    dt: float,
    options: Any = None,
    schedule_on: str = "measured",
    first_input: np.ndarray | None = None,
    start_window: float = 0.0,
    model: str | None = None,
    start_speed: float = 0.0,
    friction: float = 1.0,
    wheels: tuple[float, float, float] | None = None,
) -> LearningLaw:
    """The one law factory: law `name` (LAWS) for one reference on the trial grid of
    period dt (s), with its options (`law_options`: the law's options dataclass, a mapping
    of its keys or None). A law with gains ("dlrp") needs `schedule` (K1, K2), takes
    `schedule_on` (which heading selects the sector) and `first_input` u_1 (S, 2), which
    forgetting pulls towards; `start_window` (s) the rectified start the design asks for,
    used where the options leave it None. model: the learning model of the model-based
    laws (`LAW_MODELS`, default the first); start_speed (m/s): the car's speed at t = 0 (0
    from rest); friction: the floor's nominal mu, which sizes the launch cap of
    "noilc_box"; wheels: (track m, wheel radius m, wheel-speed limit rad/s) of a
    differential-drive robot, which "noilc_wheels" needs. Bad names, keys and values raise
    JetracerError naming them."""
    opts = law_options(name, options)
    _check_grid(reference, dt)
    model = law_model(name, model)
    entry = LAWS[name]
    if entry.gains and schedule is None:
        raise JetracerError(f"[ilc] law '{name}' needs a gain schedule (K1, K2); none given")
    return entry.build(
        LawRequest(
            name=name,
            options=opts,
            reference=reference,
            vehicle=vehicle,
            dt=dt,
            model=model,
            schedule=schedule,
            schedule_on=schedule_on,
            first_input=first_input,
            start_window=start_window,
            start_speed=start_speed,
            friction=friction,
            wheels=wheels,
        )
    )
