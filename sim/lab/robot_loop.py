"""The real robot in the learning loop through files (`jetracer-ilc learn`).

The paper's authors play a learned (v, delta) schedule open loop on the JetRacer and
measure the car with an overhead camera. The loop, one trial per turn:

    learn SCENARIO --out s1.csv                      trial 1's schedule (the law's first)
    (the robot plays s1.csv, the camera logs log1.csv: t, x, y, theta)
    learn SCENARIO --trial log1.csv --out s2.csv     one update of the scenario's law
    (the robot plays s2.csv, ...)

A schedule played open loop cannot carry feedback on the running trial (the DLRP law's
K1 (x_{k+1} - x_k) term of eq. 28). The schedule of trial k+1 is therefore the law's
controller evaluated along the logged path of trial k: for the DLRP law its feedforward
u_k + K2_s edot_k, with the sector s in force along that path. `FeedforwardPart` is the
same law run in the simulated loop, so a simulated run of it gives the trials the file loop
gives (tests/test_robot_loop.py drives the loop through files with the MuJoCo car standing
in for the robot).

What the law keeps between trials goes into one versioned, hashed state file
(`LoopState`, .npz): the scenario's fingerprint, the trial number, the learned input u_k
before the limits (the schedule sent to the robot is clipped to the car's limits; the law
goes on from the unclipped u_k, as in the simulated loop) and the law's own memory
(`LearningLaw.memory`: an identified model and its data, the best trial, the step), which
each turn gives back to the freshly built law. The state also holds the SHA-256 of the
schedule it wrote and of every log it learned from, so a wrong schedule or a log fed twice
is an error, not a silently wrong update. Schedule and state are written atomically, the
state last (`commit`): a turn killed at any point is lost whole or kept whole.

The log: a CSV with a header naming at least t, x, y, theta (s, m, m, rad; other columns
ignored), t = 0 when the schedule starts, at the camera's own rate, frames may be missing.
It is resampled to the control grid by linear interpolation, theta unwrapped first and
put on the 2 pi branch of the reference's start heading; gaps longer than `max_gap` are
refused (interpolating across them would invent the path).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ilc.errors import JetracerError
from ilc.memory import digest
from ilc.trial import TrialData, tracking_error, trial_metrics
from ilc.update import FeedforwardController, GainSchedule, LearningLaw, OpenLoop
from sim.robots import robot
from sim.robots.vehicle import VehicleParams, steering_from_omega
from sim.run.rundir import TMP_SUFFIX
from sim.run.schedule import (
    Schedule,
    WheelSchedule,
    load_schedule,
    wheel_schedule,
    write_schedule,
    write_wheel_schedule,
)
from sim.scenario.config import Scenario

LOG_COLUMNS = ("t", "x", "y", "theta")
STATE_VERSION = 2  # 2: the law's memory and a content hash (1 kept u_k only)
# Default longest gap between logged frames (s): 5 periods of the robot's 60 ms loop. A
# documented choice, not derived: over 0.3 s at the ellipse_robot's peak 0.45 m/s the car
# moves 13 cm, where a straight line between frames is still close to the arc (radius >=
# 0.5 m: sagitta 0.13^2 / (8 * 0.5) = 4 mm).
MAX_GAP = 0.3

CAR = robot("mujoco")  # the file loop plays the MuJoCo car's (v, delta) schedule
# or a differential-drive robot's wheel-speed schedule (sim.robots.Robot.wheels): `wheels`
# below is its (track, wheel radius, wheel-speed limit), None for the car
Wheels = tuple[float, float, float] | None


def wheels_of(s: Scenario) -> Wheels:
    """The wheels of the scenario's robot when it is driven by two wheel speeds, else None."""
    return robot(s.plant.kind).wheel_geometry(s.plant.model)


def first_open_loop_input(
    law: LearningLaw, time: np.ndarray, first_input: np.ndarray, reference: np.ndarray
) -> np.ndarray:
    """Trial 1's input (S, 2) as a schedule: the law's own first controller (for
    noilc_box the model's reference commands, for the others u_1), open loop; a first
    controller that reads the state is evaluated along the reference."""
    controller = law.first_controller(time, first_input, reference)
    if isinstance(controller, OpenLoop):
        return np.asarray(controller.open_loop_inputs(time), float)
    return np.array([controller(float(t), x) for t, x in zip(time, reference, strict=True)])


def open_loop_input(law: LearningLaw, prev: TrialData, reference: np.ndarray) -> np.ndarray:
    """The next trial's input (S, 2) as a schedule: the law's controller for trial k+1
    evaluated at every sample along trial k's path (the feedback on the running trial
    vanishes there; what remains is the law's feedforward)."""
    controller = law.controller(prev, reference)
    return np.array(
        [controller(float(t), x) for t, x in zip(prev.time, prev.state, strict=True)], float
    )


