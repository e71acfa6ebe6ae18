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
from ilc.fields import bound_of
from ilc.trial import TrialData
from ilc.update import FeedforwardController
from sim.robots import BICYCLE_COLUMNS, WHEEL_COLUMNS, robot
from sim.robots.params import PlantParams
from sim.robots.plant import Plant
from sim.robots.vehicle import ackermann_angles, omega_from_steering, steering_from_omega
from sim.run.experiment import run_trial

# the bicycle-steered robots' CSV (sim.robots.Robot.export of the kinematic and MuJoCo cars)
COLUMNS = BICYCLE_COLUMNS
#: slack on the vehicle limits in the export gate (the plant clips exactly at them; the
#: (v, omega) -> delta round trip moves a clipped angle by ~1e-15 rad)
LIMIT_SLACK = 1e-9


@dataclass(frozen=True)
class Schedule:
    """An open-loop input schedule: time (S,) s, speed v (S,) m/s, bicycle angle delta (S,)
    rad, held from each sample to the next (the robot's loop)."""

    time: np.ndarray
    v: np.ndarray
    delta: np.ndarray

    def resample(self, period: float) -> Schedule:
        """Sample-and-hold at a new period (s): value at t is the sample at or before t."""
        b = bound_of(PlantParams, "control_period")
        if not b.lo <= period <= b.hi:
            raise JetracerError(
                f"--period must lie in [{b.lo:g}, {b.hi:g}] s (the robot loop: 0.06), got {period}"
            )
        t = np.arange(0.0, self.time[-1] + 1e-9, period)
        idx = np.clip(np.searchsorted(self.time, t + 1e-9, side="right") - 1, 0, len(self.time) - 1)
        return Schedule(t, self.v[idx], self.delta[idx])

    def inputs(self, wheelbase: float) -> np.ndarray:
        """(S, 2) [v, omega] with omega = v tan(delta) / L (eq. 24)."""
        return np.column_stack([self.v, omega_from_steering(self.v, self.delta, wheelbase)])


@dataclass(frozen=True)
class WheelSchedule:
    """A differential-drive robot's open-loop schedule (sim/robots/diffdrive): time (S,) s,
    the learner's input v (S,) m/s, omega (S,) rad/s, held from each sample to the next, and
    the robot's wheels (track m, wheel radius m, wheel-speed limit rad/s: its model file's,
    sim.robots.diffdrive.limits.geometry), which give the CSV's wheel-speed columns."""

    time: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    wheels: tuple[float, float, float]

    def inputs(self, wheelbase: float | None = None) -> np.ndarray:
        """(S, 2) [v, omega] (`wheelbase` is the car's and does not apply)."""
        del wheelbase
        return np.column_stack([self.v, self.omega])

    def wheel_speeds(self) -> np.ndarray:
        """(S, 2) [w_left, w_right] rad/s the robot drives: the input map's, both scaled into
        the motors' range where one exceeds it (sim.robots.diffdrive.limits.wheel_rows)."""
        from sim.robots.diffdrive.limits import wheel_rows

        rows = wheel_rows(np.nan_to_num(self.inputs()), *self.wheels)
        return rows[:, 3:5]

    def peak_wheel_speed(self) -> np.ndarray:
        """(S,) the larger |wheel speed| of each row before the limit, rad/s."""
        track, radius, _ = self.wheels
        half = 0.5 * track * self.omega
        return np.maximum(np.abs(self.v - half), np.abs(self.v + half)) / radius


def wheel_schedule(
    time: np.ndarray, u: np.ndarray, wheels: tuple[float, float, float]
) -> WheelSchedule:
    """The schedule the robot of `wheels` drives for the input u (S, 2) [v, omega]: its
    input map (sim.robots.diffdrive.limits.wheel_rows: both wheels scaled into range)."""
    from sim.robots.diffdrive.limits import wheel_rows

    rows = wheel_rows(np.asarray(u, float)[:, :2], *wheels)
    return WheelSchedule(np.asarray(time, float), rows[:, 0], rows[:, 1], tuple(wheels))


