"""The interface every plant implements, and what one control period returns.

A plant is reset to an initial pose at the start of each trial, then advanced one control
period at a time with an input held over that period (zero-order hold, as on the robot).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class StepResult:
    """What the plant reports after one control period.

    pose: measured [x, y, theta] (m, m, rad), theta unwrapped (continuous over the trial).
    applied: the (v, omega) the vehicle actually received after its limits.
    saturated: whether a limit clipped the input.
    extras: per-step channels the plant knows (name -> scalar or 1-D array); every step of
        one plant returns the same names and shapes.
    failed: None, or why the trial cannot go on (non-finite state, flipped car, ...).
    """

    pose: np.ndarray
    applied: np.ndarray
    saturated: bool = False
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    failed: str | None = None


@dataclass(frozen=True)
class PlayedTrial:
    """What a plant that plays a whole trial reports (TrialPlayer.play): the samples of
    reset + step up to and including the first failed one, as arrays, row j what the j-th
    StepResult holds (row 0 the reset's), and the inputs the controller gave.

    pose (R, 3), applied (R, 2) (row 0 zero), saturated (R,) 0/1, extras channel ->
    (R, ...), command (C, 2): the controller's input at each sample it was asked at (every
    sample of a finished trial, the last one included; R - 1 of a failed one), failed:
    the failure of the last row or None; R samples measured.
    """

    pose: np.ndarray
    applied: np.ndarray
    saturated: np.ndarray
    extras: dict[str, np.ndarray]
    command: np.ndarray
    failed: str | None = None


@dataclass(frozen=True)
class World:
    """What a plant's world looks like, for drawing it (sim/recording): the car and the floor.

    kind: the plant's kind (sim/robots); its entry's `world` says how it is drawn: a box car
    of `wheelbase` x `track` ("box", the kinematic plant) or the car built from the geoms
    of the MJCF at `model_path` ("mjcf", the MuJoCo car). patches: floor rectangles with
    their own friction (objects with x_min, x_max, y_min, y_max in m and friction, 1).
    """

    kind: str
    wheelbase: float  # m, rear to front axle
    track: float  # m, between the left and right wheels
    model_path: Path | None = None  # MJCF the car is built from (MuJoCo plants)
    patches: tuple = ()
    # the plant's compiled mujoco.MjModel of model_path, when it has one: the car is drawn
    # from it without compiling the file a second time
    model: object | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class StartMotion:
    """How the car moves at the start of a trial (plant.start = "rolling"): the reference's
    start speed, yaw rate and steering angle; the plant sets its wheel spins to match."""

    v: float  # m/s, rear-axle speed along the heading
    omega: float  # rad/s, yaw rate
    delta: float  # rad, bicycle steering angle (eq. 25: omega = v tan(delta) / L)


@runtime_checkable
class Plant(Protocol):
    """Shared plant interface (kinematic and MuJoCo pass one conformance test)."""

    name: str
    control_period: float  # s
    # the extras keys every StepResult reports, each registered in sim/robots/channels.py
    channels: tuple[str, ...]

    def world(self) -> World:
        """The car and floor this plant simulates, for drawing."""
        ...

    def reset(self, pose0: np.ndarray, trial: int, motion: StartMotion | None = None) -> StepResult:
        """Put the car at pose0 = [x, y, theta] for trial `trial` (1-based), at rest or, with
        `motion`, rolling (a plant whose state is the pose alone ignores it); the result's
        pose is the first measured sample, `applied` is zero."""
        ...

    def step(self, u: np.ndarray) -> StepResult:
        """Hold input u = [v, omega] for one control period and report the new sample."""
        ...


@runtime_checkable
class TrialPlayer(Plant, Protocol):
    """Optional: a plant that runs a whole trial in one call, the controller in its loop.
    The experiment uses `play` when `plays_trials` is true. What it returns must be the
    same bits as the stepped trial (sim.run.experiment.step_trial: reset, then at each sample
    u = controller(t_j, pose_j), step(u), until a step fails or the grid ends; check_plant
    compares them); what it saves is the work around each period: no StepResult or
    channel dict per period, the channels derived once over the trial's stored rows, and
    for an open-loop controller (ilc.update.OpenLoop) the inputs taken before the trial."""

    plays_trials: bool

    def play(
        self,
        controller,
        time: np.ndarray,
        pose0: np.ndarray,
        trial: int,
        motion: StartMotion | None = None,
    ) -> PlayedTrial:
        """reset(pose0, trial, motion), then the controller's input held for each period of
        the grid `time` (S,)."""
        ...


@runtime_checkable
class TrialIntegrator(Plant, Protocol):
    """Optional: a plant that can integrate a whole trial with the controller evaluated
    inside its ODE solver (the paper's ode45 run: current-trial feedback on the exact
    state) instead of step by step. The experiment uses `simulate` when `integrates_trial`
    is true (the kinematic plant with integrator "rk45")."""

    integrates_trial: bool

    def simulate(
        self, controller, time: np.ndarray, pose0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(state (S, 3), commanded input (S, 2), applied input (S, 2), saturated (S,)) of
        one trial on the grid `time` from pose0."""
        ...


_CONFORMS: dict[tuple[type, type], bool] = {}


def conforms(obj: object, protocol: type) -> bool:
    """isinstance(obj, protocol) for a runtime-checkable protocol, decided once per class:
    the check walks the protocol's members (~20-30 us on Python 3.11), which the trial loop
    would pay every trial. Every plant and controller here declares its protocol members
    on the class or sets them in __init__, so the answer is the class's."""
    key = (type(obj), protocol)
    hit = _CONFORMS.get(key)
    if hit is None:
        hit = _CONFORMS[key] = isinstance(obj, protocol)
    return hit