@dataclass(frozen=True)
class FeedforwardPart:
    """A learning law with only its feedforward part: every trial plays, open loop, the
    input `open_loop_input` gives. Run in the simulated loop, it is what `learn` does with
    the robot (module docstring).

    vehicle: None (the plant is given u_{k+1} itself and applies its limits) or the car,
    whose limits and (v, delta) schedule the input then goes through before the plant gets
    it (`schedule_input`): the plant plays the bits the robot reads from the schedule file.
    Either way the law learns from u_k before the limits, as `learn` does. wheels: a
    differential-drive robot's (`wheels_of`), whose wheel-speed schedule it then plays."""

    law: LearningLaw
    vehicle: VehicleParams | None = None
    wheels: Wheels = None
    _u: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def name(self) -> str:
        return f"{self.law.name} (feedforward part)"

    def _play(self, time: np.ndarray, u: np.ndarray) -> FeedforwardController:
        self._u["u"] = u
        played = u if self.vehicle is None else schedule_input(time, u, self.vehicle, self.wheels)
        return FeedforwardController(time, played)

    @property
    def learned_input(self) -> np.ndarray | None:
        """u_k (S, 2) of the trial last started, before the limits (None before trial 1)."""
        return self._u.get("u")

    def controller(self, prev: TrialData, reference: np.ndarray) -> FeedforwardController:
        u_k = self._u.get("u", prev.input)
        prev = dataclasses.replace(prev, input=u_k)
        return self._play(prev.time, open_loop_input(self.law, prev, reference))

    @property
    def schedule(self) -> GainSchedule | None:
        return self.law.schedule

    def first_controller(
        self, time: np.ndarray, first_input: np.ndarray, reference: np.ndarray
    ) -> FeedforwardController:
        return self._play(time, first_open_loop_input(self.law, time, first_input, reference))

    def active_sector(self, state: np.ndarray, reference: np.ndarray) -> np.ndarray | None:
        return self.law.active_sector(state, reference)

    def memory(self) -> dict[str, np.ndarray]:
        return self.law.memory()

    def restore(self, memory: dict[str, np.ndarray]) -> None:
        self.law.restore(memory)

    @property
    def settled(self) -> str | None:
        return self.law.settled


def schedule_input(
    time: np.ndarray, u: np.ndarray, vehicle: VehicleParams, wheels: Wheels = None
) -> np.ndarray:
    """What a plant gets from the schedule file written for u (S, 2): its (v, delta) rows
    (`limited_schedule`, 17 digits: read back exactly) as [v, omega], omega = v tan(delta)/L;
    with `wheels`, the wheel-speed schedule's (v, omega) rows."""
    return limited_schedule(time, u, vehicle, wheels).inputs(vehicle.wheelbase)


def limited_schedule(
    time: np.ndarray, u: np.ndarray, vehicle: VehicleParams, wheels: Wheels = None
) -> Schedule | WheelSchedule:
    """The (v, delta) schedule the robot can play for the input u (S, 2) [v, omega]: v
    clipped to [v_min, v_max], omega to the steering limit |omega| <= v tan(delta_max) / L
    (as sim.robots.vehicle.apply_limits does per sample), delta = arctan(omega L / v) (eq. 25).
    With `wheels`, the differential-drive robot's (sim.run.schedule.wheel_schedule)."""
    if wheels is not None:
        return wheel_schedule(time, u, wheels)
    v, w = limited_input(u, vehicle).T
    return Schedule(
        np.asarray(time, float), v, np.asarray(steering_from_omega(v, w, vehicle.wheelbase))
    )


def check_car_schedule(s: Scenario, what: str) -> None:
    """Refuse a robot whose schedule is neither the car's (v, delta) CSV nor a
    differential-drive robot's wheel-speed one (sim.robots: its entry's export columns and
    wheels): the file loop reads and writes only those."""
    entry = robot(s.plant.kind)
    if entry.export != CAR.export and not entry.wheels:
        raise JetracerError(
            f"{what}: the file loop plays the car's (v, delta) schedule; plant.kind "
            f"'{s.plant.kind}' has its own ({', '.join(entry.export)}), which `jetracer-ilc "
            "export RUN` writes from a run; learn, replay and rehearse do not take it yet"
        )


