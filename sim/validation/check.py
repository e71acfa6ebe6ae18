"""`check_plant`: does a plant keep the Plant protocol (sim/robots/plant.py)? In the spirit of
Gymnasium's `check_env`: one call that drives the plant and raises PlantCheckError naming
the first broken promise.

Checked, in order:
- the attributes: `name` (a string), `control_period` (a finite number > 0 s), `channels`
  (a tuple of keys registered in sim/robots/channels.py, no duplicates);
- `world()`: a sim.robots.plant.World of a registered kind (sim/robots) that the plant's name
  starts with, wheelbase and track > 0; a world drawn from its model file (the kind's
  `world` "mjcf") names an MJCF file that exists;
- `reset(pose0, trial)`: a StepResult with pose (3,) finite, applied = [0, 0], no failure,
  extras exactly the declared channels with their registered shapes;
- `step(u)` over an input sequence: pose (3,) and applied (2,) finite, saturated a bool,
  extras as declared, no failure;
- replays: a second reset to the same trial and the same inputs give the same bits (pose,
  applied, saturated, every extra); a reset to another trial and back does too; so does a
  rolling start (`reset(pose0, trial, StartMotion)`), run twice;
- bad input: a start pose of the wrong shape or not finite and an input of the wrong shape
  raise (JetracerError or ValueError) with a message; a non-finite input ends in a failed
  step, never in a pose that looks valid;
- plants that integrate a trial themselves (sim.robots.plant.TrialIntegrator with
  integrates_trial): `simulate` returns state (S, 3), commanded and applied input (S, 2),
  saturated (S,), finite, and the same bits when run twice;
- plants that run a trial in one call (sim.robots.plant.TrialPlayer with plays_trials): `play`
  gives the bits of the stepped trial (pose, applied, saturated, every extra, the inputs
  given, the failure) for an open-loop controller from rest and rolling, one with a
  non-finite input midway, and a controller with feedback.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ilc.errors import JetracerError
from sim.robots import ROBOTS
from sim.robots.channels import SIGNALS
from sim.robots.plant import (
    Plant,
    PlayedTrial,
    StartMotion,
    StepResult,
    TrialIntegrator,
    TrialPlayer,
    World,
)
from sim.robots.vehicle import steering_from_omega


class PlantCheckError(AssertionError):
    """A plant broke a promise of the Plant protocol (the message says which)."""


def default_inputs(n: int = 40, period: float = 0.06) -> np.ndarray:
    """A non-trivial input sequence: speed ramping 0.3 -> 0.8 m/s over 1 s and turns that
    alternate (omega = 1.5 sin(2 t) rad/s), within the JetRacer's limits."""
    t = period * np.arange(n)
    return np.c_[0.3 + 0.5 * np.minimum(t, 1.0), 1.5 * np.sin(2.0 * t)]


def _fail(plant: Plant, what: str) -> PlantCheckError:
    return PlantCheckError(f"plant {getattr(plant, 'name', type(plant).__name__)!r}: {what}")


def _check_result(plant: Plant, res: object, where: str, first: bool = False) -> StepResult:
    if not isinstance(res, StepResult):
        raise _fail(plant, f"{where} returned {type(res).__name__}, not a StepResult")
    pose, applied = np.asarray(res.pose), np.asarray(res.applied)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise _fail(plant, f"{where}: pose must be 3 finite numbers, got {res.pose!r}")
    if applied.shape != (2,) or not np.all(np.isfinite(applied)):
        raise _fail(plant, f"{where}: applied must be 2 finite numbers, got {res.applied!r}")
    if first and np.any(applied != 0.0):
        raise _fail(plant, f"{where}: applied must be [0, 0] at reset, got {res.applied!r}")
    if not isinstance(res.saturated, bool | np.bool_):
        raise _fail(plant, f"{where}: saturated must be a bool, got {res.saturated!r}")
    if res.failed is not None:
        raise _fail(plant, f"{where}: failed on a valid input: {res.failed}")
    declared = set(plant.channels)
    if set(res.extras) != declared:
        extra, missing = sorted(set(res.extras) - declared), sorted(declared - set(res.extras))
        raise _fail(
            plant,
            f"{where}: extras {sorted(res.extras)} are not the declared channels "
            f"(undeclared {extra}, missing {missing})",
        )
    for key, value in res.extras.items():
        arr = np.asarray(value, float)
        shape = SIGNALS[key].shape
        if arr.shape != shape:
            raise _fail(plant, f"{where}: extra {key!r} has shape {arr.shape}, registered {shape}")
        if not np.all(np.isfinite(arr)):
            raise _fail(plant, f"{where}: extra {key!r} is not finite: {value!r}")
    return res


