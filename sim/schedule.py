"""Learned input schedules: export a run's last trial for the car, and play one open loop.

The paper's protocol (Sec. 6): learn offline, upload the learned (v, delta) schedule and
play it open loop on the robot every 60 ms. `export_schedule` writes that schedule as CSV;
`replay` plays a schedule on any plant (the MuJoCo JetRacer stands in for the robot).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ilc.errors import JetracerError
from ilc.trial import TrialData
from ilc.update import FeedforwardController
from sim.experiment import run_trial
from sim.plant import Plant
from sim.vehicle import ackermann_angles, omega_from_steering, steering_from_omega

COLUMNS = ("t", "v", "delta", "delta_left", "delta_right", "wheel_speed")


@dataclass(frozen=True)
class Schedule:
    """An open-loop input schedule: time (S,) s, speed v (S,) m/s, bicycle angle delta (S,)
    rad, held from each sample to the next (the robot's loop)."""

    time: np.ndarray
    v: np.ndarray
    delta: np.ndarray

    def resample(self, period: float) -> Schedule:
        """Sample-and-hold at a new period (s): value at t is the sample at or before t."""
        if not period > 0:
            raise JetracerError(f"--period must be > 0 s, got {period}")
        t = np.arange(0.0, self.time[-1] + 1e-9, period)
        idx = np.clip(np.searchsorted(self.time, t + 1e-9, side="right") - 1, 0, len(self.time) - 1)
        return Schedule(t, self.v[idx], self.delta[idx])

    def inputs(self, wheelbase: float) -> np.ndarray:
        """(S, 2) [v, omega] with omega = v tan(delta) / L (eq. 24)."""
        return np.column_stack([self.v, omega_from_steering(self.v, self.delta, wheelbase)])


def schedule_of_run(run_dir: Path, trial: int | None = None) -> tuple[Schedule, dict]:
    """The input the car received in a run's trial (default: the last): the applied input
    (after limits, including the current-trial feedback), as (v, delta)."""
    from sim.rundir import load_summary, load_trials

    run_dir = Path(run_dir)
    summary = load_summary(run_dir)
    z = load_trials(run_dir)
    n = z["state"].shape[0]
    k = n if trial is None else trial
    if not 1 <= k <= n:
        raise JetracerError(f"{run_dir} has trials 1..{n}, not {k}")
    u = z["extra_applied_input"][k - 1] if "extra_applied_input" in z else z["input"][k - 1]
    time = z["time"]
    if not np.all(np.isfinite(u)):
        raise JetracerError(f"trial {k} of {run_dir} did not finish; export an earlier trial")
    L = summary["config"]["vehicle"]["wheelbase"]
    return Schedule(time, u[:, 0], np.asarray(steering_from_omega(u[:, 0], u[:, 1], L))), summary


def export_schedule(run_dir: Path, out: Path, period: float, trial: int | None = None) -> Path:
    """Write the schedule as CSV (t, v, delta, delta_left, delta_right, wheel_speed) at
    `period` s; wheel angles by Ackermann (eq. 21), rear wheel speed v / r in rad/s."""
    sched, summary = schedule_of_run(run_dir, trial)
    veh = summary["config"]["vehicle"]
    return write_schedule(out, sched.resample(period), veh["wheelbase"], veh["track"],
                          veh["wheel_radius"])  # fmt: skip


def write_schedule(
    out: Path, sched: Schedule, wheelbase: float, track: float, wheel_radius: float
) -> Path:
    """Write `sched` as the robot's CSV (COLUMNS; every value to 17 digits, so it reads
    back bit for bit), atomically: wheel angles by Ackermann (eq. 21) for wheelbase and
    track (m), rear wheel speed v / wheel_radius in rad/s."""
    left, right = ackermann_angles(sched.delta, wheelbase, track)
    wheel = sched.v / wheel_radius
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for row in zip(sched.time, sched.v, sched.delta, left, right, wheel, strict=True):
            w.writerow([f"{x:.17g}" for x in row])
    tmp.replace(out)
    return out


def load_schedule(path: Path) -> Schedule:
    """Read a CSV written by export_schedule (extra columns are ignored)."""
    path = Path(path)
    if not path.is_file():
        raise JetracerError(f"schedule file {path} not found")
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    try:
        t = np.array([float(r["t"]) for r in rows])
        v = np.array([float(r["v"]) for r in rows])
        d = np.array([float(r["delta"]) for r in rows])
    except (KeyError, TypeError, ValueError):
        raise JetracerError(f"{path} needs numeric columns t, v, delta") from None
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v)) and np.all(np.isfinite(d))):
        raise JetracerError(f"{path}: t, v, delta must be finite numbers")
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise JetracerError(f"{path}: need at least two rows with increasing t")
    return Schedule(t, v, d)


def replay(
    plant: Plant,
    schedule: Schedule,
    time: np.ndarray,
    reference: np.ndarray,
    wheelbase: float,
    trial: int = 1,
) -> TrialData:
    """Play a schedule open loop on `plant` over the grid `time` (held between samples) and
    return the trial, its error against `reference`."""
    idx = np.searchsorted(schedule.time, time + 1e-9, side="right") - 1
    idx = np.clip(idx, 0, len(schedule.time) - 1)
    u = schedule.inputs(wheelbase)[idx]
    return run_trial(plant, FeedforwardController(time, u), time, reference, trial=trial)