def limited_input(u: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """u (S, 2) [v, omega] within the limits: the car's input map (sim.robots, the MuJoCo
    car's entry; ilc.limits.project, the map the plants apply per sample): what the plant
    applies of the learned input."""
    return CAR.input_map(np.asarray(u, float)[:, :2], vehicle)


def saturated_samples(u: np.ndarray, sched: Schedule | WheelSchedule, wheelbase: float) -> int:
    """Samples where the limits changed u (S, 2)."""
    clipped = sched.inputs(wheelbase)
    return int(np.sum(np.any(~np.isclose(clipped, u, rtol=1e-12, atol=1e-12), axis=1)))


# ---------------------------------------------------------------------------------------
# The camera log


def load_log(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t (N,) s, pose (N, 3) [x, y, theta]) of a logged trial; bad files raise
    JetracerError naming the problem."""
    path = Path(path)
    if not path.is_file():
        raise JetracerError(f"trial log {path} not found")
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            fields = [f.strip() for f in reader.fieldnames or ()]
            missing = [c for c in LOG_COLUMNS if c not in fields]
            if missing:
                raise JetracerError(
                    f"trial log {path} needs a header with columns {', '.join(LOG_COLUMNS)}; "
                    f"missing {', '.join(missing)}"
                )
            reader.fieldnames = fields
            rows = [[r[c] for c in LOG_COLUMNS] for r in reader]
    except UnicodeDecodeError:
        raise JetracerError(f"trial log {path} is not a UTF-8 text file") from None
    try:
        data = np.array(rows, dtype=float)
    except (TypeError, ValueError):
        raise JetracerError(f"trial log {path}: every t, x, y, theta must be a number") from None
    if data.ndim != 2 or len(data) < 2:
        raise JetracerError(f"trial log {path} needs at least two rows")
    if not np.all(np.isfinite(data)):
        row = int(np.argmax(~np.all(np.isfinite(data), axis=1))) + 2
        raise JetracerError(f"trial log {path}: non-finite value in line {row}")
    t = data[:, 0]
    if np.any(np.diff(t) <= 0):
        row = int(np.argmax(np.diff(t) <= 0)) + 3
        raise JetracerError(f"trial log {path}: t must increase (line {row})")
    return t, data[:, 1:]


def resample_log(
    t_log: np.ndarray,
    pose_log: np.ndarray,
    time: np.ndarray,
    theta0: float,
    max_gap: float = MAX_GAP,
    source: str = "trial log",
) -> np.ndarray:
    """The logged pose on the control grid `time` (S,), (S, 3): x, y and the unwrapped
    theta interpolated linearly, theta on the 2 pi branch nearest theta0 (the reference's
    start heading, rad). The log must cover [0, T] to within max_gap (s) at both ends and
    have no gap longer than max_gap."""
    if not max_gap > 0:
        raise JetracerError(f"--max-gap must be > 0 s, got {max_gap}")
    T = float(time[-1])
    if t_log[0] > max_gap or t_log[-1] < T - max_gap:
        raise JetracerError(
            f"{source} covers {t_log[0]:.3f}..{t_log[-1]:.3f} s; the trial lasts 0..{T:.3f} s "
            f"(allowed shortfall {max_gap} s, --max-gap)"
        )
    inside = (t_log >= 0.0) & (t_log <= T)
    grid = np.r_[0.0, t_log[inside], T]
    gaps = np.diff(grid)
    if np.max(gaps) > max_gap:
        j = int(np.argmax(gaps))
        raise JetracerError(
            f"{source} has no frame from {grid[j]:.3f} to {grid[j + 1]:.3f} s, a gap longer "
            f"than --max-gap {max_gap} s"
        )
    theta = np.unwrap(pose_log[:, 2])
    theta += 2.0 * math.pi * round((theta0 - np.interp(0.0, t_log, theta)) / (2.0 * math.pi))
    return np.column_stack(
        [np.interp(time, t_log, pose_log[:, 0]), np.interp(time, t_log, pose_log[:, 1]),
         np.interp(time, t_log, theta)]
    )  # fmt: skip


# ---------------------------------------------------------------------------------------
# What the law keeps between trials


def fingerprint(s: Scenario) -> str:
    """SHA-256 of the resolved scenario without its name (what the law depends on)."""
    d = s.to_dict()
    d.pop("name", None)
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


_MEMORY = "memory/"  # the prefix of the law's memory entries in the .npz


@dataclass(frozen=True)
class LoopState:
    """What the law keeps between trials of the file loop: one versioned, hashed file.

    scenario: the scenario's fingerprint; law: its name; trial: the trial whose schedule was
    written last (1-based); time (S,) s, the control grid; learned (S, 2) [v, omega] m/s,
    rad/s: the law's input of that trial before the limits; schedule_sha: SHA-256 of the
    schedule file written for it; logs: SHA-256 of every log learned from, in order, and
    played: the SHA-256 of the schedule each of them was logged with (the same log twice
    is a mistake unless the same schedule was played again, as a settled law does);
    memory: the law's own memory (`LearningLaw.memory`: an identified model and the data
    it was fitted on, the best trial, the step size, ...), taken after the update that
    gave `learned`. The file also holds `STATE_VERSION` and the SHA-256 of all of it
    (`digest`), so a torn, edited or foreign file is refused, not learned from."""

    scenario: str
    trial: int
    time: np.ndarray
    learned: np.ndarray
    schedule_sha: str
    logs: tuple[str, ...] = ()
    law: str = ""
    memory: dict = field(default_factory=dict)
    played: tuple[str, ...] = ()

    def arrays(self) -> dict[str, np.ndarray]:
        """The file's entries without the hash."""
        out = {
            "version": np.array(STATE_VERSION),
            "scenario": np.array(self.scenario),
            "law": np.array(self.law),
            "trial": np.array(self.trial),
            "time": np.asarray(self.time, float),
            "learned": np.asarray(self.learned, float),
            "schedule_sha": np.array(self.schedule_sha),
            "logs": np.array(self.logs, dtype=str),
            "played": np.array(self.played, dtype=str),
        }
        out.update({_MEMORY + k: np.asarray(v) for k, v in self.memory.items()})
        return out

    def save(self, path: Path) -> None:
        """Write the state atomically (a temporary beside it, fsynced, renamed)."""
        tmp = Path(path).with_name(Path(path).name + ".tmp")
        self.write(tmp)
        os.replace(tmp, path)

    def write(self, path: Path) -> None:
        """Write the state to `path` itself, fsynced (save renames it into place)."""
        arrays = self.arrays()
        with open(path, "wb") as fh:
            np.savez(fh, sha256=np.array(digest(arrays)), **arrays)
            fh.flush()
            os.fsync(fh.fileno())

    @staticmethod
    def load(path: Path) -> LoopState:
        """The state in `path`; anything but an intact state of this version raises
        JetracerError in one line."""
        path = Path(path)
        what = f"state file {path} is not a learn state (.npz written by jetracer-ilc learn)"
        try:
            with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except Exception:  # numpy/zipfile raise many types for a damaged file
            raise JetracerError(f"{what}; start a new loop with --state NEW.npz") from None
        if "version" not in arrays or arrays["version"].shape != ():
            raise JetracerError(f"{what}; start a new loop with --state NEW.npz")
        try:
            version = int(arrays["version"])
        except (TypeError, ValueError):
            raise JetracerError(f"{what}; start a new loop with --state NEW.npz") from None
        if version != STATE_VERSION:
            raise JetracerError(
                f"state file {path} has version {version}, this jetracer-ilc writes version "
                f"{STATE_VERSION}; start a new loop with --state NEW.npz (or go on with the "
                "version that wrote it)"
            )
        stored = arrays.pop("sha256", None)
        if stored is None or str(stored) != digest(arrays):
            raise JetracerError(
                f"state file {path} is damaged (its SHA-256 does not match its contents); "
                "start a new loop with --state NEW.npz"
            )
        try:
            return LoopState(
                scenario=str(arrays["scenario"]),
                trial=int(arrays["trial"]),
                time=arrays["time"],
                learned=arrays["learned"],
                schedule_sha=str(arrays["schedule_sha"]),
                logs=tuple(str(x) for x in arrays["logs"]),
                played=tuple(str(x) for x in arrays["played"]),
                law=str(arrays["law"]),
                memory={k[len(_MEMORY) :]: v for k, v in arrays.items() if k.startswith(_MEMORY)},
            )
        except (KeyError, TypeError, ValueError):
            raise JetracerError(f"{what}; start a new loop with --state NEW.npz") from None


