"""One run end to end: scenario -> gains -> plant -> trials -> run directory.

`prepare` does every check that can fail on user input (scenario values, design
feasibility, reference feasibility, model file) before anything is written; `execute` then
writes the run directory as the run goes, through sim.run.rundir (its layout and readers are
documented there and in docs/run_directory.md). A crash or a kill loses at most the trial
in progress.
"""

from __future__ import annotations

import functools
import hashlib
import json
import platform
import signal
import sys
import threading
import time as _time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ilc.errors import JetracerError
from ilc.trial import TrialData
from ilc.update import LearningLaw
from sim.robots import robot
from sim.robots.plant import Plant, StartMotion
from sim.robots.vehicle import VehicleParams, steering_from_omega
from sim.run import build
from sim.run.experiment import run_experiment
from sim.run.rundir import RunWriter
from sim.scenario.config import Scenario, scenario_file
from sim.scenario.feasibility import Feasibility
from sim.scenario.references import Reference, ReferenceSamples


@dataclass(frozen=True)
class Prepared:
    """Everything a run needs, built and checked before any file is written."""

    scenario: Scenario
    reference: Reference
    samples: ReferenceSamples
    first_input: np.ndarray
    vehicle: VehicleParams
    plant: Plant
    law: LearningLaw
    design: dict[str, Any]
    feasibility: Feasibility
    run_id: str
    learner: Plant | None = None  # the kinematic plant that learns in the replay protocols
    design_cache: Any = None  # sim.run.design_cache.Outcome of a designed schedule, else None


def run_id_of(s: Scenario) -> str:
    digest = hashlib.sha1(json.dumps(s.to_dict(), sort_keys=True).encode()).hexdigest()[:8]
    return f"{s.name}-{s.plant.kind}-{digest}"


def prepare(s: Scenario, *, cache: bool = True) -> Prepared:
    """Build and check everything; raises JetracerError before any output exists.
    cache False: the design is solved, not read from or stored in sim.run.design_cache."""
    vehicle = s.vehicle
    reference, samples = build.reference(s)
    feas = build.feasibility(s, samples)
    u1 = build.first_input(s, samples)
    # the plant before the law: a plant that cannot be made (a camera that cannot render)
    # is refused before the design is solved and stored in the user's design cache
    plant = build.plant(s)
    law, design = build.law(s, samples, u1, cache=cache)
    outcome = design.pop("cache", None)  # how the design was obtained is no result of the run
    return Prepared(
        scenario=s,
        reference=reference,
        samples=samples,
        first_input=u1,
        vehicle=vehicle,
        plant=plant,
        law=law,
        design=design,
        feasibility=feas,
        run_id=run_id_of(s),
        learner=build.learner(s) if s.protocol.kind != "in_loop" else None,
        design_cache=outcome,
    )


def setup(prep: Prepared) -> dict[str, Any]:
    """Which law, learning model and start a run used (summary, recording, first line)."""
    s = prep.scenario
    return {
        "law": s.ilc.law,
        "gains": s.ilc.gains if s.ilc.law == "dlrp" else None,
        "model": s.ilc.model,
        "start": s.plant.start,
        "run_up": s.reference.run_up,
        "metrics": metrics_poses(s),
        "camera_law": camera_law(prep),
    }


def camera_law(prep: Prepared) -> dict[str, Any] | None:
    """What the dlrp law derived from the camera (ilc/options.py eqs. C, G), or None."""
    camera = getattr(prep.law, "camera", None)
    if camera is None:
        return None
    return {
        "q_filter_cutoff_hz": prep.law.options.q_filter_cutoff_hz,
        "q_filter_order": prep.law.options.q_filter_order,
        "gain": "K2 rows scaled by max(0, 1 - R / Sigma) per channel (eq. G)",
        "noise_variance": camera.channel_noise().tolist(),
    }


def metrics_poses(s: Scenario) -> dict[str, str]:
    """Which pose each family of metrics is computed on, and the one the status is judged
    on (sim.run.experiment): through a camera both the measured and the true pose."""
    if not s.measurement.enabled:
        return {
            "measured": "rms_error, max_error, rms_position_error, final_error: the exact "
            "pose the plant reports",
            "status": "rms_error",
        }
    return {
        "measured": "rms_error, max_error, rms_position_error, final_error: the camera's "
        "log, time-aligned to the frames' capture, lost frames interpolated (what the law "
        "learns from)",
        "true": "rms_error_true, max_error_true, rms_position_error_true, final_error_true: "
        "the pose the simulated car reached",
        "status": "rms_error_true",
    }


def describe(prep: Prepared) -> str:
    """The run's first line: plant, law, model and start, so no run is mistaken for another."""
    u = setup(prep)
    law = f"{u['law']} ({u['gains']} gains)" if u["gains"] else u["law"]
    run_up = f", run-up {u['run_up']:g} s" if u["run_up"] else ""
    return (
        f"{prep.scenario.name} on the {prep.scenario.plant.kind} plant: law {law}, "
        f"model {u['model']}, start {u['start']}{run_up}, {prep.scenario.ilc.trials} trials"
    )


