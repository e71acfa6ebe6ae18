"""Scenario files: strict TOML schema, built-in scenarios, defaults resolved once.

A scenario is a TOML file (or a built-in name: a file of scenarios/, read with its `base` by
sim/scenario/scenario_files.py) with the sections below. The sections that parameterise a plant, the
car or a law ARE the runtime parameter dataclasses (their fields carry default, unit,
meaning and range once): [plant] sim.robots.params.PlantParams, [vehicle]
sim.robots.vehicle.VehicleParams, [tyre] sim.robots.params.TyreParams, [payload]
sim.robots.params.Payload,
[measurement] sim.robots.params.MeasurementParams, [ilc.options] the chosen law's options
(ilc.laws.LAW_OPTIONS; for dlrp ilc.options.LearningOptions, whose old spelling [learning]
is still read). The sections defined here describe the experiment: reference, first input,
ILC design, protocol, recording.

Unknown keys, wrong types and bad values are errors that name the key. The README's key
table is generated from the fields' metadata (`jetracer-ilc run --keys`). `resolve` fills
every default, so the resolved scenario written to a run directory runs again to the same
result.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ilc.errors import JetracerError
from ilc.fields import LONGEST_TRIAL, Bound, check_bound
from ilc.fields import param as _f
from ilc.laws import LAW_NAMES, LAW_OPTIONS, LAWS, check_lag_options, law_model, law_options
from ilc.options import LearningOptions, check_q_filter_cutoff
from ilc.sectors import (
    MAX_SECTORS,
    MAX_VERTICES_PER_SECTOR,
    default_vertices_per_sector,
    make_partition,
)
from sim.robots import kinds_where, robot, section_owners
from sim.robots.measurement import check_frame_period
from sim.robots.params import (
    CarParams,
    FrictionPatch,
    MeasurementParams,
    Payload,
    PlantParams,
    TyreParams,
)
from sim.robots.vehicle import VehicleParams
from sim.scenario import bounds, scenario_files

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ReferenceConfig:
    kind: str = _f("ellipse", "", "ellipse | lissajous | u_shape | waypoints")
    duration: float | None = _f(
        None,
        "s",
        "time to drive the path (default: 2 pi for ellipse and lissajous, "
        "20 for u_shape; waypoints: from the t column)",
        bound=Bound(1e-3, LONGEST_TRIAL, "s: one trial lasts at most an hour"),
    )
    a: float | None = _f(
        None,
        "m",
        "ellipse semi-axis (2.0) / lissajous x amplitude and frequency (1.0)",
        bound=Bound(1e-3, 1e3, "m"),
    )
    b: float | None = _f(
        None,
        "m",
        "ellipse semi-axis (1.0) / lissajous y amplitude and frequency (2.0)",
        bound=Bound(1e-3, 1e3, "m"),
    )
    alpha_deg: float | None = _f(
        None, "deg", "ellipse rotation (25.0)", bound=Bound(-360.0, 360.0, "deg")
    )
    delta: float | None = _f(
        None, "rad", "lissajous phase (pi/2)", bound=Bound(-2 * math.pi, 2 * math.pi, "rad")
    )
    file: str | None = _f(
        None, "", "waypoints: CSV of x,y or t,x,y rows (relative to the scenario file)"
    )
    run_up: float = _f(
        0.0,
        "s",
        "run-up before the path (0 = none): the car leaves at rest on an arc of the path's "
        "start curvature and joins it tangentially at its start speed (sim.scenario.references)",
        bound=Bound(0.0, LONGEST_TRIAL, "s: a run-up lasts at most an hour, as a trial"),
    )


REFERENCE_PARAMS = {
    "ellipse": {"a": 2.0, "b": 1.0, "alpha_deg": 25.0, "duration": TWO_PI},
    "lissajous": {"a": 1.0, "b": 2.0, "delta": math.pi / 2, "duration": TWO_PI},
    "u_shape": {"duration": 20.0},
    "waypoints": {"file": None, "duration": None},
}


@dataclass(frozen=True)
class InitialInputConfig:
    v: float | None = _f(
        None,
        "m/s",
        "speed of trial 1 (default: ellipse/lissajous 2 pi / T, "
        "as the paper's v = 1 at T = 2 pi; others the mean path speed)",
        bound=Bound(-100.0, 100.0, "m/s: 40x the car's top speed"),
    )
    omega: float | None = _f(
        None,
        "rad/s",
        "yaw rate of trial 1 (default: ellipse and lissajous 2 pi / T; others 0)",
        bound=Bound(-1e3, 1e3, "rad/s"),
    )
    omega_flip_at: float | None = _f(
        None,
        "s",
        "from this time on omega changes sign (default: lissajous T/2, the paper's +1 then -1)",
        bound=Bound(0.0, LONGEST_TRIAL, "s: within the trial (checked against its length)"),
    )
    from_reference: bool = _f(False, "", "trial 1 plays the reference's own v, omega instead")


LawOptions = Any  # one of ilc.laws.LAW_OPTIONS' dataclasses, chosen by ilc.law


@dataclass(frozen=True)
class ILCConfig:
    trials: int = _f(30, "", "number of trials", bound=Bound(1, 10_000, "trials of one run"))
    law: str | None = _f(
        None,
        "",
        "learning law: "
        + " | ".join(f"{name} ({law.what})" for name, law in LAWS.items())
        + ". Default: noilc_box on the mujoco plant in the loop (trial 1 plays the model's own "
        "commands), noilc_wheels on the diffdrive plant in the loop, else dlrp",
    )
    model: str | None = _f(
        None,
        "",
        "learning model of the law: unicycle (eq. 23; dlrp, noilc default) | bicycle (the "
        "kinematics in (v, delta)) | lag (bicycle behind the car's lags, identified from trial "
        "1 unless given; noilc_box default; for noilc_wheels the unicycle behind the wheel "
        "lags); none for p, pd, feedback",
    )
    options: LawOptions = _f(
        None,
        "",
        "[ilc.options] table: the options of the chosen law (keys ilc.options.* below; "
        "default: the law's defaults)",
    )
    gains: str = _f(
        "designed", "", "designed (LMI, this rig) | paper (the printed gains; sectors 1 or 4)"
    )
    sectors: int = _f(
        4,
        "",
        "heading sectors N, each with its own K1, K2",
        bound=Bound(1, MAX_SECTORS, "one LMI design per sector (~0.1 s each)"),
    )
    vertices_per_sector: int | None = _f(
        None,
        "",
        "polytope vertices M per sector (default 4 for N = 1, the paper's, else 1)",
        bound=Bound(1, MAX_VERTICES_PER_SECTOR, "one LMI block per vertex"),
    )
    vertex_angles: tuple[float, ...] | None = _f(
        None,
        "rad",
        "explicit vertex headings instead of vertices_per_sector",
        bound=Bound(0.0, 2 * math.pi, "rad, in [0, 2pi)"),
    )
    lemma: int = _f(
        2,
        "",
        "LMI of the design: 2 (eq. 17) or 3 (slack variables)",
        bound=Bound(2, 3, "the paper's Lemma 2, eq. 17, or Lemma 3", says="must be 2 or 3"),
    )
    schedule_on: str = _f("measured", "", "heading that selects the sector: measured | reference")
    tolerance: float = _f(
        1e-2,
        "",
        "rms_error (m and rad, eq. 3 norm) counted as converged",
        bound=Bound(1e-12, 1e3, "m and rad"),
    )


@dataclass(frozen=True)
class ProtocolConfig:
    kind: str = _f(
        "in_loop",
        "",
        "in_loop (every trial on the plant) | replay (learn on the "
        "kinematic plant, play each learned schedule open loop on mujoco: the "
        "paper's Sec. 6) | both (the two side by side in one summary)",
    )


@dataclass(frozen=True)
class RecordingConfig:
    world_every: int = _f(
        10,
        "",
        "animate the car for trial 1, the last and every Nth",
        bound=Bound(1, 100_000, "trials"),
    )
    process: bool = _f(
        True,
        "",
        "write the recording in a writer process beside the run (false: in the run's own "
        "process, which then waits for it after every trial; --connect always does)",
    )


@dataclass(frozen=True)
class DesignConfig:
    """How ilc.gains = "designed" picks the gains (ilc/objective.py, docs/design_objective.md)."""

    objective: str = _f(
        "contraction",
        "",
        "contraction (the stated objective: worst contraction per trial over the learning "
        "band, no frequency growing, K1 from the decay rate) | centre (the LMI's analytic "
        "centre, the rig's former choice)",
    )
    model: str = _f(
        "auto",
        "",
        "design model: kinematic (the paper's LPV model) | lag (with the car's actuator "
        "lags below) | auto (kinematic on the kinematic plant, lag on mujoco)",
    )
    harmonics: int = _f(
        10,
        "",
        "learning band [w1, H w1], w1 = 2 pi / T: H harmonics",
        bound=Bound(1, 1000, "harmonics of the learning band (a 48-point grid)"),
    )
    decay_per_trial: float = _f(
        1.0,
        "",
        "alpha T: the current-trial loop decays at alpha = this / T (sizes K1)",
        bound=Bound(1e-3, 1e3, "e-folds of the current-trial loop per trial"),
    )
    tau_v: tuple[float, ...] | None = _f(
        None,
        "s",
        "speed lag [lo, hi] (default mujoco: [0.21, 0.26], identified 0.234)",
        bound=Bound(0.0, 10.0, "s: the car's speed lag is about 0.23 s"),
    )
    delay_v: tuple[float, ...] | None = _f(
        None,
        "s",
        "speed delay [lo, hi] (default mujoco: [0, 0.03], identified 0)",
        bound=Bound(0.0, 10.0, "s"),
    )
    tau_delta: tuple[float, ...] | None = _f(
        None,
        "s",
        "steering lag [lo, hi] (default mujoco: [0.02, 0.04], identified 0.026-0.037)",
        bound=Bound(0.0, 10.0, "s: the servo's lag is about 0.03 s"),
    )
    yaw_gain: tuple[float, ...] | None = _f(
        None,
        "",
        "yaw gain [lo, hi] (default mujoco: [0.95, 0.98], identified 0.950-0.977)",
        bound=Bound(1e-3, 10.0, "yaw rate over the kinematic one, about 1"),
    )


#: The MuJoCo JetRacer's lag box for the design (docs/design_objective.md, section 2):
#: step responses through MujocoPlant at 10 ms (bench/identify_lag.py) gave tau_v = 0.234 s
#: and no delay at 0.22..1 m/s, tau_delta = 0.026 s and yaw gain 0.977..0.975 at delta =
#: 0.2 rad, 0.037 s and 0.950 at 0.35 rad. The box adds +-10 % on tau_v and the robot's
#: 30 ms driver latency as delay.
MUJOCO_LAG = {
    "tau_v": (0.21, 0.26),
    "delay_v": (0.0, 0.03),
    "tau_delta": (0.02, 0.04),
    "yaw_gain": (0.95, 0.98),
}
LAG_KEYS = ("tau_v", "delay_v", "tau_delta", "yaw_gain")


@dataclass(frozen=True)
class Scenario:
    """A resolved scenario: every default filled in."""

    name: str = _f("scenario", "", "run name (used for the run directory)")
    seed: int = _f(
        0,
        "",
        "seed of every random draw of the run",
        bound=Bound(0, 2**63 - 1, "numpy's generators take seeds >= 0"),
    )
    allow_infeasible: bool = _f(
        False,
        "",
        "run even when the reference exceeds a limit the "
        "plant enforces (the check's findings are still reported)",
    )
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    initial_input: InitialInputConfig = field(default_factory=InitialInputConfig)
    ilc: ILCConfig = field(default_factory=ILCConfig)
    plant: PlantParams = field(default_factory=PlantParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    measurement: MeasurementParams = field(default_factory=MeasurementParams)
    tyre: TyreParams = field(default_factory=TyreParams)
    payload: Payload = field(default_factory=Payload)
    design: DesignConfig = field(default_factory=DesignConfig)
    source: str = field(default="", metadata={"internal": True})
    base_dir: str = field(default=".", metadata={"internal": True})
    # The table as the user gave it (built-in or file, with the --set overrides), before
    # any default: what a run directory's scenario.toml holds (scenario_file).
    user: dict = field(default_factory=dict, compare=False, metadata={"internal": True})

    def to_dict(self) -> dict[str, Any]:
        """Nested plain dict (TOML/JSON-ready), internal fields left out."""
        return _to_dict(self)


SECTIONS = {
    "reference": ReferenceConfig,
    "initial_input": InitialInputConfig,
    "ilc": ILCConfig,
    "plant": PlantParams,
    "vehicle": VehicleParams,
    "protocol": ProtocolConfig,
    "recording": RecordingConfig,
    "measurement": MeasurementParams,
    "tyre": TyreParams,
    "payload": Payload,
    "design": DesignConfig,
}
# Classes that appear as field types (arrays of tables).
_TABLE_TYPES = {"FrictionPatch": FrictionPatch}

# The built-in scenarios are the TOML files of scenarios/ (scenarios/ellipse_robot.toml, ...),
# read with their `base` by sim/scenario/scenario_files.py; their names, sorted.
BUILTINS: tuple[str, ...] = scenario_files.builtin_names()


def _public_fields(cls) -> list[dataclasses.Field]:
    """The fields of a section that are scenario keys (not internal, not derived)."""
    return [f for f in dataclasses.fields(cls) if f.init and not f.metadata.get("internal")]


def _to_dict(obj) -> Any:
    if dataclasses.is_dataclass(obj):
        out = {}
        for f in _public_fields(type(obj)):
            value = _to_dict(getattr(obj, f.name))
            if value is not None:
                out[f.name] = value
        return out
    if isinstance(obj, tuple):
        return [_to_dict(v) for v in obj]
    return obj


def _coerce(value: Any, tp: str, where: str) -> Any:
    """Check a TOML value against the field's declared type (a string under
    `from __future__ import annotations`)."""
    optional = "None" in tp
    base = tp.replace(" | None", "").strip()
    if value is None and optional:
        return None
    if base == "bool":
        if isinstance(value, bool):
            return value
        raise JetracerError(f"{where} must be true or false, got {value!r}")
    if base == "int":
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise JetracerError(f"{where} must be an integer, got {value!r}")
    if base == "float":
        if isinstance(value, int | float) and not isinstance(value, bool):
            v = float(value)
            if not math.isfinite(v):
                raise JetracerError(f"{where} must be a finite number, got {value!r}")
            return v
        raise JetracerError(f"{where} must be a number, got {value!r}")
    if base == "str":
        if isinstance(value, str):
            return value
        raise JetracerError(f"{where} must be a string, got {value!r}")
    if base == "tuple[float, ...]":
        if isinstance(value, list | tuple):
            return tuple(_coerce(v, "float", f"{where}[{i}]") for i, v in enumerate(value))
        raise JetracerError(f"{where} must be a list of numbers, got {value!r}")
    if base == "tuple[int, ...]":
        if isinstance(value, list | tuple):
            return tuple(_coerce(v, "int", f"{where}[{i}]") for i, v in enumerate(value))
        raise JetracerError(f"{where} must be a list of integers, got {value!r}")
    if base == "Matrix":  # ilc.laws.Matrix: rows of numbers; the law checks the shape
        if isinstance(value, list | tuple) and all(isinstance(r, list | tuple) for r in value):
            return tuple(
                _coerce(r, "tuple[float, ...]", f"{where}[{i}]") for i, r in enumerate(value)
            )
        return value  # the law's options name the expected shape
    if base == "CarParams":  # [plant.car]; a car file's path is read by `parse` (_car_file)
        if isinstance(value, dict):
            return _build(CarParams, value, where)
        raise JetracerError(
            f"{where} must be a table of car keys or a car file's path, got {value!r}"
        )
    if base.startswith("tuple[") and base.endswith(", ...]") and base[6:-6] in _TABLE_TYPES:
        cls = _TABLE_TYPES[base[6:-6]]
        if isinstance(value, list | tuple):
            return tuple(_build(cls, v, f"{where}[{i}]") for i, v in enumerate(value))
        raise JetracerError(f"{where} must be an array of tables [[...]], got {value!r}")
    raise AssertionError(f"unhandled field type {tp}")  # a bug, not user input


def _build(cls, table: Any, where: str):
    """The section dataclass `cls` from a TOML table: unknown keys, missing required keys
    and wrong types are errors naming the key; the values are checked by the class."""
    if isinstance(table, cls):
        return table
    if not isinstance(table, dict):
        raise JetracerError(f"[{where}] must be a table, got {table!r}")
    fields = {f.name: f for f in _public_fields(cls)}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise JetracerError(
            f"unknown key '{where}.{unknown[0]}'; allowed in [{where}]: {', '.join(fields)}"
        )
    kwargs = {}
    for name, f in fields.items():
        if name in table:
            kwargs[name] = _coerce(table[name], str(f.type), f"{where}.{name}")
            check_bound(f"{where}.{name}", kwargs[name], f.metadata.get("bound"))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise JetracerError(f"missing key '{where}.{name}'")
    return cls(**kwargs)


def _default_law(ilc: ILCConfig, plant: PlantParams, protocol: ProtocolConfig) -> ILCConfig:
    """ilc.law when not given: the paper's dlrp, except where it cannot learn, which the
    robot's entry says (sim.robots.Robot.in_loop_law: noilc_box for the MuJoCo car in the
    loop; docs/learning_at_speed.md)."""
    if ilc.law is not None:
        return ilc
    in_loop = protocol.kind == "in_loop"
    return dataclasses.replace(ilc, law=robot(plant.kind).in_loop_law if in_loop else "dlrp")


def _law_options(raw: dict[str, Any], law: str) -> Any:
    """The options dataclass of `law` from the raw [ilc.options] table and the old
    [learning] table (the dlrp law's options before they moved to [ilc.options])."""
    if law not in LAW_NAMES:
        raise JetracerError(f"ilc.law '{law}' is unknown; use one of {', '.join(LAW_NAMES)}")
    table = raw.get("ilc", {}).get("options")
    legacy = raw.get("learning")
    if legacy is not None:
        if law != "dlrp":
            raise JetracerError(
                f"[learning] holds options of the dlrp law; law '{law}' takes its options in "
                "[ilc.options]"
            )
        if not isinstance(legacy, dict):
            raise JetracerError(f"[learning] must be a table, got {legacy!r}")
        if table is None:
            table = legacy
        elif isinstance(table, dict):
            for key in sorted(set(table) & set(legacy)):
                if table[key] != legacy[key]:
                    raise JetracerError(
                        f"ilc.options.{key} and learning.{key} (its old spelling) disagree; "
                        "give it once, as ilc.options." + key
                    )
            table = {**legacy, **table}
    where = "ilc.options"
    if table is None:
        return law_options(law)
    if isinstance(table, LAW_OPTIONS[law]):
        return table
    if not isinstance(table, dict):
        raise JetracerError(f"[{where}] must be a table, got {table!r}")
    keys = [f.name for f in _public_fields(LAW_OPTIONS[law])]
    unknown = sorted(set(table) - set(keys))
    if unknown:
        raise JetracerError(
            f"unknown key '{where}.{unknown[0]}': not an option of law '{law}' (its options: "
            f"{', '.join(keys)})"
        )
    return _build(LAW_OPTIONS[law], table, where)


def parse(raw: dict[str, Any], source: str = "<dict>", base_dir: str = ".") -> Scenario:
    """Strictly validate a raw scenario table and resolve every default."""
    if not isinstance(raw, dict):
        raise JetracerError(f"{source}: a scenario must be a TOML table")
    top = {f.name for f in dataclasses.fields(Scenario) if not f.metadata.get("internal")}
    unknown = sorted(set(raw) - top - {"learning"})
    if unknown:
        raise JetracerError(
            f"{source}: unknown key '{unknown[0]}'; allowed: {', '.join(sorted(top))}"
        )
    try:
        kwargs: dict[str, Any] = {}
        for key in ("name", "seed", "allow_infeasible"):
            if key in raw:
                f = next(f for f in dataclasses.fields(Scenario) if f.name == key)
                kwargs[key] = _coerce(raw[key], str(f.type), key)
                check_bound(key, kwargs[key], f.metadata.get("bound"))
        for key, cls in SECTIONS.items():
            table = raw.get(key, {})
            if key == "ilc" and isinstance(table, dict):
                table = {k: v for k, v in table.items() if k != "options"}
            if key == "plant" and isinstance(table, dict) and isinstance(table.get("car"), str):
                table = {**table, "car": read_car_file(table["car"], base_dir)}
            kwargs[key] = _build(cls, table, key)
        ilc = _default_law(kwargs["ilc"], kwargs["plant"], kwargs["protocol"])
        kwargs["ilc"] = dataclasses.replace(ilc, options=_law_options(raw, ilc.law))
        return resolve(Scenario(**kwargs, source=source, base_dir=base_dir, user=_deep_copy(raw)))
    except JetracerError as exc:
        raise JetracerError(f"{source}: {exc}") from None


def resolve(s: Scenario) -> Scenario:
    """Fill the defaults that depend on other keys and check what relates two sections;
    returns a new Scenario. (Each section checks its own values when it is made.)"""
    rep = dataclasses.replace
    bounds.check_name(s.name, "name")
    ref = s.reference
    if ref.kind not in REFERENCE_PARAMS:
        raise JetracerError(
            f"reference.kind '{ref.kind}' is unknown; use one of {', '.join(REFERENCE_PARAMS)}"
        )
    allowed = REFERENCE_PARAMS[ref.kind]
    for key in ("a", "b", "alpha_deg", "delta", "file"):
        if getattr(ref, key) is not None and key not in allowed:
            raise JetracerError(f"reference.{key} does not apply to kind '{ref.kind}'")
    filled = {
        k: (getattr(ref, k) if getattr(ref, k) is not None else v) for k, v in allowed.items()
    }
    if ref.kind == "waypoints" and filled["file"] is None:
        raise JetracerError("reference.file is required for kind 'waypoints'")
    if filled.get("duration") is not None and not filled["duration"] > 0:
        raise JetracerError(f"reference.duration must be > 0 s, got {filled['duration']}")
    ref = rep(ref, **filled)
    if not (math.isfinite(ref.run_up) and ref.run_up >= 0):
        raise JetracerError(f"reference.run_up must be a number >= 0 s, got {ref.run_up}")

    ilc = s.ilc
    if ilc.trials < 1:
        raise JetracerError(f"ilc.trials must be >= 1, got {ilc.trials}")
    if ilc.sectors < 1:
        raise JetracerError(f"ilc.sectors must be >= 1, got {ilc.sectors}")
    if ilc.lemma not in (2, 3):
        raise JetracerError(f"ilc.lemma must be 2 or 3, got {ilc.lemma}")
    if ilc.gains not in ("designed", "paper"):
        raise JetracerError(f"ilc.gains must be 'designed' or 'paper', got '{ilc.gains}'")
    if ilc.gains == "paper" and ilc.sectors not in (1, 4):
        raise JetracerError("ilc.gains = 'paper' exists only for sectors = 1 or 4")
    if ilc.schedule_on not in ("measured", "reference"):
        raise JetracerError(
            f"ilc.schedule_on must be 'measured' or 'reference', got '{ilc.schedule_on}'"
        )
    ilc = _default_law(ilc, s.plant, s.protocol)
    if ilc.law not in LAW_NAMES:
        raise JetracerError(f"ilc.law '{ilc.law}' is unknown; use one of {', '.join(LAW_NAMES)}")
    ilc = rep(ilc, model=law_model(ilc.law, ilc.model))
    ilc = rep(ilc, options=law_options(ilc.law, ilc.options))
    if not ilc.tolerance > 0:
        raise JetracerError(f"ilc.tolerance must be > 0, got {ilc.tolerance}")
    # the heading sectors, checked (ilc.sectors.make_partition) before any LMI is solved
    angles = list(ilc.vertex_angles) if ilc.vertex_angles else None
    make_partition(ilc.sectors, ilc.vertices_per_sector, angles)
    if ilc.vertices_per_sector is None and ilc.vertex_angles is None:
        ilc = rep(ilc, vertices_per_sector=default_vertices_per_sector(ilc.sectors))

    plant = s.plant
    ref, init = _resolve_initial_input(ref, s.initial_input, s.base_dir)
    samples = bounds.check_run_size(ilc.trials, ref.duration, plant.control_period, ref.run_up)
    trial = ref.duration + ref.run_up  # s, what a trial lasts (the run-up comes first)

    if s.protocol.kind not in ("in_loop", "replay", "both"):
        raise JetracerError(
            f"protocol.kind must be in_loop, replay or both, got '{s.protocol.kind}'"
        )
    if s.protocol.kind != "in_loop" and not robot(plant.kind).dynamics:
        targets = kinds_where(lambda r: r.dynamics, quote=False)
        raise JetracerError(
            f"protocol.kind = '{s.protocol.kind}' replays on the {targets} plant: set "
            f"plant.kind = {kinds_where(lambda r: r.dynamics)} (the kinematic plant is the "
            "learner)"
        )
    if plant.start == "rolling" and s.protocol.kind != "in_loop":
        raise JetracerError(
            "plant.start = 'rolling' applies to protocol.kind = 'in_loop' (a replay plays "
            "the learned schedule from rest, as the real car)"
        )
    if s.recording.world_every < 1:
        raise JetracerError(f"recording.world_every must be >= 1, got {s.recording.world_every}")
    if isinstance(ilc.options, LearningOptions):
        _check_learning(ilc.options, plant, trial)
    bounds.check_lifted_size(ilc.law, samples)
    _check_lag_options(ilc, samples, plant.control_period)
    lead = getattr(ilc.options, "lead", 0)  # laws p and pd: the error read `lead` samples on
    if lead >= samples:
        raise JetracerError(
            f"ilc.options.lead must be fewer samples than the trial has ({samples}), got "
            f"{lead}: the update reads the error that many samples ahead"
        )
    for key, value in (
        ("ilc.options.phase_lead", ilc.options.phase_lead if ilc.law == "dlrp" else 0.0),
        ("measurement.latency", s.measurement.latency if s.measurement.enabled else 0.0),
        ("measurement.period", s.measurement.period if s.measurement.enabled else 0.0),
    ):
        if not value < trial:
            raise JetracerError(
                f"{key} must be shorter than the trial ({trial:.4g} s), got {value}"
            )
    _check_measurement(s.measurement, plant)
    _check_tyre_payload(s.tyre, s.payload, plant)
    design = _resolve_design(s.design, plant)
    if LAWS[ilc.law].gains and ilc.gains == "designed" and design.model == "lag":
        slowest = max(design.tau_v[1] + design.delay_v[1], design.tau_delta[1])
        bounds.check_lag_samples("design", slowest, design.delay_v[1], plant.control_period)
    return rep(s, reference=ref, initial_input=init, ilc=ilc, design=design)


def _resolve_design(dc: DesignConfig, plant: PlantParams) -> DesignConfig:
    """Check [design] and fill the model and the lag box (the robot's, sim.robots: MUJOCO_LAG
    on mujoco, none on the kinematic plant) so that the resolved scenario states the design
    model in full."""
    if dc.objective not in ("contraction", "centre"):
        raise JetracerError(
            f"design.objective must be 'contraction' or 'centre', got '{dc.objective}'"
        )
    if dc.model not in ("auto", "kinematic", "lag"):
        raise JetracerError(f"design.model must be auto, kinematic or lag, got '{dc.model}'")
    if dc.harmonics < 1:
        raise JetracerError(f"design.harmonics must be >= 1, got {dc.harmonics}")
    if not dc.decay_per_trial > 0:
        raise JetracerError(f"design.decay_per_trial must be > 0, got {dc.decay_per_trial}")
    model = dc.model
    if model == "auto":
        model = robot(plant.kind).design_model
    kin = {"tau_v": (0.0, 0.0), "delay_v": (0.0, 0.0), "tau_delta": (0.0, 0.0)}
    kin["yaw_gain"] = (1.0, 1.0)
    base = (dict(robot(plant.kind).design_lags) or MUJOCO_LAG) if model == "lag" else kin
    filled = {}
    for key in LAG_KEYS:
        value = getattr(dc, key)
        if value is None:
            filled[key] = tuple(base[key])
            continue
        if len(value) == 1:
            value = (value[0], value[0])
        if model == "kinematic" and tuple(value) != kin[key]:
            raise JetracerError(f"design.{key} applies to design.model = 'lag'")
        if len(value) != 2 or not value[0] <= value[1]:
            raise JetracerError(f"design.{key} must be [lo, hi] with lo <= hi, got {list(value)}")
        low = value[0] > 0 if key == "yaw_gain" else value[0] >= 0
        if not low:
            bound = "> 0" if key == "yaw_gain" else ">= 0"
            raise JetracerError(f"design.{key} must be {bound}, got {list(value)}")
        filled[key] = tuple(value)
    return dataclasses.replace(dc, model=model, **filled)


def _check_learning(lo: LearningOptions, plant: PlantParams, trial: float) -> None:
    check_q_filter_cutoff(lo.q_filter_cutoff_hz, plant.control_period)
    if lo.start_window is not None and not lo.start_window < trial:
        raise JetracerError(
            f"ilc.options.start_window must be shorter than the trial ({trial:.4g} s), "
            f"got {lo.start_window}"
        )


def _check_lag_options(ilc: ILCConfig, samples: int, dt: float) -> None:
    """The lag model of a law (ilc.model = 'lag', ilc.laws._lag_model) against the trial of
    `samples` samples every dt s."""
    check_lag_options(ilc.law, ilc.model, ilc.options, samples)  # ilc.laws: identify
    if ilc.model != "lag":
        return
    opts = ilc.options
    delay = getattr(opts, "delay_v", None)
    if delay is not None and math.floor(delay / dt + 1e-9) > samples - 2:
        # a speed command acts delay_v later (ilc.lag.LagModel.delay_split): a delay that
        # reaches the trial's last sample leaves no command that moves the car in the trial
        # (the lifted model's speed columns all zero, its normal matrix singular)
        last = (samples - 1) * dt
        raise JetracerError(
            f"ilc.options.delay_v must be shorter than the trial's last sample ({last:.4g} s): "
            f"the car takes a speed command delay_v later; got {delay}"
        )
    if delay is not None:
        bounds.check_lag_samples("ilc.options", 0.0, delay, dt)


def _check_measurement(mc: MeasurementParams, plant: PlantParams) -> None:
    if mc.kind != "rendered":
        for key in ("camera_height", "image_width", "image_height", "marker_size"):
            if getattr(mc, key) != getattr(MeasurementParams, key):
                raise JetracerError(
                    f"measurement.{key} applies to measurement.kind = 'rendered' (the camera "
                    "that renders frames): set that kind too, or leave the key out"
                )
    elif mc.theta != "wrapped":
        raise JetracerError(
            "measurement.kind = 'rendered' reports theta as the ArUco logger does, wrapped: "
            "leave measurement.theta at 'wrapped'"
        )
    if not mc.enabled:
        return
    check_frame_period(mc.period, plant.control_period)
    if plant.integrator != "fixed":  # (a kind with one integrator runs it: sim.robots.params)
        raise JetracerError(
            "measurement.enabled needs the sampled loop: set plant.integrator = 'fixed' "
            "(rk45 evaluates the law on the exact state inside the solver)"
        )


def _check_tyre_payload(tc: TyreParams, pc: Payload, plant: PlantParams) -> None:
    sections = robot(plant.kind).sections  # sim/robots: the sections this kind takes
    given = (("tyre", "tyre.model", tc.model != "native"), ("payload", "payload", pc.mass > 0))
    for section, name, set_ in given:
        if set_ and section not in sections:
            raise JetracerError(
                f"{name} applies to the {section_owners(section, quote=False)} plant: set "
                f"plant.kind = {section_owners(section)}"
            )


def _resolve_initial_input(ref: ReferenceConfig, init: InitialInputConfig, base_dir: str):
    """Make the waypoint path absolute and fill trial 1's input (docs/theory.md §7: the
    paper's v = omega = 1 at T = 2 pi, scaled as 2 pi / T when the path is driven in T)."""
    if ref.kind == "waypoints":
        path = Path(ref.file)
        if not path.is_absolute():
            path = Path(base_dir) / path
        ref = dataclasses.replace(ref, file=str(path.resolve()))
    if init.from_reference:
        if init.v is not None or init.omega is not None or init.omega_flip_at is not None:
            raise JetracerError("initial_input.from_reference excludes v, omega, omega_flip_at")
        return ref, init
    rate = None
    if ref.kind in ("ellipse", "lissajous"):
        rate = TWO_PI / ref.duration
        v_default, w_default = rate, rate
    else:
        from sim.scenario.references import build_reference, path_length

        built = build_reference(ref)
        v_default, w_default = path_length(built) / built.duration, 0.0
        ref = dataclasses.replace(ref, duration=built.duration)
    flip = init.omega_flip_at
    if flip is None and ref.kind == "lissajous":
        flip = ref.duration / 2
    init = dataclasses.replace(
        init,
        v=v_default if init.v is None else init.v,
        omega=w_default if init.omega is None else init.omega,
        omega_flip_at=flip,
    )
    if flip is not None and not 0 <= flip <= ref.duration:
        raise JetracerError(
            f"initial_input.omega_flip_at must lie in [0, {ref.duration:.4g}] s, got {flip}"
        )
    return ref, init


def load(source: str, overrides: dict[str, Any] | None = None) -> Scenario:
    """A built-in name or a TOML path (its `base` chain merged in: sim/scenario/scenario_files.py),
    with optional dotted-key overrides applied to the raw table before validation (e.g.
    {"plant.kind": "mujoco", "ilc.trials": 5})."""
    raw, origin, base = scenario_files.read(source, PATH_KEYS)
    for key, value in (overrides or {}).items():
        if key.startswith("learning."):  # the old spelling of the dlrp law's options
            key = "ilc.options." + key.removeprefix("learning.")
        set_dotted(raw, key, value)
    return parse(raw, origin, base)


def read_car_file(path: str, base_dir: str = ".") -> dict[str, Any]:
    """The table of a car file (plant.car = "car.toml": the plant.car.* keys at its top
    level, e.g. `chassis_mass = 1.35`), its path taken from the scenario's folder; the keys
    are checked as [plant.car]'s are."""
    p = Path(path)
    if not p.is_absolute():
        p = Path(base_dir) / p
    if not p.is_file():
        raise JetracerError(f"plant.car: car file {p} not found (a TOML file of plant.car keys)")
    try:
        table = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise JetracerError(f"plant.car: car file {p} is not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise JetracerError(f"plant.car: car file {p} cannot be read: {exc}") from None
    keys = [f.name for f in _public_fields(CarParams)]
    unknown = sorted(set(table) - set(keys))
    if unknown:
        raise JetracerError(
            f"car file {p}: unknown key '{unknown[0]}'; a car file holds {', '.join(keys)}"
        )
    return table


def set_dotted(raw: dict[str, Any], key: str, value: Any) -> None:
    """raw["a"]["b"] = value for key "a.b" (tables created as needed)."""
    parts = key.split(".")
    node = raw
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise JetracerError(f"cannot set '{key}': '{p}' is not a table")
    node[parts[-1]] = value


def parse_assignment(text: str) -> tuple[str, Any]:
    """'plant.friction=0.5' -> ("plant.friction", 0.5); the value is read as TOML, and a
    bare word that is not valid TOML is taken as a string."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise JetracerError(f"--set takes KEY=VALUE, got '{text}'")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key, parsed


def _deep_copy(d):
    if isinstance(d, dict):
        return {k: _deep_copy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deep_copy(v) for v in d]
    return d


def to_toml(data: dict[str, Any]) -> str:
    """Write a resolved scenario dict as TOML (scalars, lists of numbers, tables, arrays of
    tables: all the schema uses)."""
    lines: list[str] = []

    def scalar(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(v)

    def emit(table: dict, prefix: str) -> None:
        subs = []
        for k, v in table.items():
            if isinstance(v, dict):
                subs.append((k, v))
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                subs.append((k, v))
            else:
                lines.append(f"{k} = {scalar(v)}")
        for k, v in subs:
            name = f"{prefix}{k}"
            if isinstance(v, dict):
                lines.extend(["", f"[{name}]"])
                emit(v, name + ".")
            else:
                for item in v:
                    lines.extend(["", f"[[{name}]]"])
                    emit(item, name + ".")

    emit(data, "")
    return "\n".join(lines) + "\n"


# Keys holding file paths, taken relative to the scenario's folder: absolute in a run
# directory's scenario.toml, so the copy runs from there too.
PATH_KEYS = (("reference", "file"), ("plant", "model"), ("plant", "car"))


def scenario_file(s: Scenario) -> str:
    """The scenario.toml of a run directory: the keys the user set (the built-in's or the
    file's, with the --set overrides; paths made absolute), which a user can edit and run
    again, then every resolved value as a comment. Defaults that follow from other keys
    (trial 1's speed from reference.duration, ...) are not written as if set, so they
    follow an edit; no empty array blocks appending a [[plant.patches]] table."""
    user = _deep_copy(s.user)
    for section, key in PATH_KEYS:
        table = user.get(section)
        if isinstance(table, dict) and isinstance(table.get(key), str):
            path = Path(table[key])
            table[key] = str(path if path.is_absolute() else (Path(s.base_dir) / path).resolve())
    for table in user.values():
        if isinstance(table, dict):
            for key in [k for k, v in table.items() if v == []]:
                del table[key]  # an empty list means the default; [] would block [[key]]
    origin = s.source or "a scenario table"
    head = [
        f"# The scenario of this run as it was set ({origin}, with any --set overrides).",
        "# Edit it and run it again: jetracer-ilc run scenario.toml --out OTHER_DIR",
        "# Keys not set here take their defaults; the values this run resolved them to are",
        '# listed as comments at the end (summary.json "config" holds the same).',
        "",
    ]
    resolved = to_toml(s.to_dict()).rstrip("\n").splitlines()
    tail = ["", "# ---- resolved for this run (comments, not read) ----"]
    tail += [f"# {line}" if line else "#" for line in resolved]
    return "\n".join(head) + to_toml(user) + "\n".join(tail) + "\n"


def bounds_table() -> dict[str, Bound]:
    """{dotted scenario key: its physical Bound} for every key that declares one (on its
    field, ilc.fields.param); a [[plant.patches]] key is written plant.patches[].key."""
    out: dict[str, Bound] = {}

    def walk(prefix: str, cls) -> None:
        for g in _public_fields(cls):
            if "bound" in g.metadata:
                out[f"{prefix}{g.name}"] = g.metadata["bound"]

    walk("", Scenario)
    for name, cls in SECTIONS.items():
        walk(f"{name}.", cls)
    walk("plant.patches[].", FrictionPatch)
    walk("plant.car.", CarParams)
    for cls in dict.fromkeys(LAW_OPTIONS.values()):
        walk("ilc.options.", cls)
    return out


def key_table() -> list[tuple[str, str, str, str]]:
    """(key, default, unit, meaning) for every scenario key, for the README."""

    def rows_of(prefix: str, cls, required: str | None = None) -> list[tuple[str, ...]]:
        out = []
        for g in _public_fields(cls):
            if g.default is not dataclasses.MISSING:
                d = repr(g.default)
            else:
                d = required or ""
            out.append((f"{prefix}{g.name}", d, g.metadata["unit"], g.metadata["doc"]))
        return out

    rows = []
    for f in dataclasses.fields(Scenario):
        if f.metadata.get("internal"):
            continue
        if f.name in SECTIONS:
            rows += rows_of(f"{f.name}.", SECTIONS[f.name])
        else:
            rows.append((f.name, repr(f.default), f.metadata["unit"], f.metadata["doc"]))
    rows += rows_of("plant.patches[].", FrictionPatch, "required")
    rows += rows_of("plant.car.", CarParams)
    for law, cls in LAW_OPTIONS.items():
        for key, d, unit, doc in rows_of("ilc.options.", cls):
            rows.append((key, d, unit, f"law {law}: {doc}"))
    return rows


def key_table_markdown() -> str:
    """The key table as markdown (the README's scenario-key section)."""

    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    lines = ["| key | default | unit | meaning |", "|---|---|---|---|"]
    for key, default, unit, doc in key_table():
        default = "see meaning" if default == "None" else cell(default)
        lines.append(f"| `{key}` | {default} | {unit} | {cell(doc)} |")
    return "\n".join(lines)