# ---------------------------------------------------------------------------------------
# One turn of the loop


@dataclass(frozen=True)
class LearnResult:
    """What one `learn` turn did: the trial learned from (0 for the start), its metrics
    against the reference (empty at the start), the trial whose schedule was written, how
    many of its samples the limits clipped, and why the law settled (None while it learns:
    a law whose trust region is spent replays its best trial, `LearningLaw.settled`)."""

    learned_from: int
    metrics: dict
    next_trial: int
    saturated: int
    samples: int
    out: Path
    state: Path
    settled: str | None = None


def default_state_path(out: Path) -> Path:
    """The state file beside the schedule: <out folder>/learn_state.npz."""
    return Path(out).with_name("learn_state.npz")


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (the same resolved path, or one inode)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_paths(out: Path, state: Path, inputs: dict[str, Path | None]) -> None:
    """Refuse outputs (the schedule `out`, the `state`) that are one file with each other or
    with an input (the trial log, the played schedule): the lab's log would be overwritten."""
    if _same_file(out, state):
        raise JetracerError(f"--out {out} is the state file; write the schedule elsewhere")
    for flag, path in inputs.items():
        if path is None:
            continue
        for what, target in (("--out", out), ("the state file", state)):
            if flag == "--state" and what == "the state file":
                continue
            if _same_file(target, path):
                raise JetracerError(
                    f"{what} {target} is the {flag} input {path}; writing it would overwrite "
                    f"that input: choose another {'--out' if what == '--out' else '--state'}"
                )