def write_wheel_schedule(out: Path, sched: WheelSchedule, comment: str | None = None) -> Path:
    """Write `sched` as the robot's CSV (WHEEL_COLUMNS, every value to 17 digits: it reads
    back bit for bit), atomically; a `comment` goes first, as a line `# <comment>`."""
    from sim.run.rundir import atomic_write

    wheel = sched.wheel_speeds()

    def write(fh) -> None:
        if comment:
            fh.write(f"# {comment}\n")
        w = csv.writer(fh)
        w.writerow(WHEEL_COLUMNS)
        for row in zip(sched.time, sched.v, sched.omega, wheel[:, 0], wheel[:, 1], strict=True):
            w.writerow([f"{x:.17g}" for x in row])

    atomic_write(Path(out), write, mode="w")
    return Path(out)


def schedule_of_run(run_dir: Path, trial: int | None = None) -> tuple[Schedule, dict, int]:
    """The input the car received in a run's trial (default: the last): the applied input
    (after limits, including the current-trial feedback), as (v, delta); with the summary
    and the trial number."""
    from sim.run.rundir import load_summary, load_trials

    run_dir = Path(run_dir)
    summary = load_summary(run_dir)
    z = load_trials(run_dir)
    n = z["state"].shape[0]
    k = n if trial is None else trial
    if not 1 <= k <= n:
        raise JetracerError(f"{run_dir} has trials 1..{n}, not {k}")
    u = z["extra_applied_input"][k - 1] if "extra_applied_input" in z else z["input"][k - 1]
    time = z["time"]
    veh = summary["config"].get("vehicle", {})
    for key in ("wheelbase", "track", "wheel_radius", "speed_max", "steering_limit_deg"):
        if not isinstance(veh.get(key), int | float) or not veh[key] > 0:
            raise JetracerError(f"{run_dir}/summary.json: config.vehicle.{key} is not a number > 0")
    L = veh["wheelbase"]
    with np.errstate(all="ignore"):
        delta = np.asarray(steering_from_omega(u[:, 0], u[:, 1], L))
    return Schedule(time, u[:, 0], delta), summary, k


def unsafe_reasons(sched: Schedule, summary: dict, k: int) -> list[str]:
    """Why trial k's schedule must not go to the car: the trial did not finish, a value is
    not finite, or the speed or steering leaves the vehicle's limits (config.vehicle)."""
    veh = summary["config"]["vehicle"]
    out = []
    metrics = next((m for m in summary["trials"] if m.get("trial") == k), None)
    if metrics is not None and metrics.get("failed"):
        out.append(f"trial {k} failed ({metrics['failed']})")
    if not (np.all(np.isfinite(sched.v)) and np.all(np.isfinite(sched.delta))):
        out.append(f"trial {k} has non-finite inputs")
        return out
    v_max, d_max = veh["speed_max"], np.deg2rad(veh["steering_limit_deg"])
    if sched.v.max() > v_max + LIMIT_SLACK or sched.v.min() < -LIMIT_SLACK:
        out.append(
            f"speed reaches {sched.v.min():.4g}..{sched.v.max():.4g} m/s, outside "
            f"[0, {v_max:g}] (vehicle.speed_max)"
        )
    if np.abs(sched.delta).max() > d_max + LIMIT_SLACK:
        out.append(
            f"steering reaches {np.rad2deg(np.abs(sched.delta).max()):.4g} deg, beyond "
            f"{veh['steering_limit_deg']:g} deg (vehicle.steering_limit_deg)"
        )
    return out


