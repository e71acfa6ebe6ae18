"""The trial-to-trial update: switched gains and the paper's control law (eq. 4, 12, 28).

    u_{k+1}(t) = u_k(t) + K1(theta) (x_{k+1}(t) - x_k(t)) + K2(theta) edot_k(t)

The first two terms and the D-type correction are known before trial k+1 starts, so they
are precomputed per sector on the trial grid; only K1 (x - x_k) runs in the loop.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from ilc.errors import JetracerError
from ilc.options import (
    CameraModel,
    LearningOptions,
    VehicleLike,
    channel_mean_square,
    falling_gain,
    learned_feedforward,
    start_rectification,
)
from ilc.sectors import sector_index, sector_of
from ilc.trial import TrialData, error_derivative

ScheduleOn = Literal["measured", "reference"]


@dataclass(frozen=True)
class GainSchedule:
    """Gains per heading sector: K1, K2 of shape (sector, 2, 3). Sector i is active while
    the scheduling heading lies in [i*2pi/N, (i+1)*2pi/N).

    lead (sector, 2), s: the lead of the D-type term per sector and input row, the update
    uses K2_s[i] edot_k(t + lead[s, i]) for input i (the designed lead of
    ilc.objective; None = no lead, the paper's law). It adds to ilc.options.phase_lead.
    """

    K1: np.ndarray
    K2: np.ndarray
    lead: np.ndarray | None = None

    def __post_init__(self) -> None:
        K1, K2 = np.asarray(self.K1, float), np.asarray(self.K2, float)
        if K1.ndim == 2:
            K1 = K1[None]
        if K2.ndim == 2:
            K2 = K2[None]
        if K1.shape != K2.shape or K1.shape[1:] != (2, 3):
            raise JetracerError(
                f"gain schedule needs K1, K2 of shape (sectors, 2, 3); got {K1.shape}, {K2.shape}"
            )
        object.__setattr__(self, "K1", K1)
        object.__setattr__(self, "K2", K2)
        if self.lead is not None:
            lead = np.broadcast_to(np.asarray(self.lead, float), (K1.shape[0], 2)).copy()
            if not (np.all(np.isfinite(lead)) and np.all(lead >= 0)):
                raise JetracerError(f"gain schedule leads must be finite and >= 0 s, got {lead}")
            object.__setattr__(self, "lead", None if not lead.any() else lead)

    @property
    def n_sectors(self) -> int:
        return int(self.K1.shape[0])

    def sector(self, theta: np.ndarray | float) -> np.ndarray:
        """Active sector index for heading(s) theta (rad)."""
        return sector_index(theta, self.n_sectors)


class TrialController(Protocol):
    """The input of one trial as a function of time (s) and measured state [x, y, theta]."""

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class OpenLoop(Protocol):
    """A trial controller whose input ignores the measured state (feedforward): its inputs
    on the trial grid are known before the trial starts, so a plant may play them in one
    call (sim.robots.plant.TrialPlayer) instead of being asked period by period."""

    def open_loop_inputs(self, time: np.ndarray) -> np.ndarray:
        """(S, 2) the inputs it gives at the times `time` (S,), the same bits as calling it
        at each time."""
        ...


class LearningLaw(Protocol):
    """Turns the previous trial into the controller of the next one.

    Every law declares what its callers need, so nobody probes for attributes: the first
    trial's controller, the heading sector in force at each sample (None for a law without
    sectors) and its gain schedule K1, K2 (None for a law without one). `LawBase` gives the
    defaults: the open-loop first input, no sectors.
    """

    name: str

    @property
    def schedule(self) -> GainSchedule | None:
        """The switched gains (K1, K2) of the law, or None."""
        ...

    def first_controller(
        self, time: np.ndarray, first_input: np.ndarray, reference: np.ndarray
    ) -> TrialController:
        """Controller of trial 1 on the grid `time` (S,), u_1 (S, 2), reference (S, 3)."""
        ...

    def controller(self, prev: TrialData, reference: np.ndarray) -> TrialController:
        """Controller for trial k+1 from trial k and the reference (S, 3) on the same grid."""
        ...

    def active_sector(self, state: np.ndarray, reference: np.ndarray) -> np.ndarray | None:
        """Sector index (S,) in force at each sample of a trial, or None (no sectors)."""
        ...

    def memory(self) -> dict[str, np.ndarray]:
        """What the law carries from one trial to the next beyond the last trial itself
        (an identified model, the best trial, a step size: ilc.memory), as named arrays."""
        ...

    def restore(self, memory: dict[str, np.ndarray]) -> None:
        """Take back a `memory()` of a law built the same way: it then goes on as that one."""
        ...

    @property
    def settled(self) -> str | None:
        """Why the law stopped learning and replays its best trial, or None while it learns."""
        ...


def seen_state(trial: TrialData) -> np.ndarray:
    """(S, 3) the pose the trial's controller saw at each sample: `extras["seen_pose"]`
    where the pose was measured by a camera (whose log, time-aligned, is the trial's state;
    sim.robots.measurement), else the state itself. Current-trial feedback compares the running
    trial's pose with this one, both seen the same way (the same latency and hold)."""
    seen = trial.extras.get("seen_pose")
    return trial.state if seen is None else seen


