"""What a scenario may ask for: names that stay names, physical bounds of every number, and
the resources of one run and one sweep, all checked before anything is allocated or written.

A finite value outside its bound is refused like NaN: one line naming the key, the bound
and why it holds (docs/reliability.md lists them). The bounds are wide (the car is 0.15 m
long, drives at most 2.5 m/s and runs a 60 ms loop); they exist so that a typo of a few
orders of magnitude is an error, not hours of computing or an overflow in the middle of
a run.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from ilc.errors import JetracerError
from ilc.sectors import MAX_SECTORS, MAX_VERTICES_PER_SECTOR

#: longest run or sweep name (a directory name on every file system, with room for suffixes)
NAME_MAX = 100
_NAME_OK = re.compile(r"[A-Za-z0-9._+=,@-]+")

#: samples of one trial: duration / control_period + 1
MAX_TRIAL_SAMPLES = 1_000_000
#: trials x samples of one run: the signals it keeps (about 35 channels on the MuJoCo car,
#: 8 bytes each: 2e6 x 280 B = 0.56 GB at most)
MAX_RUN_SAMPLES = 2_000_000
#: runs of one sweep (each is a run directory and a row)
MAX_SWEEP_RUNS = 10_000


def check_name(name: object, what: str = "name") -> str:
    """A run or sweep name: a name, not a path (it becomes a directory under runs/)."""
    if not isinstance(name, str) or not name:
        raise JetracerError(f"{what} must be a non-empty string, got {name!r}")
    if len(name) > NAME_MAX:
        raise JetracerError(f"{what} is {len(name)} characters long; at most {NAME_MAX}")
    if name in (".", "..") or name.startswith("."):
        raise JetracerError(f"{what} {name!r} must not start with '.' (it names a directory)")
    if not _NAME_OK.fullmatch(name):
        bad = next(c for c in name if not _NAME_OK.fullmatch(c))
        raise JetracerError(
            f"{what} {name!r} holds {bad!r}: a name is letters, digits and . _ + = , @ - "
            "(no '/', spaces or control characters: it names a directory under runs/)"
        )
    return name


@dataclass(frozen=True)
class Bound:
    """lo <= value <= hi (unit), and why that range."""

    lo: float
    hi: float
    why: str


_MU = Bound(1e-3, 10.0, "sliding friction: ice is about 0.05, rubber on grip tape about 1.5")
_XY = Bound(-1e4, 1e4, "m: the MuJoCo floor is 20 m wide")

#: dotted scenario key -> its bound (a list entry of a key is checked against the key's).
BOUNDS: dict[str, Bound] = {
    "seed": Bound(0, 2**63 - 1, "numpy's generators take seeds >= 0"),
    "reference.duration": Bound(1e-3, 3600.0, "s: one trial lasts at most an hour"),
    "reference.a": Bound(1e-3, 1e3, "m"),
    "reference.b": Bound(1e-3, 1e3, "m"),
    "reference.alpha_deg": Bound(-360.0, 360.0, "deg"),
    "reference.delta": Bound(-2 * math.pi, 2 * math.pi, "rad"),
    "initial_input.v": Bound(-100.0, 100.0, "m/s: 40x the car's top speed"),
    "initial_input.omega": Bound(-1e3, 1e3, "rad/s"),
    "ilc.trials": Bound(1, 10_000, "trials of one run"),
    "ilc.sectors": Bound(1, MAX_SECTORS, "one LMI design per sector (~0.1 s each)"),
    "ilc.vertices_per_sector": Bound(1, MAX_VERTICES_PER_SECTOR, "one LMI block per vertex"),
    "ilc.vertex_angles": Bound(0.0, 2 * math.pi, "rad, in [0, 2pi)"),
    "ilc.tolerance": Bound(1e-12, 1e3, "m and rad"),
    "plant.control_period": Bound(1e-4, 1.0, "s: the robot's loop is 60 ms"),
    "plant.friction": _MU,
    "plant.friction_per_trial": _MU,
    "plant.friction_random": _MU,
    "plant.patches.x_min": _XY,
    "plant.patches.x_max": _XY,
    "plant.patches.y_min": _XY,
    "plant.patches.y_max": _XY,
    "plant.patches.friction": _MU,
    "plant.patches.trials": Bound(1, 10_000, "trial numbers"),
    "vehicle.wheelbase": Bound(1e-3, 10.0, "m"),
    "vehicle.track": Bound(1e-3, 10.0, "m"),
    "vehicle.speed_max": Bound(1e-3, 100.0, "m/s"),
    "vehicle.wheel_radius": Bound(1e-3, 1.0, "m"),
    "recording.world_every": Bound(1, 100_000, "trials"),
    "ilc.options.q_filter_cutoff_hz": Bound(1e-3, math.inf, "Hz: periods up to 1000 s"),
    "ilc.options.q_filter_order": Bound(1, 10, "a Butterworth of higher order is ill-conditioned"),
    "ilc.options.gain_scale": Bound(0.0, 100.0, "x the designed K2"),
    "measurement.noise_xy": Bound(0.0, 10.0, "m"),
    "measurement.noise_theta": Bound(0.0, 2 * math.pi, "rad"),
    "tyre.cornering_stiffness_front": Bound(1e-3, 1e5, "N/rad"),
    "tyre.cornering_stiffness_rear": Bound(1e-3, 1e5, "N/rad"),
    "tyre.longitudinal_stiffness": Bound(1e-3, 1e5, "N"),
    "tyre.low_speed": Bound(1e-4, 10.0, "m/s"),
    "payload.mass": Bound(0.0, 50.0, "kg: the car weighs about 1 kg"),
    "payload.offset_x": Bound(-1.0, 1.0, "m from mid-wheelbase: on the car"),
    "payload.offset_y": Bound(-1.0, 1.0, "m: on the car"),
    "payload.offset_z": Bound(-1.0, 1.0, "m: on the car"),
    "payload.size_x": Bound(0.0, 1.0, "m"),
    "payload.size_y": Bound(0.0, 1.0, "m"),
    "payload.size_z": Bound(0.0, 1.0, "m"),
    "design.harmonics": Bound(1, 1000, "harmonics of the learning band (a 48-point grid)"),
    "design.decay_per_trial": Bound(1e-3, 1e3, "e-folds of the current-trial loop per trial"),
    "design.tau_v": Bound(0.0, 10.0, "s: the car's speed lag is about 0.23 s"),
    "design.delay_v": Bound(0.0, 10.0, "s"),
    "design.tau_delta": Bound(0.0, 10.0, "s: the servo's lag is about 0.03 s"),
    "design.yaw_gain": Bound(1e-3, 10.0, "yaw rate over the kinematic one, about 1"),
}


def check_bound(key: str, value: object) -> None:
    """Refuse a number (or each number of a list) outside BOUNDS[key]."""
    b = BOUNDS.get(key)
    if b is None or value is None or isinstance(value, bool):
        return
    values = value if isinstance(value, list | tuple) else (value,)
    for i, v in enumerate(values):
        if not isinstance(v, int | float) or isinstance(v, bool):
            continue
        if not b.lo <= v <= b.hi:
            where = f"{key}[{i}]" if values is value else key
            raise JetracerError(f"{where} must lie in [{b.lo:g}, {b.hi:g}] ({b.why}), got {v!r}")


def check_run_size(trials: int, duration: float, control_period: float) -> int:
    """Samples per trial of a run, refused above MAX_TRIAL_SAMPLES or MAX_RUN_SAMPLES."""
    samples = math.floor(duration / control_period) + 1
    if samples > MAX_TRIAL_SAMPLES:
        raise JetracerError(
            f"a trial of {duration:g} s at plant.control_period {control_period:g} s has "
            f"{samples} samples; at most {MAX_TRIAL_SAMPLES}: shorten reference.duration or "
            "lengthen the period"
        )
    if trials * samples > MAX_RUN_SAMPLES:
        raise JetracerError(
            f"{trials} trials x {samples} samples = {trials * samples} exceeds the "
            f"{MAX_RUN_SAMPLES} samples a run may keep; run fewer trials (ilc.trials) or "
            "shorter ones"
        )
    return samples


def check_sweep_size(runs: int, what: str = "the sweep") -> None:
    if runs > MAX_SWEEP_RUNS:
        raise JetracerError(
            f"{what} asks for {runs} runs; at most {MAX_SWEEP_RUNS}: split the sweep or use "
            "fewer values"
        )
