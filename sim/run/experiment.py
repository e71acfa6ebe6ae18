"""The ILC experiment loop, plant-agnostic: trial after trial, learn between trials.

Every trial starts on the reference (x_k(0) = s_ref(0), docs/theory.md §7). Trial 1 plays
the initial input; after each trial the error e_k (theta unwrapped), its derivative and the
learning law give the controller of the next trial.

A plant seen through a camera (sim.robots.measurement) reports the tracker's log beside the pose
its controller saw; the law learns from the trial as the lab has it afterwards
(sim.robots.measurement.logged_trial: state = the camera log, time-aligned, theta unwrapped by
the rig), and the metrics come twice: rms_error, max_error, rms_position_error,
final_error on that measured pose, and the same with the suffix _true on the pose the
simulated car reached (what a lab cannot see).

A trial that fails (the plant diverged, the car flipped) is judged over the whole trial
grid with the car held where the failure left it (its last finite pose to the end): a
failure at t = 0.02 s reports the error of a car that stopped there, not the RMS of the
few samples before it. The failure itself is in the metrics' "failed" and the status.

Status of a run (the rule, applied after the last trial), on rms_error_true where the
trials have it (a camera run: the camera's noise is no tracking error), else rms_error;
the reason names the metric:
- "failed": a trial could not finish (plant divergence, flipped car); finished trials kept.
- "diverged": a non-finite error, or the last trial's error above the first trial's
  (unless the law settled on its best trial: then "stalled", below).
- "converged": the last trial's error at or below `tolerance`.
- "stalled": otherwise (bounded, but not below the tolerance); a law that settled on its
  best trial (LearningLaw.settled: its trust region spent) says so in the reason.
"""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ilc.trial import TrialData, tracking_error, trial_metrics
from ilc.update import LearningLaw, TrialController
from sim.robots.measurement import logged_trial
from sim.robots.plant import (
    Plant,
    PlayedTrial,
    StartMotion,
    TrialIntegrator,
    TrialPlayer,
    conforms,
)
from sim.run.metrics import mismatch_metrics

TrialCallback = Callable[[int, TrialData, dict], None]
_F64 = np.dtype(np.float64)


@dataclass(frozen=True)
class ExperimentResult:
    """All trials of one run, their metrics (one dict per trial, 1-based `trial` key) and
    the status with the reason it was given."""

    trials: tuple[TrialData, ...]
    metrics: tuple[dict, ...]
    status: str
    reason: str
    extras: dict = field(default_factory=dict)


def run_trial(
    plant: Plant,
    controller: TrialController,
    time: np.ndarray,
    reference: np.ndarray,
    trial: int = 1,
    start: StartMotion | None = None,
) -> TrialData:
    """One trial on the control grid `time`: sample j is measured, then u_j is held for one
    period. The RK45 kinematic plant instead integrates with the law inside the solver; a
    plant that plays whole trials (sim.robots.plant.TrialPlayer: the MuJoCo car) runs the same
    loop itself and returns its arrays, the same bits as stepping it here.
    start: None (the car at rest on reference[0]) or the motion of a rolling start.
    Stepped, the trial's StepResults are kept until it ends and stacked then: a plant
    returns fresh arrays in each (as every plant here does) and does not change them."""
    if conforms(plant, TrialIntegrator) and plant.integrates_trial:
        state, cmd, applied, saturated = plant.simulate(controller, time, reference[0])
        failed = (
            None if np.all(np.isfinite(state)) else "RK45 integration failed (non-finite state)"
        )
        extras = {"applied_input": applied, "saturated": saturated.astype(float)}
        return TrialData(time, state, cmd, tracking_error(reference, state), extras, failed)

    n = len(time)
    if conforms(plant, TrialPlayer) and plant.plays_trials:
        # the plant runs the trial itself (sim.robots.plant.TrialPlayer): the same bits
        played = plant.play(controller, time, reference[0], trial, start)
    else:
        played = step_trial(plant, controller, time, reference[0], trial, start)
    done = len(played.pose)
    failed = played.failed
    if done == n and failed is None:  # all measured: the played arrays are the trial's
        state, cmd, extras = played.pose, played.command, dict(played.extras)
        applied, saturated = played.applied, played.saturated
    else:  # NaN (zeros for applied, saturated) past the last sample measured
        state = np.full((n, 3), np.nan)
        cmd = np.full((n, 2), np.nan)
        applied = np.zeros((n, 2))
        saturated = np.zeros(n)
        state[:done] = played.pose
        cmd[: len(played.command)] = played.command
        applied[:done] = played.applied
        saturated[:done] = played.saturated
        extras = {}
        for key, rows in played.extras.items():
            extras[key] = np.full((n, *rows.shape[1:]), np.nan)
            extras[key][:done] = rows
    j_done = done - 1
    # StepResult j+1 reports the input applied over [t_j, t_{j+1}); shift it back to j.
    extras["applied_input"] = _shift_back(applied)
    extras["saturated"] = _shift_back(saturated)
    if failed:
        failed = f"{failed} at t = {time[j_done]:.3f} s"
    return TrialData(time, state, cmd, tracking_error(reference, state), extras, failed)


