"""The runtime parameters of the plants, written once: each dataclass is both what a plant
is built from and a section of the scenario file (sim/scenario/config.py reads these fields: their
types, defaults, units and meanings; `jetracer-ilc run --keys` lists them).

    [plant]        PlantParams     (kinematic and mujoco; [[plant.patches]]: FrictionPatch;
                                    [plant.car] or plant.car = "car.toml": CarParams)
    [tyre]         TyreParams      (mujoco)
    [payload]      Payload         (mujoco)
    [measurement]  MeasurementParams
    [vehicle]      sim.robots.vehicle.VehicleParams

Each checks its own values in __post_init__ (ranges declared on the fields, ilc.fields);
checks that relate two sections (a Q-filter cutoff below the plant's Nyquist frequency, a
camera period no shorter than the control period, a payload only on the MuJoCo car) are in
sim/scenario/config.resolve. No mujoco import here: the CLI reads scenarios without loading MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ilc.errors import JetracerError
from ilc.fields import SHORTER_THAN_TRIAL, Bound, check_ranges, param
from sim.robots import COMMON_KEYS, key_owners, kinds, robot

# The car ships inside the package (sim/models/, package data), found through importlib.resources
# so a wheel install runs it; an installed package is a directory, so this is a real file.
DEFAULT_MODEL_PATH = Path(str(resources.files("sim") / "models" / "jetracer.xml"))
# the plant kinds and what each takes: sim/robots (the registry)
PLANT_KINDS = kinds()
TYRE_MODELS = ("native", "dugoff")
THETA_REPORTS = ("wrapped", "continuous")  # measurement.theta
#: measurement.kind: the pose plus seeded noise, or the ArUco detector on rendered frames
MEASUREMENT_KINDS = ("model", "rendered")
# Physical bounds shared by several keys (ilc.fields.Bound)
_MU = Bound(1e-3, 10.0, "sliding friction: ice is about 0.05, rubber on grip tape about 1.5")
_XY = Bound(-1e4, 1e4, "m: the MuJoCo floor is 20 m wide")


@dataclass(frozen=True)
class FrictionPatch:
    """An axis-aligned rectangle of the floor with its own sliding friction (a wet patch)."""

    x_min: float = param(MISSING, "m", "patch rectangle, world frame", bound=_XY)
    x_max: float = param(MISSING, "m", "patch rectangle, world frame", bound=_XY)
    y_min: float = param(MISSING, "m", "patch rectangle, world frame", bound=_XY)
    y_max: float = param(MISSING, "m", "patch rectangle, world frame", bound=_XY)
    friction: float = param(MISSING, "", "sliding friction inside the patch", gt=0.0, bound=_MU)
    trials: tuple[int, ...] | None = param(
        None,
        "",
        "trials (1-based) in which the patch lies on the floor (default all): a patch that "
        "moves is several patches with different trials",
        bound=Bound(1, 10_000, "trial numbers"),
    )

    def __post_init__(self) -> None:
        for name in ("x_min", "x_max", "y_min", "y_max", "friction"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise JetracerError(f"plant.patches {name} must be a number, got {value!r}")
        check_ranges(self, "plant.patches")
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise JetracerError(f"plant.patches needs x_min < x_max and y_min < y_max, got {self}")
        if self.trials is not None:
            if isinstance(self.trials, str) or not all(
                isinstance(k, int) and not isinstance(k, bool) and k >= 1 for k in self.trials
            ):
                raise JetracerError(
                    f"plant.patches trials must be trial numbers >= 1, got {self.trials!r}"
                )
            object.__setattr__(self, "trials", tuple(self.trials))

    def active(self, trial: int) -> bool:
        """Whether the patch lies on the floor in trial `trial` (a patch that moves between
        trials is several patches with disjoint trial lists)."""
        return self.trials is None or trial in self.trials

    def contains(self, x: float, y: float) -> bool:
        """Whether the point (x, y) (m) lies on the patch (edges included)."""
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max

    def edge_distance(self, x: float, y: float) -> float:
        """m, a lower bound on the distance from (x, y) to the patch edge (inside or out)."""
        dx = max(self.x_min - x, x - self.x_max)
        dy = max(self.y_min - y, y - self.y_max)
        if dx <= 0 and dy <= 0:
            return min(-dx, -dy)
        return max(dx, dy)


def _as_patch(item: object) -> FrictionPatch:
    if isinstance(item, FrictionPatch):
        return item
    if isinstance(item, Mapping):
        keys = {f.name for f in dataclasses.fields(FrictionPatch)}
        required = keys - {"trials"}
        unknown, missing = set(item) - keys, required - set(item)
        if unknown or missing:
            raise JetracerError(
                f"friction patch keys are {sorted(keys)}; unknown {sorted(unknown)}, "
                f"missing {sorted(missing)}"
            )
        return FrictionPatch(**item)
    raise JetracerError(f"friction patch must be a table of x_min..friction, got {item!r}")


@dataclass(frozen=True)
class CarParams:
    """The car's physical parameters, applied to the MJCF when the MuJoCo plant loads it
    (sim/robots/jetracer/plant.apply_car, through mujoco.MjSpec); mujoco. Every key left out keeps
    the
    model file's value (the numbers in brackets: sim/models/jetracer.xml, its header and
    comments give their sources). Lags (docs/scenarios.md, "The car"): speed lag
    tau_v ~ m r^2 / (2 motor_kv) with m the whole car (1.2 kg), steering lag
    tau_delta ~ servo_damping / servo_kp; `jetracer-ilc validate-model` measures both."""

    chassis_mass: float | None = param(
        None,
        "kg",
        "mass of body 'chassis' (1.0; the wheels and knuckles add 0.2); its inertia scales "
        "with it. tau_v grows with the whole car's mass",
        gt=0.0,
        bound=Bound(0.05, 50.0, "kg: the car weighs about 1.2 kg"),
    )
    chassis_com_x: float | None = param(
        None,
        "m",
        "chassis centre of mass ahead of mid-wheelbase, chassis frame (-0.021; rear axle at "
        "-0.075): the axle loads, so the grip at the limit",
        gt=-math.inf,
        bound=Bound(-0.5, 0.5, "m from mid-wheelbase: on the car"),
    )
    chassis_com_y: float | None = param(
        None,
        "m",
        "chassis centre of mass left of the centre line (0.0)",
        gt=-math.inf,
        bound=Bound(-0.5, 0.5, "m: on the car"),
    )
    chassis_com_z: float | None = param(
        None,
        "m",
        "chassis centre of mass above the wheel centres (0.036): load transfer, roll-over",
        gt=-math.inf,
        bound=Bound(-0.5, 0.5, "m: on the car"),
    )
    motor_kv: float | None = param(
        None,
        "N m s/rad",
        "velocity gain of each rear DC motor, wheel torque per rad/s of speed error (0.003): "
        "tau_v ~ m r^2 / (2 motor_kv)",
        gt=0.0,
        bound=Bound(1e-6, 10.0, "N m s/rad: the car's motor has 0.003"),
    )
    motor_torque: float | None = param(
        None,
        "N m",
        "torque limit of each rear motor (0.15): launch and braking acceleration",
        gt=0.0,
        bound=Bound(1e-5, 100.0, "N m: the car's motor has 0.15"),
    )
    servo_kp: float | None = param(
        None,
        "N m/rad",
        "stiffness of each steering servo (2.0): tau_delta ~ servo_damping / servo_kp",
        gt=0.0,
        bound=Bound(1e-4, 1e4, "N m/rad: the car's servo has 2"),
    )
    servo_damping: float | None = param(
        None,
        "N m s/rad",
        "damping of each steering knuckle (0.032): tau_delta ~ servo_damping / servo_kp",
        ge=0.0,
        bound=Bound(0.0, 100.0, "N m s/rad: the car's knuckle has 0.032"),
    )
    servo_torque: float | None = param(
        None,
        "N m",
        "torque limit of each steering servo (0.28): slew rate servo_torque / servo_damping",
        gt=0.0,
        bound=Bound(1e-5, 100.0, "N m: the car's servo has 0.28"),
    )
    steering_trim: float | None = param(
        None,
        "rad",
        "offset added to each front wheel's commanded angle, as a hobby servo's trim (0.0): "
        "the car drives a curve on a straight command",
        gt=-math.inf,
        bound=Bound(-0.2, 0.2, "rad: 11 deg, a servo horn one spline off"),
    )
    wheel_radius: float | None = param(
        None,
        "m",
        "rolling radius of the four tyres (0.033). The drive converts speed commands with "
        "the model file's radius, as the car's firmware does, so a larger tyre is a speed "
        "gain r / 0.033; tau_v grows with r^2",
        gt=0.0,
        bound=Bound(0.005, 0.5, "m: the car's tyres have 0.033"),
    )
    tyre_friction: float | None = param(
        None,
        "",
        "grip of the tyres relative to the model's: the contact's sliding friction is this x "
        "the floor's mu (plant.friction, its per-trial values, the patches) (1.0)",
        gt=0.0,
        bound=Bound(1e-3, 10.0, "1: rubber on grip tape is about 1.5 x a dry floor"),
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise JetracerError(f"plant.car.{f.name} must be a number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        check_ranges(self, "plant.car")

    @property
    def given(self) -> dict[str, float]:
        """{key: value} of the keys set (the others keep the model file's values)."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) is not None
        }