def commit(
    out: Path,
    sched: Schedule | WheelSchedule,
    wheel: tuple[float, float, float],
    state_path: Path,
    state_of: Callable[[str], LoopState],
) -> LoopState:
    """Write the schedule and then the state, each atomically, so that a kill at any point
    leaves both old, the schedule new and the state old (a rerun of the turn writes the
    same pair), or both new; never a torn file. state_of(sha) builds the state that names
    the written schedule's SHA-256."""
    tmp_out = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    tmp_state = state_path.with_name(f".{state_path.name}.{os.getpid()}.tmp")
    try:
        if isinstance(sched, WheelSchedule):  # a differential-drive robot's: its own columns
            write_wheel_schedule(tmp_out, sched)
        else:
            write_schedule(tmp_out, sched, *wheel)
        state = state_of(sha256_file(tmp_out))
        state.write(tmp_state)
        os.replace(tmp_out, out)  # the schedule first: the state is the commit
        os.replace(tmp_state, state_path)
    finally:  # an interrupted turn leaves no temporary (write_schedule's own included)
        for tmp in (tmp_out, tmp_out.with_name(tmp_out.name + TMP_SUFFIX), tmp_state):
            tmp.unlink(missing_ok=True)
    return state


def learn(
    scenario: Scenario,
    law: LearningLaw,
    time: np.ndarray,
    reference: np.ndarray,
    first_input: np.ndarray,
    vehicle: VehicleParams,
    out: Path,
    *,
    trial_log: Path | None = None,
    played: Path | None = None,
    state_path: Path | None = None,
    max_gap: float = MAX_GAP,
) -> LearnResult:
    """One turn of the file loop (module docstring). Without `trial_log`: write trial 1's
    schedule (the law's own first controller, `first_open_loop_input`) and a new state.
    With it: read the state and give the freshly built `law` its memory back (or, without
    a state, take the played schedule `played` as u_k), run one update of `law` and write
    trial k+1's schedule and the state. Every check runs before anything is written; the
    writes are atomic (`commit`)."""
    out = Path(out)
    state_path = Path(state_path) if state_path is not None else default_state_path(out)
    fp = fingerprint(scenario)
    wheel = (vehicle.wheelbase, vehicle.track, scenario.vehicle.wheel_radius)
    wheels = wheels_of(scenario)
    if law.name == "feedback":
        raise JetracerError("law 'feedback' does not learn: choose a learning law (ilc.law)")
    check_paths(out, state_path, {"--trial": trial_log, "--schedule": played})
    if not out.parent.is_dir():
        raise JetracerError(f"folder of --out {out.parent} does not exist")
    if not state_path.parent.is_dir():
        raise JetracerError(f"folder of --state {state_path.parent} does not exist")

    if trial_log is None:
        if state_path.exists():
            raise JetracerError(
                f"state file {state_path} exists (a loop under way); pass --trial LOG.csv to "
                "go on, or --state NEW.npz to start another"
            )
        k_prev, metrics = 0, {}
        u_next = first_open_loop_input(law, time, first_input, reference)
        logs: tuple[str, ...] = ()
        played_shas: tuple[str, ...] = ()
    else:
        t_log, pose_log = load_log(trial_log)
        log_sha = sha256_file(trial_log)
        state = LoopState.load(state_path) if state_path.exists() else None
        extras: dict[str, np.ndarray] = {}
        if state is not None:
            if state.scenario != fp or state.law != law.name:
                raise JetracerError(
                    f"state file {state_path} belongs to another scenario (or other --set "
                    "values); use the scenario it was started with, or --state NEW.npz"
                )
            if any(
                lg == log_sha and sc != state.schedule_sha
                for lg, sc in zip(state.logs, state.played, strict=True)
            ):
                raise JetracerError(
                    f"{trial_log} was already learned from (state {state_path}); log the "
                    f"trial of schedule {state.trial} and pass that"
                )
            if played is not None and sha256_file(played) != state.schedule_sha:
                raise JetracerError(
                    f"{played} is not the schedule of trial {state.trial} that learn wrote "
                    f"(state {state_path}); pass the schedule that was played, or omit "
                    "--schedule"
                )
            if (
                state.time.shape != time.shape
                or not np.allclose(state.time, time)
                or state.learned.shape != (len(time), 2)
            ):
                raise JetracerError(f"state file {state_path} has another control grid")
            if out.is_file() and sha256_file(out) in (state.schedule_sha, *state.logs):
                raise JetracerError(
                    f"--out {out} holds the schedule of trial {state.trial} or a log this loop "
                    "learned from; writing it would overwrite that record: choose another --out"
                )
            law.restore(state.memory)
            k_prev, u_prev, logs = state.trial, state.learned, state.logs
            played_shas = (*state.played, state.schedule_sha)
            # what the car was sent: the schedule written from u_k, as it reads it back
            extras["applied_input"] = schedule_input(time, u_prev, vehicle, wheels)
        else:
            if played is None:
                raise JetracerError(
                    f"no state file {state_path}: pass the schedule that was played "
                    "(--schedule SCHEDULE.csv) or the --state of the loop"
                )
            u_prev = played_input(
                load_schedule(played, wheels), time, vehicle.wheelbase, str(played)
            )
            k_prev, logs = 1, ()
            played_shas = (sha256_file(played),)
        pose = resample_log(t_log, pose_log, time, float(reference[0, 2]), max_gap, str(trial_log))
        prev = TrialData(time, pose, u_prev, tracking_error(reference, pose), extras)
        metrics = {"trial": k_prev, **trial_metrics(prev)}
        u_next = open_loop_input(law, prev, reference)
        logs = (*logs, log_sha)
    if not np.all(np.isfinite(u_next)):
        raise JetracerError("the update gave a non-finite input; nothing written")
    sched = limited_schedule(time, u_next, vehicle, wheels)
    saturated = saturated_samples(u_next, sched, vehicle.wheelbase)
    memory = law.memory()
    commit(
        out,
        sched,
        wheel,
        state_path,
        lambda sha: LoopState(
            fp,
            k_prev + 1,
            np.asarray(time, float),
            u_next,
            sha,
            logs,
            law.name,
            memory,
            played_shas,
        ),
    )
    return LearnResult(
        k_prev, metrics, k_prev + 1, saturated, len(time), out, state_path, law.settled
    )