class _UniformTable:
    """Piecewise-linear lookup of a table sampled at t_j = j*dt; exact at grid times.

    Far cheaper per call than numpy.interp on every channel, which matters in the
    per-step loop of the plants.
    """

    def __init__(self, dt: float, values: np.ndarray) -> None:
        self.dt = dt
        self.values = values
        self.last = values.shape[-2] - 1

    def index(self, t: float) -> tuple[int, float]:
        f = t / self.dt
        i = int(f)
        if i >= self.last:
            return self.last, 0.0
        if i < 0:
            return 0, 0.0
        frac = f - i
        if frac < 1e-9:
            return i, 0.0
        if frac > 1.0 - 1e-9:
            return i + 1, 0.0
        return i, frac

    def rows(self, times: np.ndarray) -> np.ndarray:
        """at(*index(t)) for every t of times (T,), at once: the same arithmetic elementwise
        (IEEE, as in the scalar code), so the same bits. Shape (T, ...) of the rows."""
        f = np.asarray(times, float) / self.dt
        i = np.trunc(f)  # int(f): toward zero
        frac = f - i
        i = i.astype(np.intp)
        last = i >= self.last
        neg = i < 0
        lo = frac < 1e-9
        hi = frac > 1.0 - 1e-9
        i = np.where(last, self.last, np.where(neg, 0, np.where(hi & ~lo, i + 1, i)))
        frac = np.where(last | neg | lo | hi, 0.0, frac)
        v = np.moveaxis(self.values, -2, 0)  # (S, ...) rows first
        out = v[i].copy()
        mix = frac != 0.0
        if mix.any():
            j, w = i[mix], frac[mix].reshape(-1, *([1] * (v.ndim - 1)))
            out[mix] = v[j] * (1.0 - w) + v[j + 1] * w
        return out

    def at(self, i: int, frac: float, table: np.ndarray | None = None) -> np.ndarray:
        v = self.values if table is None else table
        if frac == 0.0:
            return v[..., i, :]
        return v[..., i, :] * (1.0 - frac) + v[..., i + 1, :] * frac


class FeedforwardController:
    """Open-loop input u(t) from a table (S, 2) on the trial grid (the first trial)."""

    def __init__(self, time: np.ndarray, inputs: np.ndarray) -> None:
        self._table = _UniformTable(float(time[1] - time[0]), np.asarray(inputs, float))

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return self._table.at(*self._table.index(t))

    def open_loop_inputs(self, time: np.ndarray) -> np.ndarray:
        """(S, 2) u at each of the times `time` (the OpenLoop protocol), as __call__ gives it."""
        return self._table.rows(time)


class LawBase:
    """Defaults of the LearningLaw protocol: trial 1 plays u_1 open loop; no sectors. (A law
    with a gain schedule declares its `schedule`; the others say `schedule = None`.)"""

    def first_controller(
        self, time: np.ndarray, first_input: np.ndarray, reference: np.ndarray
    ) -> TrialController:
        del reference
        return FeedforwardController(time, first_input)

    def active_sector(self, state: np.ndarray, reference: np.ndarray) -> np.ndarray | None:
        del state, reference
        return None

    def memory(self) -> dict[str, np.ndarray]:
        """Nothing: the update reads the last trial alone."""
        return {}

    def restore(self, memory: dict[str, np.ndarray]) -> None:
        from ilc.memory import refuse_foreign

        refuse_foreign(getattr(self, "name", type(self).__name__), memory, ())

    @property
    def settled(self) -> str | None:
        return None


class DLRPController:
    """u(t) = FF_s(t) + K1_s (x - x_k(t)), s the active sector (eq. 28).

    FF_s = u_k + K2_s edot_k is precomputed per sector, shape (sector, S, 2).
    """

    def __init__(
        self,
        schedule: GainSchedule,
        time: np.ndarray,
        feedforward: np.ndarray,
        prev_state: np.ndarray,
        schedule_on: ScheduleOn,
        reference_theta: np.ndarray,
    ) -> None:
        dt = float(time[1] - time[0])
        self._ff = _UniformTable(dt, feedforward)
        self._prev = np.asarray(prev_state, float)
        self._K1 = schedule.K1
        self._n = schedule.n_sectors
        self._on_reference = schedule_on == "reference"
        self._ref_theta = np.asarray(reference_theta, float)[:, None]

    def sector(self, t: float, x: np.ndarray) -> int:
        i, frac = self._ff.index(t)
        theta = float(self._ff.at(i, frac, self._ref_theta)[0]) if self._on_reference else x[2]
        return sector_of(theta, self._n)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        i, frac = self._ff.index(t)
        if self._on_reference:
            theta = float(self._ff.at(i, frac, self._ref_theta)[0])
        else:
            theta = float(x[2])
        s = sector_of(theta, self._n)
        ff = self._ff.at(i, frac, self._ff.values[s])
        dx = np.asarray(x, float) - self._ff.at(i, frac, self._prev)
        # ndarray.dot: the same BLAS product as `@` (bit for bit), without matmul's
        # per-call dispatch, which costs more than the 2x3 product itself
        return ff + self._K1[s].dot(dx)