def _as_car(item: object) -> CarParams | None:
    if item is None or isinstance(item, CarParams):
        return item
    if isinstance(item, Mapping):
        keys = [f.name for f in dataclasses.fields(CarParams)]
        unknown = sorted(set(item) - set(keys))
        if unknown:
            raise JetracerError(
                f"unknown key 'plant.car.{unknown[0]}'; allowed in [plant.car]: {', '.join(keys)}"
            )
        return CarParams(**item)
    raise JetracerError(
        f"plant.car must be a table of car keys or the path of a car file, got {item!r}"
    )


def _plants(key: str) -> str:
    """'mujoco plant' or 'a or b plants': the kinds a [plant] key applies to, for a message."""
    owners = key_owners(key, quote=False)
    return f"{owners} plants" if " or " in owners else f"{owners} plant"


@dataclass(frozen=True)
class PlantParams:
    """The plant: which one, its loop period and its floor. Fields marked kinematic or
    mujoco apply to that plant only (its entry in sim/robots declares them; another kind
    refuses them); the defaults that depend on the kind (control_period, limits,
    integrator) are filled here, once, from that entry."""

    kind: str = param("kinematic", "", " | ".join(PLANT_KINDS), choices=PLANT_KINDS)
    control_period: float | None = param(
        None,
        "s",
        "sample and hold period (default 0.02 kinematic, 0.06 mujoco: the robot's loop); "
        "mujoco: a whole number of the model's 2 ms timesteps",
        gt=0.0,
        bound=Bound(1e-4, 1.0, "s: the robot's loop is 60 ms"),
    )
    integrator: str = param(
        "rk45",
        "",
        "kinematic only: rk45 (law inside the solver, the paper's ode45) | fixed (input held "
        "per period)",
        choices=("rk45", "fixed"),
    )
    limits: bool | None = param(
        None,
        "",
        "kinematic only: apply steering and speed limits (default false: the paper's "
        "unicycle). MuJoCo always has them",
    )
    friction: float = param(
        1.0,
        "",
        "floor sliding friction mu (also the mu g lateral check)",
        gt=0.0,
        bound=_MU,
    )
    friction_per_trial: tuple[float, ...] | None = param(
        None,
        "",
        "mu of trial k = entry k (the last repeats); mujoco, diffdrive",
        bound=_MU,
    )
    friction_random: tuple[float, ...] | None = param(
        None,
        "",
        "[low, high]: the floor mu of every trial drawn from U(low, high), seeded by `seed` "
        "(friction that changes between trials); mujoco, diffdrive",
        bound=_MU,
    )
    model: str | None = param(
        None,
        "",
        "MJCF file (default sim/models/jetracer.xml; diffdrive: "
        "sim/robots/diffdrive/diffdrive.xml); mujoco, diffdrive",
    )
    start: str = param(
        "rest",
        "",
        "rest (every trial starts standing, as the real car) | rolling (on the reference's "
        "start pose with its speed, yaw rate, steering and wheel spins; simulator only)",
        choices=("rest", "rolling"),
    )
    patches: tuple[FrictionPatch, ...] = param(
        (), "", "[[plant.patches]] tables: floor regions with their own friction; mujoco"
    )
    car: CarParams | None = param(
        None,
        "",
        "[plant.car] table (keys plant.car.* below) or the path of a car file holding them "
        "(relative to the scenario file): the car's physical parameters; mujoco",
    )
    # RK45 solver settings of the kinematic plant (Python API only, not scenario keys)
    rtol: float = param(
        1e-8, "", "RK45 relative tolerance (MATLAB ode45's default is 1e-3)", internal=True
    )
    atol: float = param(1e-10, "m, rad", "RK45 absolute tolerance", internal=True)
    max_step: float = param(
        0.01, "s", "RK45 step cap so sector switches are not stepped over", internal=True
    )

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        check_ranges(self, "plant")
        entry = robot(self.kind)  # sim/robots: what this kind takes
        if self.control_period is None:
            set_(self, "control_period", entry.control_period)
        if self.limits is None:
            set_(self, "limits", entry.limits == "always")
        if entry.limits == "always" and not self.limits:
            raise JetracerError(
                f"plant.limits = false is impossible on the {self.kind} plant: {entry.limits_why}"
            )
        if len(entry.integrators) == 1:
            set_(self, "integrator", entry.integrators[0])
        if isinstance(self.patches, FrictionPatch | Mapping) or not isinstance(
            self.patches, Sequence
        ):
            raise JetracerError("plant.patches must be a list of friction patches")
        set_(self, "patches", tuple(_as_patch(p) for p in self.patches))
        set_(self, "car", _as_car(self.car))
        if self.friction_random is not None:
            fr = self.friction_random
            if len(fr) != 2 or not 0 < fr[0] <= fr[1]:
                raise JetracerError(
                    f"plant.friction_random must be [low, high] with 0 < low <= high, "
                    f"got {list(fr)}"
                )
            if self.friction_per_trial is not None:
                raise JetracerError(
                    "give plant.friction_random or plant.friction_per_trial, not both"
                )
        if self.friction_per_trial is not None:
            if isinstance(self.friction_per_trial, str) or not isinstance(
                self.friction_per_trial, Sequence
            ):
                raise JetracerError("plant.friction_per_trial must be a list of numbers")
            if not self.friction_per_trial:
                raise JetracerError("plant.friction_per_trial must not be empty (omit it instead)")
            for i, mu in enumerate(self.friction_per_trial):
                if isinstance(mu, bool) or not isinstance(mu, int | float) or not mu > 0:
                    raise JetracerError(f"plant.friction_per_trial[{i}] must be > 0, got {mu!r}")
            set_(self, "friction_per_trial", tuple(float(mu) for mu in self.friction_per_trial))
        # [plant] is a union tagged by kind: a key of another kind is refused, not ignored
        names = [f.name for f in dataclasses.fields(self)]
        for key in sorted(names, key=lambda k: k == "patches"):  # patches last, as ever
            if key in COMMON_KEYS or key in entry.keys:
                continue
            if key == "patches":
                if self.patches:
                    raise JetracerError(
                        f"plant.patches apply to the {_plants(key)}: set plant.kind = "
                        f"{key_owners(key)} or drop them (the {self.kind} plant would ignore "
                        "them)"
                    )
            elif getattr(self, key) is not None:
                raise JetracerError(
                    f"plant.{key} applies to the {_plants(key)}: set plant.kind = "
                    f"{key_owners(key)} or drop the key (the {self.kind} plant would ignore it)"
                )

    @property
    def model_path(self) -> Path:
        """The MJCF file of the mujoco plant (`model`, or the repository's model)."""
        return DEFAULT_MODEL_PATH if self.model is None else Path(self.model)

    def friction_for_trial(self, trial: int) -> float:
        """Floor mu of trial `trial` (1-based): friction_per_trial[trial-1], the last repeats."""
        if self.friction_per_trial is None:
            return float(self.friction)
        return self.friction_per_trial[min(trial, len(self.friction_per_trial)) - 1]