def checkpoint(
    scenario: Scenario,
    law: LearningLaw,
    trial: TrialData,
    k: int,
    out: Path,
    state_path: Path | None = None,
) -> LoopState:
    """The in-loop run's checkpoint after trial k (a `run_experiment` on_trial hook, before
    the law learns from it): the schedule of trial k (its input, limited, at `out`) and the
    state `learn` would have written with it, so `learn --trial LOG_k.csv --state ...` goes
    on from trial k of the simulated loop. For a law run as its feedforward part
    (`FeedforwardPart`) the turns that follow are those of the run."""
    out = Path(out)
    state_path = Path(state_path) if state_path is not None else default_state_path(out)
    vehicle = scenario.vehicle
    wheel = (vehicle.wheelbase, vehicle.track, vehicle.wheel_radius)
    part = isinstance(law, FeedforwardPart)
    u = np.asarray(law.learned_input if part else trial.input, float)  # before the limits
    memory, fp, time = law.memory(), fingerprint(scenario), np.asarray(trial.time, float)
    name = law.law.name if part else law.name
    return commit(
        out,
        limited_schedule(time, u, vehicle, wheels_of(scenario)),
        wheel,
        state_path,
        lambda sha: LoopState(fp, k, time, u, sha, (), name, memory),
    )


def played_input(
    sched: Schedule | WheelSchedule, time: np.ndarray, wheelbase: float, source: str
) -> np.ndarray:
    """A played schedule held on the control grid `time`, as [v, omega] (S, 2). Each row is
    held until the next, the last for the schedule's own period (the one before it): the
    rows must cover the trial [0, T] so, whatever the grid (a 60 ms schedule on the
    kinematic plant's finer grid ends at T - 60 ms and holds to T)."""
    period = float(sched.time[-1] - sched.time[-2])
    end = float(sched.time[-1]) + period
    if sched.time[0] > 1e-9 or end < time[-1] - 1e-9:
        raise JetracerError(
            f"schedule {source} covers {sched.time[0]:.3f}..{end:.3f} s (its last row held for "
            f"its {period:.3f} s period); the trial lasts 0..{time[-1]:.3f} s: give a schedule "
            f"that starts at 0 and covers the trial, or play it on a trial as long as it "
            f"(--set reference.duration={end:.6g})"
        )
    idx = np.clip(
        np.searchsorted(sched.time, time + 1e-9, side="right") - 1, 0, len(sched.time) - 1
    )
    return sched.inputs(wheelbase)[idx]


def write_log(path: Path, time: Sequence[float], pose: np.ndarray) -> Path:
    """A trial log (LOG_COLUMNS) as the camera would write it, theta wrapped to
    (-pi, pi]: for simulated stand-ins of the robot."""
    pose = np.asarray(pose, float)
    theta = np.arctan2(np.sin(pose[:, 2]), np.cos(pose[:, 2]))
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(LOG_COLUMNS)
        for row in zip(time, pose[:, 0], pose[:, 1], theta, strict=True):
            w.writerow([f"{x:.17g}" for x in row])
    return Path(path)