def export_schedule(
    run_dir: Path,
    out: Path,
    period: float,
    trial: int | None = None,
    allow_unsafe: bool = False,
) -> Path:
    """Write the schedule as CSV (t, v, delta, delta_left, delta_right, wheel_speed) at
    `period` s; wheel angles by Ackermann (eq. 21), rear wheel speed v / r in rad/s.

    The safety gate: only a trial that finished with every value finite and within the
    vehicle's speed and steering limits is written; otherwise a JetracerError says why.
    allow_unsafe writes it anyway, with a first line `# UNSAFE (--allow-unsafe): <why>`
    before the column header."""
    out = Path(out)
    if out.is_dir():
        raise JetracerError(f"--out {out} is a directory; give a CSV file path")
    if not out.parent.is_dir():
        raise JetracerError(f"--out {out}: folder {out.parent} does not exist")
    kind = _run_kind(run_dir)
    if robot(kind).export == WHEEL_COLUMNS:  # a wheel-driven robot: its own CSV
        return _export_wheels(run_dir, out, period, trial, allow_unsafe)
    sched, summary, k = schedule_of_run(run_dir, trial)
    sched = sched.resample(period)
    problems = unsafe_reasons(sched, summary, k)
    if problems and not allow_unsafe:
        raise JetracerError(
            f"not exported, unsafe for the car: {'; '.join(problems)}. Export an earlier "
            "trial (--trial K), or --allow-unsafe to write it with an UNSAFE header line"
        )
    if problems and not np.all(np.isfinite(sched.v) & np.isfinite(sched.delta)):
        raise JetracerError(f"not exported: {'; '.join(problems)} (not even with --allow-unsafe)")
    veh = summary["config"]["vehicle"]
    comment = f"UNSAFE (--allow-unsafe): {'; '.join(problems)}" if problems else None
    return write_schedule(
        out, sched, veh["wheelbase"], veh["track"], veh["wheel_radius"], comment=comment
    )


def _run_kind(run_dir: Path) -> str:
    """plant.kind of the run in run_dir (its summary.json)."""
    from sim.run.rundir import load_summary

    kind = load_summary(Path(run_dir)).get("config", {}).get("plant", {}).get("kind")
    if not isinstance(kind, str):
        raise JetracerError(f"{run_dir}/summary.json: config.plant.kind is not a plant kind")
    return kind


def _export_wheels(
    run_dir: Path, out: Path, period: float, trial: int | None, allow_unsafe: bool
) -> Path:
    """export_schedule for a robot driven by its two wheel speeds (sim/robots/diffdrive): the
    trial's applied (v, omega) at `period` (sample and hold), with the wheel-speed commands
    of its input map (sim.robots.diffdrive.limits, the run's model file), as WHEEL_COLUMNS.
    The gate: the trial finished, every value finite, no wheel beyond the motors' range."""
    from sim.robots.diffdrive.limits import geometry
    from sim.run.rundir import load_summary, load_trials

    run_dir = Path(run_dir)
    summary, z = load_summary(run_dir), load_trials(run_dir)
    n = z["state"].shape[0]
    k = n if trial is None else trial
    if not 1 <= k <= n:
        raise JetracerError(f"{run_dir} has trials 1..{n}, not {k}")
    u = z["extra_applied_input"][k - 1] if "extra_applied_input" in z else z["input"][k - 1]
    time = np.asarray(z["time"], float)
    b = bound_of(PlantParams, "control_period")
    if not b.lo <= period <= b.hi:
        raise JetracerError(
            f"--period must lie in [{b.lo:g}, {b.hi:g}] s (the robot loop: 0.06), got {period}"
        )
    t = np.arange(0.0, time[-1] + 1e-9, period)
    idx = np.clip(np.searchsorted(time, t + 1e-9, side="right") - 1, 0, len(time) - 1)
    u = np.asarray(u, float)[idx]
    model = summary["config"]["plant"].get("model")
    track, radius, w_max = geometry(None if model is None else Path(model))
    sched = WheelSchedule(t, u[:, 0], u[:, 1], (track, radius, w_max))
    problems = []
    metrics = next((m for m in summary["trials"] if m.get("trial") == k), None)
    if metrics is not None and metrics.get("failed"):
        problems.append(f"trial {k} failed ({metrics['failed']})")
    finite = bool(np.all(np.isfinite(u)))
    if not finite:
        problems.append(f"trial {k} has non-finite inputs")
    else:
        # the applied input is the plant's, within the range up to rounding (LIMIT_SLACK)
        peak = sched.peak_wheel_speed()
        if peak.max() > w_max * (1 + LIMIT_SLACK):
            problems.append(
                f"wheel speeds reach {peak.max():.4g} rad/s, beyond the motors' {w_max:g} rad/s"
            )
    if problems and not (allow_unsafe and finite):
        raise JetracerError(
            f"not exported, unsafe for the robot: {'; '.join(problems)}. Export an earlier "
            "trial (--trial K)"
            + (", or --allow-unsafe to write it with an UNSAFE header line" if finite else "")
        )
    # the wheel columns of the input as the robot receives it (no wheel beyond w_max)
    comment = f"UNSAFE (--allow-unsafe): {'; '.join(problems)}" if problems else None
    return write_wheel_schedule(out, sched, comment)