@dataclass(frozen=True)
class TyreParams:
    """Tyre-force model of the MuJoCo plant (sim/robots/jetracer/tyre.py, docs/tyre_model.md); per
    tyre, in
    the wheel's ground-plane frame.

    Cornering stiffness: C_alpha = mu C_S Fz with the F1TENTH (1/10 RC car) single-track
    coefficients C_S = 4.718 (front) and 5.4562 (rear) 1/rad at mu = 1.0489 (f1tenth_gym,
    CommonRoad ST parameters), times this car's static tyre loads 2.35 N front and 3.53 N
    rear (sim/models/jetracer.xml: 1.2 kg, 60 percent on the rear axle): 11.6 and 20.2 N/rad.
    """

    model: str = param(
        "native",
        "",
        "native (MuJoCo friction contacts: nearly kinematic below the friction limit) | "
        "dugoff (slip-angle / slip-ratio tyre forces saturating at mu Fz; mujoco)",
        choices=TYRE_MODELS,
    )
    cornering_stiffness_front: float = param(
        12.0,
        "N/rad",
        "C_alpha per front tyre (F1TENTH C_S = 4.95 /rad x Fz 2.35 N, estimate)",
        gt=0.0,
        bound=Bound(1e-3, 1e5, "N/rad"),
    )
    cornering_stiffness_rear: float = param(
        20.0,
        "N/rad",
        "C_alpha per rear tyre (F1TENTH C_S = 5.72 /rad x Fz 3.53 N, estimate)",
        gt=0.0,
        bound=Bound(1e-3, 1e5, "N/rad"),
    )
    longitudinal_stiffness: float = param(
        30.0,
        "N",
        "C_kappa per tyre, force per unit slip ratio (about 10 Fz, estimate; car tyres have "
        "C_kappa / C_alpha ~ 1.5-2, no RC-tyre data at hand)",
        gt=0.0,
        bound=Bound(1e-3, 1e5, "N"),
    )
    low_speed: float = param(
        0.05,
        "m/s",
        "slip denominators max(|v_x|, low_speed): below it the tyre is a damper",
        gt=0.0,
        bound=Bound(1e-4, 10.0, "m/s"),
    )

    def __post_init__(self) -> None:
        check_ranges(self, "tyre")

    @property
    def enabled(self) -> bool:
        """Whether the plant replaces MuJoCo's tangential contact forces by this model."""
        return self.model != "native"