def versions() -> dict[str, str]:
    """Python and package versions."""
    return dict(_versions())


@functools.cache
def _versions() -> dict[str, str]:
    # Read once per process: package metadata parsing costs milliseconds per package.
    out = {"python": platform.python_version()}
    for pkg in ("jetracer-ilc", "numpy", "scipy", "cvxpy", "mujoco", "rerun-sdk"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def run_header(prep: Prepared) -> dict:
    """The part of summary.json that does not change during a run (sim.run.rundir.summarize)."""
    s = prep.scenario
    schedule = prep.law.schedule
    return {
        "protocol": s.protocol.kind,
        "scenario": s.name,
        "run_id": prep.run_id,
        "plant": s.plant.kind,
        "setup": setup(prep),
        "config": s.to_dict(),
        "feasibility": prep.feasibility.to_dict(),
        "gains": {
            "source": prep.design.get("source"),
            "K1": schedule.K1 if schedule is not None else None,
            "K2": schedule.K2 if schedule is not None else None,
        },
        "certificate": prep.design,
        "versions": versions(),
    }


def execute(
    prep: Prepared,
    out: Path,
    *,
    recording: bool = True,
    figures: bool = True,
    connect: str | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    extra: dict[str, Any] | None = None,
    force: bool = False,
) -> dict:
    """Run the trials, writing the run directory as they finish; returns the summary.

    Protocol in_loop: every trial on the plant. replay: the kinematic learner learns and
    every learned schedule is played open loop on the plant; the reported trials are those
    replays. both: in_loop first (recorded), then the replay experiment, whose per-trial
    metrics go to summary["replay"] and its trials to replay_trials.npz. `extra` entries go
    into summary.json as they are. An earlier run in `out` is replaced only with `force`
    (sim.run.rundir.check_out_dir).
    """
    s = prep.scenario
    writer = RunWriter(
        out,
        run_header(prep),
        scenario_file(s),
        prep.samples.time,
        prep.samples.state,
        s.ilc.trials,
        force=force,
    )
    workers = None
    if figures and "matplotlib" not in sys.modules:
        # the figures drawn by processes that import matplotlib while the trials run (a
        # process that has it loaded already draws them itself); sim/run/figure_workers.py
        from sim.run.figure_workers import FigureWorkers

        workers = FigureWorkers()
    try:
        return _execute(
            prep, writer, recording, figures, connect, progress, dict(extra or {}), workers
        )
    finally:
        writer.close()
        if workers is not None:
            workers.close()


@contextmanager
def interrupts_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM held while the body runs and handed to their handlers right after
    it (the first one that came), so an interrupt never splits what the body does. Only in
    the main thread, where Python runs signal handlers; elsewhere the body runs as is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, lambda signum, _frame: came.append(signum)) for sig in sigs}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if came:
            handler = previous[came[0]]
            if callable(handler):
                handler(came[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(came[0])


def _execute(prep, writer, recording, figures, connect, progress, extra, workers=None) -> dict:
    s, out = prep.scenario, writer.out
    recorder = None
    trials: list[TrialData] = []
    t_start = _time.perf_counter()

    def on_trial(k: int, trial: TrialData, m: dict) -> None:
        if figures:  # the figures draw every trial; otherwise memory stays at one trial
            trials.append(trial)
        # the store first: a kill between the two leaves a trial the recording lacks,
        # never one in the recording that summary.json and the store lack; Ctrl-C and
        # SIGTERM wait until both have it
        with interrupts_deferred():
            writer.append(k, trial, m)
            if recorder is not None:
                recorder.log_trial(k, trial, m)
        if progress is not None:
            progress(k, s.ilc.trials, m)

    try:
        if recording:
            recorder = build.recorder(
                s,
                out / "recording.rrd",
                prep.run_id,
                prep.samples,
                prep.plant,
                {
                    "scenario": s.to_dict(),
                    "setup": setup(prep),
                    "gains": prep.design,
                    "versions": versions(),
                },
                connect,
                law=prep.law,
            )
        # a diverging run overflows on its way to a non-finite trial, which is reported
        # as failed in summary.json: numpy's warnings on the way are noise
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            result = run_prepared(prep, on_trial, keep_trials=False)
        status, reason = result.status, result.reason
        if s.protocol.kind == "both":
            store = writer.replay_store()
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                rep = run_prepared(prep, store.append, replay=True, keep_trials=False)
            extra["replay"] = {
                "status": rep.status,
                "status_reason": rep.reason,
                "trials": list(rep.metrics),
            }
    except JetracerError as exc:
        # the law could not go on from a stored trial (a lag fit it cannot make): the run
        # ends there, failed and saying why, with every finished trial kept; an error
        # before the first trial is the scenario's and leaves as it came
        if not writer.metrics:
            raise
        status = "failed"
        reason = f"stopped after trial {len(writer.metrics)}: {exc}"
    except KeyboardInterrupt:  # SIGINT, and SIGTERM through scenarios.cli's handler
        reason = f"interrupted after {len(writer.metrics)} trials"
        _finish(
            prep, writer, trials, "interrupted", reason, t_start, recorder, figures, extra, workers
        )
        raise
    except OSError as exc:  # disk full, folder removed: keep what can still be kept
        reason = f"stopped after {len(writer.metrics)} trials: {exc.strerror or exc}"
        try:
            _finish(prep, writer, trials, "failed", reason, t_start, recorder, False, extra)
        except OSError:
            pass
        raise
    return _finish(prep, writer, trials, status, reason, t_start, recorder, figures, extra, workers)


def run_prepared(
    prep: Prepared, on_trial=None, replay: bool | None = None, keep_trials: bool = True
):
    """The trial loop of a prepared scenario, writing nothing: on the plant, or learned on
    the kinematic learner and replayed open loop on the plant (the paper's Sec. 6 protocol;
    default: as protocol.kind says). Returns the ExperimentResult."""
    if replay is None:
        replay = prep.scenario.protocol.kind == "replay"
    s = prep.scenario
    plant, report = prep.plant, None
    if replay:
        from sim.run.schedule import Schedule
        from sim.run.schedule import replay as play

        L = prep.vehicle.wheelbase
        plant = prep.learner

        def report(k: int, learned: TrialData) -> TrialData:
            u = learned.extras["applied_input"]
            sched = Schedule(learned.time, u[:, 0], steering_from_omega(u[:, 0], u[:, 1], L))
            return play(prep.plant, sched, prep.samples.time, prep.samples.state, L, trial=k)

    return run_experiment(
        plant,
        prep.law,
        prep.samples.time,
        prep.samples.state,
        prep.first_input,
        s.ilc.trials,
        tolerance=s.ilc.tolerance,
        on_trial=on_trial,
        report=report,
        keep_trials=keep_trials,
        start=None if replay else start_motion(prep),
        path_from=s.reference.run_up,
    )


def start_motion(prep: Prepared) -> StartMotion | None:
    """plant.start: None (rest) or the reference's own motion at t = 0 (rolling)."""
    if prep.scenario.plant.start != "rolling":
        return None
    smp = prep.samples
    v, w = float(smp.speed[0]), float(smp.omega[0])
    delta = float(steering_from_omega(v, w, prep.vehicle.wheelbase))
    return StartMotion(v=v, omega=w, delta=delta)


def _finish(
    prep, writer, trials, status, reason, t_start, recorder, figures, extra, figure_workers=None
):
    if recorder is not None:
        # a writer process finishes the file while the figures and the summary are made;
        # the run waits for it last (a failed writer is reported after summary.json)
        recorder.close(wait=False)
    # the summary on disk first (a sweep or a user reads the results), then the figures
    summary = writer.finish(status, reason, _time.perf_counter() - t_start, extra)
    if figures and trials:
        if figure_workers is not None:
            render = figure_workers.render
        else:
            from sim.figures import render_figures as render
        render(
            writer.out / "figures",
            prep.samples,
            trials,
            writer.metrics,
            1 if prep.law.schedule is None else prep.law.schedule.n_sectors,
            vehicle=prep.vehicle,
            wheels=_wheels(prep.scenario, prep.plant),
        )
    if recorder is not None:
        recorder.wait()
    return summary


def _wheels(s: Scenario, plant: Plant) -> tuple[float, float, float] | None:
    """The wheels the inputs figure draws the limits of (sim.robots.Robot.wheels), None
    for a robot steered by a bicycle angle."""
    entry = robot(s.plant.kind)
    return entry.wheel_geometry(plant.world().model_path) if entry.wheels else None


def progress_printer(stream=sys.stderr) -> Callable[[int, int, dict], None]:
    """One line per trial: its errors, then its wall time, from the previous line to this
    one (the trial on the plant, the learning update, recording and writing; for trial 1
    from this call, so the run's set-up is in it), and in brackets the part the plant took
    (the trial's `wall_time` metric)."""
    last = [_time.perf_counter()]

    def show(k: int, n: int, m: dict) -> None:
        now = _time.perf_counter()
        wall, last[0] = now - last[0], now
        line = (
            f"trial {k:3d}/{n}  rms_error {m['rms_error']:.3e}  "
            f"rms_position {m['rms_position_error']:.3e} m  "
        )
        if "rms_position_error_true" in m:  # through a camera: the true pose beside it
            line += f"(true {m['rms_position_error_true']:.3e} m)  "
        line += f"{wall:.2f} s (plant {m['wall_time']:.2f} s)"
        if m.get("failed"):
            line += f"  FAILED: {m['failed']}"
        stream.write(line + "\n")
        stream.flush()

    return show