@dataclass(frozen=True)
class DLRPLaw(LawBase):
    """The paper's law (eq. 28) with switched gains.

    schedule_on: which heading selects the sector, the measured theta of the running trial
    (the paper's choice, evaluated inside the solver) or the reference theta.
    options: Q-filter, gain scale, forgetting, phase lead, projection (ilc.options, eq. O),
    start rectification (eq. R); the default is the paper's law, bit for bit.
    first_input: u_1 (S, 2), which forgetting pulls towards (needed only when
    options.forgetting > 0).
    vehicle: the car's input limits, which the projection P needs (options.project_inputs).
    """

    schedule: GainSchedule
    schedule_on: ScheduleOn = "measured"
    name: str = "dlrp"
    options: LearningOptions = LearningOptions()
    first_input: np.ndarray | None = None
    vehicle: VehicleLike | None = None
    camera: CameraModel | None = None
    # with a camera: every trial's measured mean square per channel (trial, 2), which the
    # falling gain of eq. (GA) reads; appended once per trial by `controller`
    _sigma: list = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.options.start_window is None:  # no design asked for a rectified start
            object.__setattr__(self, "options", dataclasses.replace(self.options, start_window=0.0))
        if self.options.project_inputs and self.vehicle is None:
            raise JetracerError(
                "learning project_inputs needs the vehicle limits (DLRPLaw vehicle=); none given"
            )

    def feedforward(self, prev: TrialData, reference: np.ndarray | None = None) -> np.ndarray:
        """u_k + K2_s edot_k for every sector s, shape (sector, S, 2); with options, eq. (O).

        reference (S, 3) is needed only with options.start_window > 0 (eq. R)."""
        error = prev.error
        if self.options.start_window != 0.0:
            if reference is None:
                raise ValueError("learning start_window needs the reference (S, 3)")
            error = error + start_rectification(prev.time, reference, self.options.start_window)
        edot = error_derivative(error, prev.time)
        leads = self.schedule.lead
        K2 = self.schedule.K2
        noisy = self.camera is not None and self.camera.noisy
        if self.camera is not None:
            # eq. (G): each channel's gain by its share that repeats, falling as 1/n from
            # the noise floor on (eq. GA, over every trial so far)
            history = np.array([*self._sigma, channel_mean_square(prev.error)])
            g = falling_gain(history, self.camera.channel_noise())
            K2 = K2 * g[None, :, None]
        if self.options.active or leads is not None:
            return learned_feedforward(
                prev.input,
                edot,
                K2,
                prev.time,
                self.options,
                self.first_input,
                leads=leads,
                vehicle=self.vehicle,
                q_ends="fit" if noisy else "sample",
            )
        return prev.input[None] + np.einsum("sij,tj->sti", K2, edot)

    def memory(self) -> dict[str, np.ndarray]:
        """With a camera, the measured mean square of every trial so far (trial, 2), which
        the falling gain reads (eq. GA); nothing without one."""
        if self.camera is None:
            return {}
        return {"gain_sigma": np.array(self._sigma, float).reshape(-1, 2)}

    def restore(self, memory: dict[str, np.ndarray]) -> None:
        from ilc.memory import refuse_foreign

        refuse_foreign(self.name, memory, ("gain_sigma",) if self.camera is not None else ())
        self._sigma.clear()
        if "gain_sigma" in memory:
            self._sigma.extend(np.asarray(memory["gain_sigma"], float).reshape(-1, 2))

    def active_sector(self, state: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Sector in force at each sample (S,) for a trial's state and reference (S, 3)."""
        heading = reference[:, 2] if self.schedule_on == "reference" else state[:, 2]
        return self.schedule.sector(heading)

    def controller(self, prev: TrialData, reference: np.ndarray) -> DLRPController:
        ff = self.feedforward(prev, reference)
        if self.camera is not None:  # trial k is now part of the history eq. (GA) reads
            self._sigma.append(channel_mean_square(prev.error))
        return DLRPController(
            self.schedule,
            prev.time,
            ff,
            seen_state(prev),
            self.schedule_on,
            reference[:, 2],
        )