def tracker_log(
    time: np.ndarray, state: np.ndarray, extras: dict[str, np.ndarray], period: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """(t (N,) s, pose (N, 3)) of one trial as a lab's tracker logs it. Through a camera
    (extras camera_frame, camera_pose: sim.robots.measurement): one row per frame that arrived,
    stamped with its capture instant m P (P = period, s; frames lost or never captured have
    no row), the pose as the tracker reported it (noise, theta wrapped). Without one: the
    pose at every control sample. Rows past a failure (NaN) are left out."""
    frames, pose = extras.get("camera_frame"), extras.get("camera_pose")
    if frames is None or pose is None or period is None:
        keep = np.all(np.isfinite(state), axis=1)
        return np.asarray(time, float)[keep], np.asarray(state, float)[keep]
    pose = np.asarray(pose, float)
    keep = (np.asarray(frames) == 1.0) & np.all(np.isfinite(pose), axis=1)
    capture = np.floor(np.asarray(time, float)[keep] / period + 1e-9) * period
    return capture, pose[keep]


def learn_scenario(
    scenario: Scenario,
    out: Path,
    *,
    trial_log: Path | None = None,
    played: Path | None = None,
    state_path: Path | None = None,
    max_gap: float = MAX_GAP,
) -> LearnResult:
    """`learn` for a resolved scenario: its law, reference grid (plant.control_period) and
    trial-1 input; no plant is built."""
    from sim.run import build
    from sim.scenario.references import build_reference, first_input, time_grid, with_run_up

    check_car_schedule(scenario, "learn")
    vehicle = scenario.vehicle
    # the trial as `run` samples it (sim.run.runner.prepare), a run-up included
    reference = with_run_up(build_reference(scenario.reference), scenario.reference.run_up)
    samples = reference.sample(time_grid(reference.duration, scenario.plant.control_period))
    u1 = first_input(scenario.initial_input, samples)
    law, _ = build.law(scenario, samples, u1)
    return learn(
        scenario,
        law,
        samples.time,
        samples.state,
        u1,
        vehicle,
        out,
        trial_log=trial_log,
        played=played,
        state_path=state_path,
        max_gap=max_gap,
    )


def replay_overrides() -> dict[str, object]:
    """Scenario keys of a replay: one trial, played on the plant itself."""
    return {"ilc.trials": 1, "protocol.kind": "in_loop"}


@dataclass(frozen=True)
class PlaysFirstInput:
    """A law whose one trial plays u_1 open loop whatever its own first controller (a
    noilc_box law's would play its model's reference commands): what a replay runs. Name,
    gains and sectors are the law's, so the run directory describes the scenario's law."""

    law: LearningLaw

    @property
    def name(self) -> str:
        return self.law.name

    @property
    def schedule(self) -> GainSchedule | None:
        return self.law.schedule

    def first_controller(
        self, time: np.ndarray, first_input: np.ndarray, reference: np.ndarray
    ) -> FeedforwardController:
        del reference
        return FeedforwardController(time, first_input)

    def controller(self, prev: TrialData, reference: np.ndarray) -> FeedforwardController:
        raise RuntimeError("a replay plays one trial")  # replay_overrides: ilc.trials = 1

    def active_sector(self, state: np.ndarray, reference: np.ndarray) -> np.ndarray | None:
        return self.law.active_sector(state, reference)

    def memory(self) -> dict[str, np.ndarray]:
        return {}

    def restore(self, memory: dict[str, np.ndarray]) -> None:
        raise RuntimeError("a replay learns nothing")

    @property
    def settled(self) -> str | None:
        return None


def with_schedule(prep, schedule_path: Path):
    """A prepared one-trial run (sim.run.runner.Prepared, loaded with replay_overrides) whose
    trial plays the schedule file open loop, held on the control grid (for every law:
    `PlaysFirstInput`); and the summary entry that names the schedule."""
    check_car_schedule(prep.scenario, "replay")
    sched = load_schedule(schedule_path, wheels_of(prep.scenario))
    u = played_input(sched, prep.samples.time, prep.vehicle.wheelbase, str(schedule_path))
    entry = {"file": str(Path(schedule_path).resolve()), "sha256": sha256_file(schedule_path)}
    played = dataclasses.replace(prep, first_input=u, law=PlaysFirstInput(prep.law))
    return played, {"replayed_schedule": entry}


# ---------------------------------------------------------------------------------------
# Rehearsal: the robot's protocol end to end through files, a simulated car as the robot


@dataclass(frozen=True)
class FileLoop:
    """The learning of a rehearsal, as the law of the robot's run: before each trial one
    `learn` turn through files in `folder` (the scenario's law, built afresh, its state in
    learn_state.npz), the schedule it wrote read back and played open loop on the robot's
    control grid, the trial's measured pose written as the camera's log for the next turn,
    as a lab's tracker writes it (`tracker_log`: through the robot's camera a row per frame
    that arrived, at its capture time; camera_period None, the robot has no camera: the
    pose per sample). Files per turn k: schedule_k.csv, log_k.csv."""

    scenario: Scenario
    folder: Path
    wheelbase: float  # m, the robot's: its schedule's (v, delta) -> omega
    max_gap: float = MAX_GAP
    camera_period: float | None = None  # s, the robot camera's frame period
    wheels: Wheels = None  # a differential-drive robot's (`wheels_of`): its schedule
    _s: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    schedule = None  # no heading-sector gains of its own

    @property
    def name(self) -> str:
        return f"{self.scenario.ilc.law} (through files)"

    @property
    def turns(self) -> tuple[LearnResult, ...]:
        """What each `learn` turn did so far."""
        return tuple(self._s.get("turns", ()))

    def _turn(self, time: np.ndarray, log: Path | None) -> FeedforwardController:
        k = len(self.turns) + 1
        out = self.folder / f"schedule_{k}.csv"
        res = learn_scenario(
            self.scenario,
            out,
            trial_log=log,
            state_path=self.folder / "learn_state.npz",
            max_gap=self.max_gap,
        )
        self._s.setdefault("turns", []).append(res)
        u = played_input(load_schedule(out, self.wheels), time, self.wheelbase, str(out))
        return FeedforwardController(time, u)

    def first_controller(
        self, time: np.ndarray, first_input: np.ndarray, reference: np.ndarray
    ) -> FeedforwardController:
        del first_input, reference  # trial 1 is learn's first schedule
        self.folder.mkdir(parents=True, exist_ok=True)
        return self._turn(time, None)

    def controller(self, prev: TrialData, reference: np.ndarray) -> FeedforwardController:
        del reference
        t, pose = tracker_log(prev.time, prev.state, prev.extras, self.camera_period)
        log = write_log(self.folder / f"log_{len(self.turns)}.csv", t, pose)
        return self._turn(prev.time, log)

    def active_sector(self, state: np.ndarray, reference: np.ndarray) -> np.ndarray | None:
        return None

    def memory(self) -> dict[str, np.ndarray]:
        return {}  # it lives in the state file

    def restore(self, memory: dict[str, np.ndarray]) -> None:
        raise RuntimeError("a rehearsal keeps its law's memory in its state file")

    @property
    def settled(self) -> str | None:
        return self.turns[-1].settled if self.turns else None


def rehearse(
    scenario: Scenario,
    robot: Scenario,
    out: Path,
    *,
    recording: bool = True,
    figures: bool = True,
    force: bool = False,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """`jetracer-ilc rehearse`: `robot.ilc.trials` turns of the file loop of `scenario`
    (`FileLoop`, files in <out>/loop), each schedule played on the robot scenario's own
    plant (its car, floor and camera), as `replay` plays it (its camera's log as `replay
    --log` writes it); the robot's trials are a run
    directory at `out` as `run` writes it (recording, figures, summary.json, whose
    `rehearsal` entry names the scenario and the folder). Returns the summary."""
    from sim.run.runner import execute, prepare
    from sim.scenario.references import build_reference, with_run_up

    if robot.protocol.kind != "in_loop":
        raise JetracerError("the robot scenario of a rehearsal plays in the loop (protocol.kind)")
    for s in (scenario, robot):
        check_car_schedule(s, "rehearse")
    if wheels_of(scenario) != wheels_of(robot):
        raise JetracerError(
            f"the scenario's robot ({scenario.plant.kind}) and the robot scenario's "
            f"({robot.plant.kind}) play different schedules: give both the same kind of robot"
        )
    t_learn, t_robot = (
        with_run_up(build_reference(x.reference), x.reference.run_up).duration
        for x in (scenario, robot)
    )
    if abs(t_learn - t_robot) > 1e-9:
        raise JetracerError(
            f"the robot's trial lasts {t_robot:g} s, the scenario's {t_learn:g} s: give the "
            "robot scenario the same reference (duration, run-up)"
        )
    prep = prepare(robot)
    period = robot.measurement.period if robot.measurement.enabled else None
    loop = FileLoop(
        scenario,
        Path(out) / "loop",
        prep.vehicle.wheelbase,
        camera_period=period,
        wheels=wheels_of(robot),
    )
    extra = {"rehearsal": {"scenario": scenario.name, "law": scenario.ilc.law, "folder": "loop"}}
    return execute(
        dataclasses.replace(prep, law=loop),
        out,
        recording=recording,
        figures=figures,
        progress=progress,
        extra=extra,
        force=force,
    )


def rehearsal_overrides(trials: int | None) -> dict[str, object]:
    """Scenario keys of the robot in a rehearsal: in the loop, `trials` turns (None: its
    own ilc.trials)."""
    over: dict[str, object] = {"protocol.kind": "in_loop"}
    if trials is not None:
        over["ilc.trials"] = trials
    return over