def _signature(results: Sequence[StepResult]) -> list[tuple]:
    return [
        (
            np.asarray(r.pose).tobytes(),
            np.asarray(r.applied).tobytes(),
            bool(r.saturated),
            tuple((k, np.asarray(v, float).tobytes()) for k, v in sorted(r.extras.items())),
        )
        for r in results
    ]


def _drive(
    plant: Plant,
    pose0: np.ndarray,
    trial: int,
    inputs: np.ndarray,
    motion: StartMotion | None = None,
) -> list[StepResult]:
    where = f"reset(trial={trial})" if motion is None else f"reset(trial={trial}, {motion})"
    res = plant.reset(pose0, trial) if motion is None else plant.reset(pose0, trial, motion)
    out = [_check_result(plant, res, where, first=True)]
    for j, u in enumerate(inputs):
        out.append(_check_result(plant, plant.step(u), f"step {j + 1} (u = {u.tolist()})"))
    return out


def _raises(plant: Plant, what: str, call) -> None:
    try:
        call()
    except (JetracerError, ValueError) as exc:
        if not str(exc):
            raise _fail(plant, f"{what} raised {type(exc).__name__} without a message") from None
        return
    except Exception as exc:  # the wrong kind of error: a crash, not a clear message
        raise _fail(plant, f"{what} raised {type(exc).__name__}: {exc}") from None
    raise _fail(plant, f"{what} was accepted")


