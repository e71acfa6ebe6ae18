"""Model-based norm-optimal ILC in the car's own commands (v, delta), with box limits and the
safeguards a real run needs (docs/learning_at_speed.md).

Model (the ladder's "bicycle" or "lag", ilc.lag): the kinematic bicycle behind the car's
identified lags, linearised along the reference and the commands that drive it
(`ilc.lag.trajectory_from_path`), discretised exactly for the zero-order hold
(`ilc.lag.discrete_model`) and lifted: e_{k+1} = e_k - G (c_{k+1} - c_k) over the outputs
[x, y, theta] at t_1..t_{S-1} and the commands c = [v_cmd, delta_cmd] at t_0..t_{S-2}.

Update (NOILC with a box, Amann, Owens and Rogers 1996):

    dc = argmin ||e_k - G dc||_Q^2 + ||dc||_R^2   s.t.  lo(t) <= c_k + dc <= hi(t),

lo, hi the speed range [v_min, v_max] and steering limit |delta| <= delta_max per sample
(exact: the car's limits are a box in (v, delta)), and the launch cap v <= cap for
t < launch_time. Unconstrained it is the Cholesky solve of (G'QG + R) dc = G'Q e_k, H = G'QG + R
factored once per run; when that leaves the box, the box QP is solved exactly by an active
set on the same factor (`ilc.noilc.box_minimiser`, a fraction of a millisecond), or, should
its active set not settle, as a bounded least-squares problem (scipy.optimize.lsq_linear,
BVLS) on the stacked [sqrt(Q) G; sqrt(R)]; both give the QP's unique minimiser (to
rounding, ~1e-13 relative on the car's ellipse) -- no QP library needed.

Safeguards (`Safeguards`):
- launch cap: while the car launches from rest the error is not removable; learners that see
  it push the first speed commands up until the inner front tyre lifts (issue 12: >= 2 m/s
  at 0.29 rad), and the trial map is then discontinuous. For t < launch_time the speed
  command is capped at max(v_ref_cmd(t), sqrt(launch_accel / |kappa_ref(t)|)): no faster
  than the lateral acceleration launch_accel allows on the path's curvature there, unless
  the reference itself asks for more (a straight start is not capped).
- trust region: a trial whose RMS error exceeds `reject_ratio` x the best so far is not
  learned from; the next trial goes back to the best trial's commands plus a step of half
  the size (halved again each rejection, doubled back to 1 after an accepted trial, but
  until a new best never past the step the last rejection left: else an accepted trial
  that is no better doubles back to the rejected step, and the two alternate forever).
  A trial rejected at `min_step` leaves no step to try: the law settles and replays the
  best trial's commands from then on (`settled` says why; the run reports it).
- weights: Q = diag(1, 1, q_theta) per sample, R = r_scale x (typical squared column norm of
  G) per channel, so that the step is scaled by the model's own gain on each channel.

The law's model can come from identification: with `identify` the lag parameters are fitted
to trial 1 (ilc.identify) and the lifted model rebuilt once from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np
import scipy.linalg as sla

from ilc.errors import JetracerError
from ilc.lag import LagModel, discrete_model, trajectory_from_path
from ilc.noilc import box_minimiser, cho_solve
from ilc.trial import TrialData
from ilc.update import FeedforwardController, GainSchedule, LawBase

MODELS = ("unicycle", "bicycle", "lag")


@dataclass(frozen=True)
class Safeguards:
    """Safeguards of the model-based law (module docstring); defaults documented there."""

    launch_time: float = 0.3  # s, length of the launch window (~1.5 speed tau of the car)
    launch_accel: float = 4.9  # m/s^2, lateral acceleration the capped launch may ask: half
    # of mu g on a dry floor (mu = 1), the other half of the friction circle left to the drive
    reject_ratio: float = 1.2  # 1, a trial above this x the best RMS error is not learned from
    min_step: float = 1.0 / 16.0  # 1, smallest step fraction after repeated rejections

    def __post_init__(self) -> None:
        if not self.launch_time >= 0:
            raise JetracerError(f"launch_time must be >= 0 s, got {self.launch_time}")
        if not self.launch_accel > 0:
            raise JetracerError(f"launch_accel must be > 0 m/s^2, got {self.launch_accel}")
        if not self.reject_ratio >= 1:
            raise JetracerError(f"reject_ratio must be >= 1, got {self.reject_ratio}")
        if not 0 < self.min_step <= 1:
            raise JetracerError(f"min_step must lie in (0, 1], got {self.min_step}")


OFF = Safeguards(launch_time=0.0, reject_ratio=math.inf, min_step=1.0)


def commands_to_inputs(c: np.ndarray, wheelbase: float) -> np.ndarray:
    """(S, 2) [v, omega] the plants take, omega = v tan(delta) / L (eq. 24): the plant's
    delta = arctan(omega L / v) (eq. 25) gives back delta_cmd exactly for v > 0."""
    c = np.asarray(c, float)
    return np.column_stack([c[:, 0], c[:, 0] * np.tan(c[:, 1]) / wheelbase])


def inputs_to_commands(u: np.ndarray, wheelbase: float) -> np.ndarray:
    """(S, 2) [v, delta] from [v, omega] (eq. 25; delta = 0 below 1 mm/s)."""
    u = np.asarray(u, float)
    v = u[:, 0]
    safe = np.abs(v) >= 1e-3
    d = np.where(safe, np.arctan(u[:, 1] * wheelbase / np.where(safe, v, 1.0)), 0.0)
    return np.column_stack([v, d])


def _curvature(speed: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """|kappa| = |omega / v| (1/m); where the path stands still (v < 1e-6 m/s, e.g. a
    run-up's first sample) the curvature of the next moving sample."""
    v = np.abs(np.asarray(speed, float))
    moving = v >= 1e-6
    if not moving.any():
        return np.zeros_like(v)
    k = np.abs(np.asarray(omega, float)) / np.where(moving, v, 1.0)
    nxt = np.minimum(np.searchsorted(np.flatnonzero(moving), np.arange(len(v))), moving.sum() - 1)
    return np.where(moving, k, k[np.flatnonzero(moving)[nxt]])


def lifted_lag(model: LagModel, time, speed, omega, state, v_before: float) -> np.ndarray:
    """G (3 (S-1), 2 (S-1)) of the lag model along a path (speed, omega (S,), pose (S, 3))."""
    lags, cmds = trajectory_from_path(model, time, speed, omega)
    xs = np.column_stack([state, lags])
    return discrete_model(model, xs[:-1], cmds[:-1], float(time[1] - time[0]), v_before).lifted()


@dataclass
class _State:
    """What the law remembers between trials (mutable; the law itself is frozen)."""

    G: np.ndarray | None = None
    factor: tuple | None = None
    box_cache: dict = field(default_factory=dict)  # box_minimiser's, for this factor
    bounds: tuple[np.ndarray, np.ndarray] | None = None  # the box, fixed for a law
    model: LagModel | None = None
    fit_pose: np.ndarray | None = None  # the trial the model was fitted on: pose (S, 3)
    fit_command: np.ndarray | None = None  # and the commands it was flown with (S, 2)
    best_rms: float = math.inf
    best_trial: int = 0
    best_commands: np.ndarray | None = None
    best_step: np.ndarray | None = None
    step: float = 1.0
    cap: float = 1.0  # the largest step until a new best (halved by each rejection)
    trials: int = 0
    rejected: list[int] = field(default_factory=list)
    settled: str = ""  # why the law replays its best trial ("": it learns)


# _State's fields a law's memory keeps (ilc.memory); the rest follows from the model
_KEPT = ("fit_pose", "fit_command", "best_rms", "best_trial", "best_commands", "best_step",
         "step", "cap", "trials", "rejected", "settled")  # fmt: skip


@dataclass(frozen=True)
class BoxNOILCLaw(LawBase):
    """The law of the module docstring. reference_time (S,), reference_state (S, 3),
    reference_speed, reference_omega (S,): the path; model: the lag model (kinematic for the
    "bicycle"); identify: fit the model to trial 1 first; v_min, v_max (m/s), delta_max (rad)
    the box; q_theta (m^2/rad^2) the heading weight relative to position; r_scale (1) the
    step weight relative to G's gain; start_speed (m/s): the car's speed at t = 0 (0 at rest).
    """

    schedule: ClassVar[GainSchedule | None] = None  # no heading-sector gains

    reference_time: np.ndarray
    reference_state: np.ndarray
    reference_speed: np.ndarray
    reference_omega: np.ndarray
    model: LagModel
    v_min: float
    v_max: float
    delta_max: float
    identify: bool = False
    model_name: str = "lag"
    q_theta: float = 0.1
    r_scale: float = 0.1
    safeguards: Safeguards = field(default_factory=Safeguards)
    start_speed: float = 0.0
    name: str = "noilc_box"
    _s: _State = field(default_factory=_State, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for key in ("q_theta", "r_scale"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise JetracerError(f"law 'noilc_box': {key} must be a number > 0, got {value}")
        if self.model_name not in ("bicycle", "lag"):
            raise JetracerError(
                "law 'noilc_box' learns in (v, delta): use ilc.model = 'bicycle' (the "
                f"kinematics in the car's steering angle) or 'lag', not {self.model_name!r}"
            )

    # -- model ------------------------------------------------------------------------

    @property
    def dt(self) -> float:
        return float(self.reference_time[1] - self.reference_time[0])

    def reference_commands(self, model: LagModel | None = None) -> np.ndarray:
        """(S, 2) [v_cmd, delta_cmd] that drive `model` (default the law's) along the path."""
        _, cmds = trajectory_from_path(
            model or self.model, self.reference_time, self.reference_speed, self.reference_omega
        )
        return cmds

    def first_commands(self) -> np.ndarray:
        """Trial 1's commands: the reference's own for the model, inside the box."""
        return self.clip(self.reference_commands())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """lo, hi (S, 2) of the box with the launch cap (computed once per law: they depend
        only on its frozen fields; copies, so a caller cannot change the cached box)."""
        lo, hi = self._bounds()
        return lo.copy(), hi.copy()

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The cached box itself, for the law's own reads (never written to)."""
        s = self._s
        if s.bounds is None:
            s.bounds = self._box()
        return s.bounds

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        S = len(self.reference_time)
        lo = np.tile([self.v_min, -self.delta_max], (S, 1))
        hi = np.tile([self.v_max, self.delta_max], (S, 1))
        sg = self.safeguards
        if sg.launch_time > 0:
            win = self.reference_time < sg.launch_time
            kappa = _curvature(self.reference_speed, self.reference_omega)
            with np.errstate(divide="ignore"):
                cap = np.sqrt(sg.launch_accel / kappa)
            cap = np.maximum(cap, self.reference_commands()[:, 0])
            hi[win, 0] = np.clip(cap[win], self.v_min, hi[win, 0])
        return lo, hi

    def clip(self, c: np.ndarray) -> np.ndarray:
        lo, hi = self._bounds()
        return np.clip(c, lo, hi)

    def _build(self, model: LagModel) -> None:
        s = self._s
        G = self._lifted(model)
        p = len(self.reference_time) - 1
        q = np.tile([1.0, 1.0, self.q_theta], p)
        # R per channel: r_scale x the mean squared column norm of G's channel (its gain)
        col = np.sum(q[:, None] * G**2, axis=0).reshape(p, 2)
        r = self.r_scale * np.tile(np.mean(col, axis=0), p)
        H = G.T @ (q[:, None] * G)
        H[np.diag_indices_from(H)] += r
        s.G, s.model = G, model
        s.factor = (sla.cho_factor(H, check_finite=False), q, r, np.diag(H).copy())
        s.box_cache = {}

    def _lifted(self, model: LagModel) -> np.ndarray:
        """G of `model` along the reference (module docstring)."""
        return lifted_lag(
            model,
            self.reference_time,
            self.reference_speed,
            self.reference_omega,
            self.reference_state,
            self.start_speed,
        )

    # the law's commands from and to the plants' input (v, omega), eqs. 24-25
    def _commands_of(self, u: np.ndarray) -> np.ndarray:
        return inputs_to_commands(u, self.model.wheelbase)

    def _inputs_of(self, c: np.ndarray) -> np.ndarray:
        return commands_to_inputs(c, self.model.wheelbase)

    def _fit(self, prev: TrialData) -> LagModel:
        """The lag model fitted to trial `prev` (ilc.identify)."""
        from ilc.identify import LoggedTrial, identify_trials

        applied = prev.extras.get("applied_input", prev.input)
        v0 = self.start_speed
        w0 = float(self.reference_omega[0]) if v0 > 0 else 0.0
        logged = LoggedTrial(np.asarray(prev.state), np.asarray(applied), v0, w0)
        return identify_trials([logged], self.dt, self.model.wheelbase, predict=False).model

    # -- the update -------------------------------------------------------------------

    def step_from(self, prev: TrialData, commands: np.ndarray) -> np.ndarray:
        """dc (S-1, 2) from trial `prev` flown with `commands` (S, 2): the box NOILC step."""
        s = self._s
        (cho, q, r, diag) = s.factor
        e = np.ravel(prev.error[1:])
        rhs = s.G.T @ (q * e)
        dc = cho_solve(cho, rhs)
        lo, hi = self._bounds()
        c = commands[:-1].ravel()
        lo_d, hi_d = lo[:-1].ravel() - c, hi[:-1].ravel() - c
        if np.all(dc >= lo_d - 1e-12) and np.all(dc <= hi_d + 1e-12):
            return dc.reshape(-1, 2)
        lo_d, hi_d = np.minimum(lo_d, 0.0), np.maximum(hi_d, 0.0)  # dc = 0 stays feasible
        boxed = box_minimiser(cho, dc, diag, lo_d, hi_d, cache=s.box_cache)
        if boxed is not None:
            return boxed.reshape(-1, 2)
        from scipy.optimize import lsq_linear  # the active set did not settle: BVLS

        A = np.vstack([np.sqrt(q)[:, None] * s.G, np.diag(np.sqrt(r))])
        b = np.r_[np.sqrt(q) * e, np.zeros(len(r))]
        res = lsq_linear(A, b, bounds=(lo_d, hi_d), method="bvls", lsmr_tol="auto")
        return np.asarray(res.x, float).reshape(-1, 2)

    def next_commands(self, prev: TrialData) -> np.ndarray:
        """c_{k+1} (S, 2) from trial k."""
        s = self._s
        s.trials += 1
        flown = self._commands_of(prev.input)
        restart = None  # the identified model's own commands: trial 2's step from trial 1
        if s.G is None:
            model = self.model
            if self.identify:
                model = self._fit(prev)
                applied = prev.extras.get("applied_input", prev.input)
                s.fit_pose, s.fit_command = np.array(prev.state), np.array(applied)
                restart = self.clip(self.reference_commands(model))
            self._build(model)
        if s.settled:  # the trust region is spent: replay the best trial
            return self.clip(np.array(s.best_commands, float))
        rms = float(np.sqrt(np.mean(np.sum(prev.error[:, :2] ** 2, axis=1))))
        sg = self.safeguards
        if np.isfinite(rms) and rms <= sg.reject_ratio * s.best_rms:
            dc = self.step_from(prev, flown)
            if restart is not None and self._restart_predicts_better(prev, flown, dc, restart):
                dc = (restart - flown)[:-1]
            if rms < s.best_rms:
                s.best_rms, s.best_commands, s.best_step = rms, flown.copy(), dc
                s.best_trial, s.cap = s.trials, 1.0
            s.step = min(s.cap, 2.0 * s.step)
            base = flown
        else:  # not learned from: back to the best trial with a smaller step
            s.rejected.append(s.trials)
            if s.step <= sg.min_step:
                s.settled = (
                    f"settled on trial {s.best_trial} (rms position error {s.best_rms:.4g} m): "
                    f"trial {s.trials} was rejected at the smallest step {sg.min_step:g}, so "
                    f"no step from trial {s.best_trial} improves on it; its commands are replayed"
                )
                return self.clip(np.array(s.best_commands, float))
            s.step = max(sg.min_step, 0.5 * s.step)
            # until a new best the region does not grow back past the step it now takes:
            # doubling back after an accepted but worse trial would retry the rejected step
            s.cap = s.step
            base, dc = s.best_commands, s.best_step
        c = np.array(base, float)
        c[:-1] += s.step * dc
        c[-1] = c[-2]
        return self.clip(c)

    def _restart_predicts_better(
        self, prev: TrialData, flown: np.ndarray, dc: np.ndarray, restart: np.ndarray
    ) -> bool:
        """Whether trial 2 should fly the identified model's own commands (`restart`) rather
        than the step `dc` from trial 1: the one whose next trial the identified model
        predicts closer to the reference. The prediction is ILC's: trial 1's measured pose
        plus what the model says the change of commands does (the model's residual on
        trial 1 repeats). A model with a steering trim or a speed gain that trial 1's
        commands did not know moves the car far from the linearisation the step is taken
        on; its own commands then start the learning near the path."""
        base = self._simulate_pose(flown, prev)
        step = self.clip(np.vstack([flown[:-1] + dc, flown[-1:] + dc[-1:]]))

        def predicted_rms(c: np.ndarray) -> float:
            pose = np.asarray(prev.state, float) + self._simulate_pose(c, prev) - base
            e = pose[:, :2] - self.reference_state[:, :2]
            return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))

        return predicted_rms(restart) < predicted_rms(step)

    def _simulate_pose(self, c: np.ndarray, prev: TrialData) -> np.ndarray:
        """(S, 3) pose of the law's model under commands c (S, 2) from trial `prev`'s start."""
        from ilc.lag import simulate, steering_angle

        model = self._s.model
        v0 = self.start_speed
        w0 = float(self.reference_omega[0]) if v0 > 0 else 0.0
        d0 = float(steering_angle(np.array([v0]), np.array([w0]), model)[0]) if v0 > 0 else 0.0
        pose0 = np.asarray(prev.state[0], float)
        x0 = np.array([pose0[0], pose0[1], pose0[2], v0, d0])
        return simulate(model, c[:-1], self.dt, x0)[:, :3]

    def first_controller(self, time, first_input, reference) -> FeedforwardController:
        del first_input, reference  # trial 1 plays the model's own reference commands
        return FeedforwardController(time, self._inputs_of(self.first_commands()))

    def controller(self, prev: TrialData, reference: np.ndarray) -> FeedforwardController:
        del reference
        c = self.next_commands(prev)
        return FeedforwardController(prev.time, self._inputs_of(c))

    @property
    def identified(self) -> LagModel | None:
        """The model the update uses (after trial 1), e.g. the identified one."""
        return self._s.model

    @property
    def rejected_trials(self) -> tuple[int, ...]:
        """Trials that were not learned from (the trust region's rejections)."""
        return tuple(self._s.rejected)

    @property
    def settled(self) -> str | None:
        """Why the law replays its best trial (a rejection at min_step), or None."""
        return self._s.settled or None

    def memory(self) -> dict[str, np.ndarray]:
        """The model the update uses (after trial 1) and the trust region's state (ilc.memory);
        G and its factor are rebuilt from the model on `restore`."""
        from ilc.memory import pack

        s = self._s
        out = pack("model", s.model)
        for key in _KEPT:
            value = getattr(s, key)
            out.update(pack(key, np.array(value, int) if key == "rejected" else value))
        return out

    def restore(self, memory: dict[str, np.ndarray]) -> None:
        from ilc.memory import refuse_foreign, unpack, unpack_onto

        refuse_foreign(self.name, memory, ("model", *_KEPT))
        s = self._s
        if unpack(memory, "model"):
            self._build(unpack_onto(self.model, memory, "model"))
        for key in _KEPT:
            if key in memory:
                value = memory[key]
                if key == "rejected":
                    value = [int(x) for x in value]
                elif key == "settled":
                    value = str(value)
                elif value.ndim == 0:
                    value = type(getattr(_State(), key))(value)
                else:
                    value = np.array(value)
                setattr(s, key, value)


def with_model(law: BoxNOILCLaw, model: LagModel) -> BoxNOILCLaw:
    """The same law on another model (fresh memory)."""
    return replace(law, model=model)