def _shift_back(a: np.ndarray) -> np.ndarray:
    """a[j + 1] at j, the last row repeated."""
    out = np.empty_like(a)
    out[:-1] = a[1:]
    out[-1] = a[-1]
    return out


def step_trial(
    plant: Plant,
    controller: TrialController,
    time: np.ndarray,
    pose0: np.ndarray,
    trial: int = 1,
    start: StartMotion | None = None,
) -> PlayedTrial:
    """One trial stepped period by period: reset(pose0, trial, start), then at each sample
    u = controller(t_j, pose_j) and step(u), until a step fails or the grid ends; the
    samples measured as rows. This is the definition a TrialPlayer's `play` must equal
    (sim.validation.check.check_plant compares them)."""
    n = len(time)
    res = (
        plant.reset(pose0, trial=trial)
        if start is None
        else plant.reset(pose0, trial=trial, motion=start)
    )
    failed = res.failed
    # The loop only collects each period's results; they are stacked once after it (the
    # same values as per-row stores, without a numpy store per channel per period).
    results = [res]
    inputs: list[np.ndarray] = []
    times = time.tolist()  # the same floats as float(time[j]), without a numpy scalar each
    step, append = plant.step, results.append
    for j in range(n):
        if failed:
            break
        u = np.asarray(controller(times[j], res.pose), float)
        inputs.append(u)
        if j == n - 1:
            break
        res = step(u)
        append(res)
        failed = res.failed
    return PlayedTrial(
        np.array([r.pose for r in results], float),
        np.array([r.applied for r in results], float),
        np.array([r.saturated for r in results], float),
        _stack_extras([r.extras for r in results], len(results)),
        np.array(inputs, float).reshape(len(inputs), 2),
        failed,
    )


def _stack_extras(rows: list[dict], n: int) -> dict[str, np.ndarray]:
    """Channel -> (n, ...) float array of the per-period extras rows[j] (NaN where a row
    lacks a channel or beyond the rows): each channel stacked at once when every row has
    the same channels of the same shape (the plants' case), else row by row."""
    store: dict[str, np.ndarray] = {}
    if not rows:
        return store
    first = rows[0]
    keys = first.keys()
    if all(r.keys() == keys for r in rows):
        for key in keys:
            buf = store[key] = np.full((n, *np.shape(first[key])), np.nan)
            try:
                buf[: len(rows)] = [r[key] for r in rows]
            except ValueError:  # rows of different shapes: row by row
                del store[key]
                break
        else:
            return store
        store.clear()
    for j, new in enumerate(rows):
        _store_extras(store, new, j, n)
    return store


def _store_extras(store: dict[str, np.ndarray], new: dict, j: int, n: int) -> None:
    for key, value in new.items():
        buf = store.get(key)
        if buf is None:
            buf = store[key] = np.full((n, *np.shape(value)), np.nan)
        kind = type(value)
        if kind is float or kind is np.float64 or (kind is np.ndarray and value.dtype == _F64):
            buf[j] = value
        else:
            buf[j] = np.asarray(value, float)