@dataclass(frozen=True)
class Payload:
    """A uniform box fixed to the chassis (a camera, a battery, a sensor mast); mujoco.

    The offsets place the box's centre in the chassis frame of sim/models/jetracer.xml: origin
    at mid-wheelbase on the centre line at wheel-centre height (0.033 m above the floor),
    x forward, y left, z up. The default centre sits on the deck, the top of the body shell
    (z = 0.04 + 0.03 m). The box's axes are the chassis axes; size 0 is a point mass.
    """

    mass: float = param(
        0.0,
        "kg",
        "added mass (0: none)",
        ge=0.0,
        bound=Bound(0.0, 50.0, "kg: the car weighs about 1 kg"),
    )
    offset_x: float = param(
        0.0,
        "m",
        "box centre ahead of mid-wheelbase (rear axle at -0.075)",
        gt=-math.inf,
        bound=Bound(-1.0, 1.0, "m from mid-wheelbase: on the car"),
    )
    offset_y: float = param(
        0.0,
        "m",
        "box centre left of the centre line",
        gt=-math.inf,
        bound=Bound(-1.0, 1.0, "m: on the car"),
    )
    offset_z: float = param(
        0.07,
        "m",
        "box centre above the wheel centres (0.07: on the deck)",
        gt=-math.inf,
        bound=Bound(-1.0, 1.0, "m: on the car"),
    )
    size_x: float = param(
        0.0,
        "m",
        "box length (uniform box; 0 0 0: a point mass)",
        ge=0.0,
        bound=Bound(0.0, 1.0, "m"),
    )
    size_y: float = param(0.0, "m", "box width", ge=0.0, bound=Bound(0.0, 1.0, "m"))
    size_z: float = param(0.0, "m", "box height", ge=0.0, bound=Bound(0.0, 1.0, "m"))

    def __post_init__(self) -> None:
        check_ranges(self, "payload")

    @property
    def inertia(self) -> np.ndarray:
        """kg m^2, diagonal inertia about its own centre, chassis axes: m (b^2 + c^2) / 12."""
        a, b, c = self.size_x**2, self.size_y**2, self.size_z**2
        return self.mass / 12.0 * np.array((b + c, a + c, a + b))