def write_schedule(
    out: Path,
    sched: Schedule,
    wheelbase: float,
    track: float,
    wheel_radius: float,
    comment: str | None = None,
) -> Path:
    """Write `sched` as the robot's CSV (COLUMNS; every value to 17 digits, so it reads
    back bit for bit), atomically: wheel angles by Ackermann (eq. 21) for wheelbase and
    track (m), rear wheel speed v / wheel_radius in rad/s. A `comment` goes first, as a
    line `# <comment>` before the column header."""
    from sim.run.rundir import atomic_write

    left, right = ackermann_angles(sched.delta, wheelbase, track)
    wheel = sched.v / wheel_radius

    def write(fh) -> None:
        if comment:
            fh.write(f"# {comment}\n")
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for row in zip(sched.time, sched.v, sched.delta, left, right, wheel, strict=True):
            w.writerow([f"{x:.17g}" for x in row])

    atomic_write(Path(out), write, mode="w")
    return Path(out)


def load_schedule(
    path: Path, wheels: tuple[float, float, float] | None = None
) -> Schedule | WheelSchedule:
    """Read a CSV written by export_schedule (extra columns are ignored): the car's (t, v,
    delta), or with `wheels` (a differential-drive robot's, sim.robots.Robot.wheel_geometry)
    its WheelSchedule from the columns t, v, omega."""
    path = Path(path)
    if wheels is not None:
        needs = (
            f"{path} needs numeric columns t, v, omega (the differential-drive robot's "
            f"schedule: {', '.join(WHEEL_COLUMNS)}, as export writes it)"
        )
        t, v, w = _columns(path, ("t", "v", "omega"), needs)
        return WheelSchedule(t, v, w, tuple(wheels))
    t, v, d = _columns(path, ("t", "v", "delta"), f"{path} needs numeric columns t, v, delta")
    return Schedule(t, v, d)


def _columns(path: Path, names: tuple[str, ...], needs: str) -> list[np.ndarray]:
    """The columns `names` of a schedule CSV (comment lines skipped), each finite, the
    first (t) increasing over at least two rows; `needs` is the line for a missing or
    non-numeric column."""
    if not path.is_file():
        raise JetracerError(f"schedule file {path} not found")
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    except UnicodeDecodeError:
        raise JetracerError(f"{path} is not a UTF-8 text file") from None
    try:
        cols = [np.array([float(r[c]) for r in rows]) for c in names]
    except (KeyError, TypeError, ValueError):
        raise JetracerError(needs) from None
    if not all(np.all(np.isfinite(c)) for c in cols):
        raise JetracerError(f"{path}: {', '.join(names)} must be finite numbers")
    if len(cols[0]) < 2 or np.any(np.diff(cols[0]) <= 0):
        raise JetracerError(f"{path}: need at least two rows with increasing t")
    return cols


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