def run_experiment(
    plant: Plant,
    law: LearningLaw,
    time: np.ndarray,
    reference: np.ndarray,
    first_input: np.ndarray,
    n_trials: int,
    tolerance: float = 1e-2,
    on_trial: TrialCallback | None = None,
    report: Callable[[int, TrialData], TrialData] | None = None,
    keep_trials: bool = True,
    start: StartMotion | None = None,
    path_from: float = 0.0,
) -> ExperimentResult:
    """Run n_trials trials of ILC.

    time (S,) s and reference (S, 3) define the grid; first_input (S, 2) is u_1. The
    callback is called after every finished trial with (k, trial, metrics) — recorders and
    writers hook in there, so a crash loses at most the trial in progress.

    `report` maps each learning trial to the trial that is measured and reported (the
    replay protocol: learn on one plant, play the learned input on another). The law learns
    from the learning trial; metrics, callbacks and the result hold the reported one, and
    the learning trial's errors are kept as learning_rms_error, learning_rms_position_error.

    keep_trials=False leaves the result's `trials` empty, so memory does not grow with the
    trials (a run directory keeps them through `on_trial`).
    start: None (every trial from rest) or the motion of a rolling start (sim.robots.plant).
    path_from (s): where the path begins after a run-up; rms_position_error_path is the
    position error over t >= path_from (the path alone; rms_position_error: the trial).
    """
    trials: list[TrialData] = []
    metrics: list[dict] = []
    controller: TrialController = law.first_controller(time, first_input, reference)
    for k in range(1, n_trials + 1):
        t0 = _time.perf_counter()
        learned = run_trial(plant, controller, time, reference, trial=k, start=start)
        replayed = report is not None and not learned.failed
        trial = report(k, learned) if replayed else learned
        # through a camera: the trial as the lab's log has it (no-op without a camera)
        learned = logged_trial(learned, reference)
        trial = logged_trial(trial, reference) if replayed else learned
        measured = np.all(np.isfinite(trial.state), axis=1)
        with np.errstate(invalid="ignore"):  # NaN headings past a failure: no sector there
            sector = law.active_sector(trial.state, reference)
        if sector is not None:
            trial.extras["sector"] = np.where(measured, sector.astype(float), np.nan)
        judged = _held(trial, reference)
        m = {"trial": k, **trial_metrics(judged)}
        if replayed:
            lm = trial_metrics(_held(learned, reference))
            m["learning_rms_error"] = lm["rms_error"]
            m["learning_rms_position_error"] = lm["rms_position_error"]
        on_path = time >= path_from - 1e-9
        if on_path.all():
            # no run-up: the path is the whole trial (the same norms, the same mean)
            m["rms_position_error_path"] = m["rms_position_error"]
        else:
            m["rms_position_error_path"] = _path_error(judged, reference, on_path)
        m["wall_time"] = _time.perf_counter() - t0
        m.update(mismatch_metrics(trial))
        true = trial.extras.get("true_pose")
        if true is not None:  # a camera-measured plant: the errors it does not see
            exact = _held(_with_state(trial, true, reference), reference)
            m.update({f"{key}_true": v for key, v in trial_metrics(exact).items()})
        if "saturated" in trial.extras:  # a 0/1 flag: the mean of the samples measured
            sat = trial.extras["saturated"]
            seen = sat[~np.isnan(sat)]
            m["saturated_fraction"] = float(seen.mean()) if seen.size else float("nan")
        if trial.failed:
            m["failed"] = trial.failed
        if keep_trials:
            trials.append(trial)
        metrics.append(m)
        if on_trial is not None:
            on_trial(k, trial, m)
        if learned.failed or trial.failed:
            break
        if k < n_trials:
            controller = law.controller(learned, reference)
    status, reason = classify(metrics, tolerance, law.settled)
    return ExperimentResult(
        tuple(trials), tuple(metrics), status, reason, {"status_metric": status_metric(metrics)}
    )


def _path_error(trial: TrialData, reference: np.ndarray, on_path: np.ndarray) -> float:
    """RMS position error (m) over the samples `on_path` (finite ones; NaN if none)."""
    pos = np.linalg.norm(reference[on_path, :2] - trial.state[on_path, :2], axis=1)
    pos = pos[np.isfinite(pos)]
    return float(np.sqrt(np.mean(pos**2))) if pos.size else float("nan")


def _held(trial: TrialData, reference: np.ndarray) -> TrialData:
    """The trial as its metrics judge it (module docstring): a trial with non-finite poses
    (failed) with its last finite pose held to the end and the error recomputed; NaN if it
    has none. A complete trial as it is."""
    state = trial.state
    finite = np.all(np.isfinite(state), axis=1)
    if finite.all():
        return trial if np.isfinite(trial.error).all() else _with_state(trial, state, reference)
    if not finite.any():
        return _with_state(trial, np.full_like(state, np.nan), reference)
    # index of the newest finite row at each sample (rows before the first finite: that one)
    last = np.maximum.accumulate(np.where(finite, np.arange(len(state)), -1))
    last[last < 0] = int(np.argmax(finite))
    return _with_state(trial, state[last], reference)


def _with_state(trial: TrialData, state: np.ndarray, reference: np.ndarray) -> TrialData:
    return dataclasses.replace(trial, state=state, error=tracking_error(reference, state))


def status_metric(metrics: list[dict]) -> str:
    """The metric the status is judged on: rms_error_true where every trial has it (the
    simulator knows the true pose behind a camera), else rms_error."""
    return "rms_error_true" if all("rms_error_true" in m for m in metrics) else "rms_error"


def classify(metrics: list[dict], tolerance: float, settled: str | None = None) -> tuple[str, str]:
    """The status rule in the module docstring; `settled`: why the law stopped learning
    (LearningLaw.settled), which a run that is not converged reports as "stalled"."""
    last = metrics[-1]
    if last.get("failed"):
        return "failed", f"trial {last['trial']} failed: {last['failed']}"
    key = status_metric(metrics)
    name = key + (" (true pose)" if key == "rms_error_true" else "")
    rms = np.array([m[key] for m in metrics])
    if not np.all(np.isfinite(rms)):
        return "diverged", f"non-finite {name}"
    if settled and rms[-1] > tolerance:  # replaying its best trial: bounded, says why
        return "stalled", f"{settled}; {name} {rms[-1]:.3g} above tolerance {tolerance:.3g}"
    if rms[-1] > rms[0]:
        return "diverged", f"{name} grew from {rms[0]:.3g} (trial 1) to {rms[-1]:.3g}"
    if rms[-1] <= tolerance:
        return "converged", f"{name} {rms[-1]:.3g} <= tolerance {tolerance:.3g}"
    return "stalled", f"{name} {rms[-1]:.3g} above tolerance {tolerance:.3g}"