@dataclass(frozen=True)
class MeasurementParams:
    """The pose as the robot's overhead camera gives it (sim/robots/measurement.py)."""

    enabled: bool = param(False, "", "measure the pose by camera frames instead of exactly")
    period: float = param(
        0.06,
        "s",
        "frame period (>= plant.control_period; frames between samples interpolated; the "
        "paper's 60 ms loop, Sec. 6)",
        gt=0.0,
        # frame 1 is captured one period after frame 0: a period of a trial or more gives
        # the learner a single frame per trial
        bound=SHORTER_THAN_TRIAL,
    )
    # The noise defaults to none (an exact camera). ellipse_camera's 2 mm / 0.01 rad, which
    # fit-car's weights share (sim/lab/fit_car.py SIGMA_XY, SIGMA_TH), is an allowance for a
    # real lab camera, not a measurement: the detector on ideal rendered frames reaches
    # 0.37 mm / 0.0018 rad RMS (640 x 480 from 2 m, 8 cm marker, bench/logger_accuracy.py,
    # docs/lab_programs.md), a floor below it; what a real lens, its calibration, blur and
    # sensor noise add is not measured here.
    noise_xy: float = param(
        0.0,
        "m",
        "std of the Gaussian noise on x and on y, per frame (0: exact; ellipse_camera's "
        "0.002 is an allowance for a real camera, about 5x the detector's 0.37 mm RMS on ideal "
        "rendered frames, docs/lab_programs.md; with kind = rendered: added to the detector's)",
        ge=0.0,
        bound=Bound(0.0, 10.0, "m"),
    )
    noise_theta: float = param(
        0.0,
        "rad",
        "std of the Gaussian noise on theta, per frame (0: exact; ellipse_camera's 0.01 is "
        "an allowance, about 5x the detector's 0.0018 rad RMS on ideal rendered frames)",
        ge=0.0,
        bound=Bound(0.0, 2 * math.pi, "rad"),
    )
    latency: float = param(
        0.0,
        "s",
        "time from a frame's capture to its arrival (shorter than the trial: frame 0, taken "
        "at t = 0, arrives at t = latency, and before it the car is seen at its start pose)",
        ge=0.0,
        bound=SHORTER_THAN_TRIAL,
    )
    drop_rate: float = param(
        0.0,
        "1",
        "probability that a frame is lost (each frame on its own, seeded draws); the rig "
        "holds the last frame it has",
        ge=0.0,
        lt=1.0,
        bound=Bound(0.0, 1.0, "a share of the frames; 1 would lose them all"),
    )
    theta: str = param(
        "wrapped",
        "",
        "how the tracker reports theta: wrapped into (-pi, pi] as a lab's tracker does (the "
        "rig unwraps it), or continuous",
        choices=THETA_REPORTS,
    )
    kind: str = param(
        "model",
        "",
        "model (the true pose plus the noise above) | rendered (the MuJoCo car drawn by an "
        "overhead camera at every frame's capture and read by the ArUco logger, "
        "carlab.sim_camera; needs OpenCV, the camera extra, and OpenGL: MUJOCO_GL=egl)",
        choices=MEASUREMENT_KINDS,
    )
    camera_height: float = param(
        2.0,
        "m",
        "kind = rendered: the overhead camera's height over the floor's origin, looking down",
        gt=0.0,
        bound=Bound(0.3, 20.0, "m: a lab ceiling"),
    )
    image_width: int = param(
        640,
        "px",
        "kind = rendered: frame width (field of view: the smallest showing |x| <= 2.15 m, "
        "|y| <= 1.65 m)",
        gt=0,
        bound=Bound(64, 4096, "px: a 4K camera"),
    )
    image_height: int = param(
        480, "px", "kind = rendered: frame height", gt=0, bound=Bound(48, 4096, "px")
    )
    marker_size: float = param(
        0.08,
        "m",
        "kind = rendered: side of the black square of the ArUco marker on the car's roof",
        gt=0.0,
        bound=Bound(
            0.02, 0.1, "m: its plate, 8/6 of it with the white margin, on the 0.14 m wide roof"
        ),
    )

    def __post_init__(self) -> None:
        check_ranges(self, "measurement")