def check_plant(
    plant: Plant,
    inputs: np.ndarray | None = None,
    pose0: Sequence[float] = (0.5, -0.3, 0.4),
) -> None:
    """Raise PlantCheckError at the first promise of the Plant protocol `plant` breaks
    (module docstring); `inputs` (n, 2) [v, omega] default `default_inputs()`."""
    name = getattr(plant, "name", None)
    if not isinstance(name, str) or not name:
        raise _fail(plant, f"name must be a non-empty string, got {name!r}")
    dt = getattr(plant, "control_period", None)
    if (
        isinstance(dt, bool)
        or not isinstance(dt, int | float)
        or not (math.isfinite(dt) and dt > 0)
    ):
        raise _fail(plant, f"control_period must be a finite number > 0 s, got {dt!r}")
    channels = getattr(plant, "channels", None)
    if not isinstance(channels, tuple) or len(set(channels)) != len(channels):
        raise _fail(plant, f"channels must be a tuple of distinct keys, got {channels!r}")
    unknown = [k for k in channels if k not in SIGNALS]
    if unknown:
        raise _fail(plant, f"channels {unknown} are not registered in sim/robots/channels.py")
    if not isinstance(plant, Plant):
        raise _fail(plant, "does not implement the Plant protocol (world, reset, step)")

    world = plant.world()
    if not isinstance(world, World):
        raise _fail(plant, f"world() returned {type(world).__name__}, not a sim.robots.plant.World")
    if world.kind not in ROBOTS or not name.startswith(world.kind):
        raise _fail(plant, f"world().kind {world.kind!r} does not name the plant's kind")
    if not (world.wheelbase > 0 and world.track > 0):
        raise _fail(plant, f"world() wheelbase and track must be > 0, got {world}")
    drawn = ROBOTS[world.kind].world  # sim/robots: a box, or the geoms of its model file
    if drawn == "mjcf" and (world.model_path is None or not world.model_path.is_file()):
        raise _fail(
            plant, f"world() of a MuJoCo plant must name its MJCF file, got {world.model_path}"
        )

    u = default_inputs(period=dt) if inputs is None else np.asarray(inputs, float)
    p0 = np.asarray(pose0, float)
    first = _signature(_drive(plant, p0, 1, u))
    if _signature(_drive(plant, p0, 1, u)) != first:
        raise _fail(plant, "two runs of trial 1 with the same inputs differ (not replayable)")
    _drive(plant, p0, 2, u[: len(u) // 2])
    if _signature(_drive(plant, p0, 1, u)) != first:
        raise _fail(plant, "trial 1 after a trial 2 differs from trial 1 before it")
    # a rolling start at the first input's speed and yaw rate (bicycle steering, eq. 25)
    v0, w0 = float(u[0, 0]), float(u[0, 1])
    motion = StartMotion(v=v0, omega=w0, delta=steering_from_omega(v0, w0, world.wheelbase))
    rolling = _signature(_drive(plant, p0, 1, u, motion))
    if _signature(_drive(plant, p0, 1, u, motion)) != rolling:
        raise _fail(plant, "two rolling starts of trial 1 with the same inputs differ")

    _raises(plant, "reset with a pose of 2 numbers", lambda: plant.reset(np.zeros(2), 1))
    _raises(plant, "reset with a non-finite pose", lambda: plant.reset(np.array([0, np.nan, 0]), 1))
    plant.reset(p0, 1)
    _raises(plant, "step with an input of 3 numbers", lambda: plant.step(np.ones(3)))
    plant.reset(p0, 1)
    res = plant.step(np.array([np.nan, 0.0]))
    if res.failed is None:
        raise _fail(plant, "a non-finite input did not fail the step")

    if isinstance(plant, TrialIntegrator) and plant.integrates_trial:
        _check_simulate(plant, p0, u)
    if isinstance(plant, TrialPlayer) and plant.plays_trials:
        _check_play(plant, p0, u, motion)


def _check_play(
    plant: TrialPlayer, pose0: np.ndarray, inputs: np.ndarray, motion: StartMotion
) -> None:
    """`play` gives the bits of the stepped trial (sim.run.experiment.step_trial): an
    open-loop controller from rest and rolling, one with a non-finite input midway (the
    trial fails there), and a controller that feeds the measured heading back."""
    from ilc.update import FeedforwardController
    from sim.run.experiment import step_trial

    time = plant.control_period * np.arange(len(inputs) + 1)
    table = np.vstack([inputs, inputs[-1:]])
    broken = table.copy()
    broken[len(inputs) // 2] = np.nan
    open_loop = FeedforwardController(time, table)

    def feedback(t: float, x: np.ndarray) -> np.ndarray:  # u_j + a heading correction
        u = open_loop(t, x)
        return np.array([u[0], u[1] - 0.5 * (x[2] - pose0[2])])

    for controller, start, what in (
        (open_loop, None, "open loop from rest"),
        (open_loop, motion, "open loop rolling"),
        (FeedforwardController(time, broken), None, "with a non-finite input"),
        (feedback, None, "with feedback"),
    ):
        want = step_trial(plant, controller, time, pose0, 1, start)
        played = (
            plant.play(controller, time, pose0, 1)
            if start is None
            else plant.play(controller, time, pose0, 1, start)
        )
        if not isinstance(played, PlayedTrial):
            raise _fail(plant, f"play returned {type(played).__name__}, not a PlayedTrial")
        pairs = [
            (key, getattr(want, key), getattr(played, key))
            for key in ("pose", "applied", "saturated", "command")
        ]
        pairs += [
            (f"extra {key}", want.extras[key], played.extras.get(key, np.zeros(0)))
            for key in plant.channels
        ]
        for key, a, b in pairs:
            a, b = np.asarray(a, float), np.asarray(b, float)
            if a.shape != b.shape or a.tobytes() != b.tobytes():
                raise _fail(plant, f"play {what}: {key} differs from the stepped trial")
        if played.failed != want.failed:
            raise _fail(plant, f"play {what}: failed {played.failed!r}, stepped {want.failed!r}")


def _check_simulate(plant: TrialIntegrator, pose0: np.ndarray, inputs: np.ndarray) -> None:
    time = plant.control_period * np.arange(len(inputs))

    def controller(t: float, x: np.ndarray) -> np.ndarray:  # u_j held, no feedback
        return inputs[min(int(round(t / plant.control_period)), len(inputs) - 1)]

    out = plant.simulate(controller, time, pose0)
    shapes = ((len(time), 3), (len(time), 2), (len(time), 2), (len(time),))
    for arr, shape, what in zip(
        out, shapes, ("state", "command", "applied", "saturated"), strict=True
    ):
        arr = np.asarray(arr, float)
        if arr.shape != shape or not np.all(np.isfinite(arr)):
            raise _fail(plant, f"simulate: {what} must be finite of shape {shape}, got {arr.shape}")
    if not np.array_equal(out[0][0], pose0):
        raise _fail(plant, f"simulate: the state must start at pose0, got {out[0][0]}")
    again = plant.simulate(controller, time, pose0)
    if any(not np.array_equal(a, b) for a, b in zip(out, again, strict=True)):
        raise _fail(plant, "simulate: two runs with the same controller differ")
