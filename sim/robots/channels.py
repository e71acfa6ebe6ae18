"""The channel registry: every per-sample signal of a trial, written once.

A signal is one array of a trial: `TrialData.error`, `TrialData.input`, or one entry of
`TrialData.extras` (what a plant reports per step, and what the experiment adds). Each is
registered here with its per-sample shape, the names and units of its scalar columns, and
the group the recording draws it in. Plants declare the keys they report (`Plant.channels`);
the recorder (sim/recording/), the trials store (`extra_<key>` arrays of trials.npz) and the
tests read names, units and shapes from here.

The names of the state and the input themselves are the theory's (ilc.trial.STATE_NAMES,
INPUT_NAMES); this registry builds on them.

Groups (the recording's views; every group but "other" side by side in one entity
/signals/trial_NNN, "other" in /signals/other/trial_NNN; in registry order):
    error   e_x, e_y, e_theta
    input   the learned and the applied input, steering, wheel speeds, saturation
    sector  the active sector of the law
    slip    sideslip, per-wheel slip angle and ratio, contact normal forces
    other   whatever else a plant reports, registered or not (nothing is dropped),
            sorted by key
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from ilc.trial import INPUT_NAMES, STATE_NAMES, TrialData

WHEELS = ("fl", "fr", "rl", "rr")  # order of every per-wheel column
GROUPS = ("error", "input", "sector", "slip", "other")


@dataclass(frozen=True)
class Signal:
    """One per-sample signal of a trial.

    key: TrialData field ("error", "input") or TrialData.extras key.
    shape: the shape of one sample: () for a scalar, (C,) for C columns.
    channels: the name of each scalar column, C of them ((key,) for a scalar).
    units: the unit of each column ("1" for dimensionless).
    group: where the recording draws it (GROUPS).
    doc: what it is, in a line (with its source: equation, sensor).
    """

    key: str
    shape: tuple[int, ...]
    channels: tuple[str, ...]
    units: tuple[str, ...]
    group: str
    doc: str

    def __post_init__(self) -> None:
        width = self.shape[0] if self.shape else 1
        if len(self.shape) > 1 or len(self.channels) != width or len(self.units) != width:
            raise ValueError(f"signal {self.key}: shape, channels and units disagree")
        if self.group not in GROUPS:
            raise ValueError(f"signal {self.key}: unknown group {self.group!r}")


def _scalar(key: str, unit: str, group: str, doc: str) -> Signal:
    return Signal(key, (), (key,), (unit,), group, doc)


def _per_wheel(key: str, unit: str, group: str, doc: str) -> Signal:
    return Signal(key, (len(WHEELS),), tuple(f"{key}_{w}" for w in WHEELS), (unit,) * 4, group, doc)


_POSE_UNITS = ("m", "m", "rad")  # units of STATE_NAMES
_INPUT_UNITS = ("m/s", "rad/s")  # units of INPUT_NAMES

_SIGNALS: tuple[Signal, ...] = (
    Signal(
        "error",
        (3,),
        tuple(f"e_{n}" for n in STATE_NAMES),
        _POSE_UNITS,
        "error",
        "tracking error e_k = y_ref - y_k (eq. 3)",
    ),
    Signal("input", (2,), INPUT_NAMES, _INPUT_UNITS, "input", "learned input u_k (eq. 4)"),
    Signal(
        "applied_input",
        (2,),
        tuple(f"{n}_applied" for n in INPUT_NAMES),
        _INPUT_UNITS,
        "input",
        "the input the vehicle received after its limits (experiment)",
    ),
    _scalar("delta", "rad", "input", "bicycle steering angle commanded (eq. 25)"),
    _scalar("delta_cmd_left", "rad", "input", "left knuckle servo target (eq. 21)"),
    _scalar("delta_cmd_right", "rad", "input", "right knuckle servo target (eq. 21)"),
    _scalar("delta_left", "rad", "input", "left knuckle angle (sensor)"),
    _scalar("delta_right", "rad", "input", "right knuckle angle (sensor)"),
    _per_wheel("wheel_speed", "rad/s", "input", "spin rate of each wheel"),
    _scalar("saturated", "1", "input", "1 where a vehicle limit clipped the input (experiment)"),
    _scalar("sector", "1", "sector", "active sector (controller) index, 0-based (law)"),
    _scalar("sideslip", "rad", "slip", "beta = atan2(v_lat, v_long) at the CoG, body frame"),
    _scalar(
        "sideslip_kinematic", "rad", "slip", "atan(l_r tan(delta) / L): beta of the no-slip bicycle"
    ),
    _per_wheel("slip_angle", "rad", "slip", "wheel heading -> hub velocity, counter-clockwise"),
    _per_wheel("slip_ratio", "1", "slip", "(omega r - v_x) / max(|v_x|, eps), v_x along the wheel"),
    _per_wheel("normal_force", "N", "slip", "tyre-floor normal force per wheel"),
    # the differential-drive robot (sim/robots/diffdrive): its two driven wheels and caster
    Signal(
        "drive_command",
        (2,),
        ("drive_command_left", "drive_command_right"),
        ("rad/s", "rad/s"),
        "input",
        "wheel speed commands (v -+ omega b / 2) / r after the wheel-speed limit",
    ),
    Signal(
        "drive_speed",
        (2,),
        ("drive_speed_left", "drive_speed_right"),
        ("rad/s", "rad/s"),
        "input",
        "spin rate of each driven wheel (sensor)",
    ),
    _scalar(
        "axle_slip_angle",
        "rad",
        "slip",
        "atan2(v_lat, v_long) at the axle midpoint: 0 for the unicycle (eq. 23)",
    ),
    Signal(
        "drive_slip_ratio",
        (2,),
        ("drive_slip_ratio_left", "drive_slip_ratio_right"),
        ("1", "1"),
        "slip",
        "(omega r - v_x) / max(|v_x|, eps) of each driven wheel, v_x along the wheel",
    ),
    Signal(
        "drive_normal_force",
        (3,),
        ("normal_force_left", "normal_force_right", "normal_force_caster"),
        ("N", "N", "N"),
        "slip",
        "floor normal force on each driven wheel and on the caster",
    ),
    Signal(
        "true_pose",
        (3,),
        tuple(f"true_pose_{i}" for i in range(3)),
        _POSE_UNITS,
        "other",
        "the pose the plant reached, x, y, theta, behind a camera measurement",
    ),
    Signal(
        "seen_pose",
        (3,),
        tuple(f"seen_pose_{i}" for i in range(3)),
        _POSE_UNITS,
        "other",
        "the pose the controller saw: the newest camera frame received, held, unwrapped",
    ),
    Signal(
        "camera_pose",
        (3,),
        tuple(f"camera_pose_{i}" for i in range(3)),
        _POSE_UNITS,
        "other",
        "the tracker's log: the frame captured at the sample, theta wrapped (held if none)",
    ),
    _scalar(
        "camera_frame", "1", "other", "1 where the tracker logged a frame at the sample, else 0"
    ),
)
SIGNALS: Mapping[str, Signal] = {s.key: s for s in _SIGNALS}

# extras the experiment adds to every trial (sim/run/experiment.py), and the law when it has
# sectors; plants declare only what their steps report
EXPERIMENT_CHANNELS = ("applied_input", "saturated", "sector")


def signal(key: str) -> Signal:
    """The registered signal `key` (KeyError for an unregistered one)."""
    return SIGNALS[key]


def extras_template(keys: Iterable[str]) -> dict[str, object]:
    """NaN of the registered shape for each key: what a plant reports on a failed step."""
    return {k: (np.full(SIGNALS[k].shape, np.nan) if SIGNALS[k].shape else np.nan) for k in keys}


def unregistered(key: str, shape: tuple[int, ...]) -> Signal:
    """A signal for an extra nobody registered, from its per-sample shape: `key` for a
    scalar, `key_fl`..`key_rr` for 4 columns (the wheel order), else `key_0`, `key_1`, ..."""
    if not shape:
        return _scalar(key, "?", "other", "unregistered plant channel")
    labels = WHEELS if shape[0] == len(WHEELS) else [str(i) for i in range(shape[0])]
    return Signal(
        key,
        shape,
        tuple(f"{key}_{lab}" for lab in labels),
        ("?",) * shape[0],
        "other",
        "unregistered plant channel",
    )


def layout(keys: Iterable[str]) -> dict[str, list[str]]:
    """Group -> channel names of the registered signals among `keys` (error and input
    always), in registry order; groups without channels are left out."""
    present = {"error", "input", *keys}
    out: dict[str, list[str]] = {}
    for s in _SIGNALS:
        if s.key in present:
            out.setdefault(s.group, []).extend(s.channels)
    return out


def _array(trial: TrialData, key: str) -> np.ndarray | None:
    if key == "error":
        return np.asarray(trial.error, float)
    if key == "input":
        return np.asarray(trial.input, float)
    value = trial.extras.get(key)
    return None if value is None else np.asarray(value, float)


def trial_signals(trial: TrialData) -> list[tuple[Signal, np.ndarray]]:
    """The trial's per-sample signals with their arrays (S,) or (S, C): the registered ones
    in registry order, group "other" sorted by key. An extra nobody registered, or one
    whose shape is not its registered (S, *shape), counts as unregistered (group "other"),
    so nothing a plant reports is dropped; non-per-sample arrays are skipped."""
    n = len(trial.time)
    known: list[tuple[Signal, np.ndarray]] = []
    other: list[tuple[Signal, np.ndarray]] = []
    for key in ("error", "input", *sorted(trial.extras)):
        arr = _array(trial, key)
        s = SIGNALS.get(key)
        if arr is None or arr.ndim not in (1, 2) or arr.shape[0] != n:
            continue
        if s is None or arr.shape != (n, *s.shape):
            s = unregistered(key, arr.shape[1:])
        (other if s.group == "other" else known).append((s, arr))
    order = {key: i for i, key in enumerate(SIGNALS)}
    known.sort(key=lambda item: order[item[0].key])
    return known + other


def group_columns(trial: TrialData) -> dict[str, tuple[list[str], np.ndarray]]:
    """Group -> (channel names, values (S, C)) of the trial's signals (trial_signals)."""
    parts: dict[str, tuple[list[str], list[np.ndarray]]] = {}
    for s, arr in trial_signals(trial):
        names, cols = parts.setdefault(s.group, ([], []))
        names.extend(s.channels)
        cols.append(arr[:, None] if arr.ndim == 1 else arr)
    return {g: (names, np.hstack(cols)) for g, (names, cols) in parts.items()}
