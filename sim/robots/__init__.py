"""The robot registry: every kind of plant the rig runs, declared once.

A scenario names its robot by `plant.kind`; everything that differs between robots is read
from that kind's `Robot` entry here, never from the kind's name: which [plant] keys and
scenario sections apply (the [plant] table is in effect a union tagged by kind: a key of
another kind is refused with one line), the default control period, the limits it enforces,
how a plant is made, its per-step channels, how the recording draws it and the columns
`export` writes. Outside this package the kind is a key into `ROBOTS`, compared nowhere
(tests/test_architecture.py greps for it).

Kinds today (the user-visible names of the scenario files, unchanged):

    kinematic  the paper's eq. (23): the unicycle (plant.limits = false, the default) or,
               with plant.limits = true, the kinematic bicycle (the car's steering and speed
               limits, ilc.limits); RK45 or the held input. One kind, two robots of the
               paper's class: the bicycle is the unicycle behind the car's input-limit map.
    mujoco     the MuJoCo JetRacer (sim/robots/jetracer/plant.py, sim/models/jetracer.xml): full
               dynamics, always within the car's limits.

A new robot is one folder (its model file, plant module and parameters; e.g.
sim/robots/<name>/) plus one `register(Robot(...))` entry below. The entry holds data and
names its factory as "module:function" (imported when a plant is made: reading a scenario
loads no MuJoCo, and sim.robots.params, which reads this registry, stays below the plants).

No MuJoCo and no plant module is imported here.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ilc.errors import JetracerError

if TYPE_CHECKING:
    from sim.robots.plant import Plant

# export's CSV of a bicycle-steered robot: time, speed, bicycle angle, the Ackermann wheel
# angles (eq. 21) and the rear wheel speed v / r (sim/run/schedule.py writes it)
BICYCLE_COLUMNS = ("t", "v", "delta", "delta_left", "delta_right", "wheel_speed")
# the limits checks of a reference (sim/scenario/feasibility.py) a robot can enforce
LIMIT_CHECKS = ("steering", "speed", "lateral_accel", "run_up_accel")
# the [plant] keys every kind takes; the others belong to the kinds that declare them
COMMON_KEYS = (
    "kind", "control_period", "integrator", "limits", "friction", "start", "rtol", "atol",
    "max_step",
)  # fmt: skip


@dataclass(frozen=True)
class Robot:
    """One kind of robot, as the rest of the rig sees it.

    kind: plant.kind, the scenario's name for it (also the run id's and summary.json's).
    summary: one line for `--help` and the docs.
    factory: "module:function", function(scenario, params) -> Plant: the plant of a
        resolved scenario (sim.scenario.config.Scenario) with its [plant] made ready by
        sim.run.build
        (params: sim.robots.params.PlantParams, model path resolved, friction draws made).
    control_period: s, plant.control_period when not given.
    keys: the [plant] keys that apply to this kind besides COMMON_KEYS; a key of another
        kind set in a scenario is refused.
    sections: the scenario sections that apply to this kind only ("tyre", "payload").
    limits: "optional" (plant.limits, default false) or "always" (plant.limits = false is
        refused, with `limits_why`).
    enforced: the reference checks (LIMIT_CHECKS) the plant enforces with its limits on;
        the others are information (sim/scenario/feasibility.py).
    integrators: plant.integrator values it runs; the first is the default, and a kind with
        one integrator takes it whatever the key says.
    channels: the extras keys its plant reports per step (registered in sim/robots/channels.py).
    world: how the recording draws it (sim/recording/car.py): "box" (a box car of wheelbase
        x track) or "mjcf" (the geoms of its model file, World.model_path).
    export: the CSV columns `export` writes for a run on it.
    input_map: the map from the learner's input (v, omega) to what the robot executes of
        it, whole trials at once: (u (S, 2), vehicle) -> u (S, 2) within its limits (the
        bicycle: ilc.limits.project with sim.robots.vehicle.VehicleParams' limits; the plants
        apply the same map per sample, ilc.limits.clip). The robot's own commands follow
        from it (the car: bicycle angle eq. 25, Ackermann eq. 21, wheel speed v / r).
    dynamics: whether it is a full-dynamics (MuJoCo) plant: a replay protocol's target
        (the kinematic plant learns offline, this one plays the schedule).
    learner_limits: whether that offline learner is the kinematic bicycle with the car's
        limits (plant.limits = true) or, False, the unicycle (a robot without steering).
    fitted: whether it is the car `fit-car` and `robustness` work on (its plant.car keys,
        sim.robots.params.CarParams).
    design_model: what design.model = "auto" means on it ("kinematic" | "lag").
    design_lags: the lag box design.model = "lag" takes on it where [design] leaves a key
        out ({key: (lo, hi)} of tau_v, delay_v, tau_delta, yaw_gain); empty: the MuJoCo
        car's (sim.scenario.config.MUJOCO_LAG).
    validation: "module:function" of its `validate-model` check against the kinematic
        model, function(model path or None) -> (report lines, JSON-ready dict, all targets
        met); empty: the car's (sim/validation/validate.py, validate-model's own options).
    in_loop_law: ilc.law when not given, in the loop ("dlrp" | "noilc_box" |
        "noilc_wheels"; the replay protocols learn on the kinematic learner with dlrp).
    wheels: "module:function" of a robot steered by its wheel speeds (a differential
        drive), function(model path or None) -> (track m, wheel radius m, wheel-speed limit
        rad/s): law "noilc_wheels" learns in them, and the inputs figure draws the yaw rate
        against the wheels' limit at the speed driven; empty: a robot steered by a bicycle
        angle (the figure draws delta against delta_max).
    """

    kind: str
    summary: str
    factory: str
    control_period: float
    keys: tuple[str, ...] = ()
    sections: tuple[str, ...] = ()
    limits: str = "optional"
    limits_why: str = ""
    enforced: tuple[str, ...] = ("steering", "speed")
    integrators: tuple[str, ...] = ("fixed",)
    channels: tuple[str, ...] = ()
    world: str = "box"
    export: tuple[str, ...] = BICYCLE_COLUMNS
    input_map: Callable[[Any, Any], Any] | None = None
    dynamics: bool = False
    learner_limits: bool = True
    fitted: bool = False
    design_model: str = "kinematic"
    design_lags: tuple[tuple[str, tuple[float, float]], ...] = ()
    in_loop_law: str = "dlrp"
    validation: str = ""
    wheels: str = ""

    def __post_init__(self) -> None:
        if self.limits not in ("optional", "always"):
            raise ValueError(f"Robot {self.kind}: limits must be optional or always")
        if self.world not in ("box", "mjcf"):
            raise ValueError(f"Robot {self.kind}: world must be box or mjcf")
        if not set(self.enforced) <= set(LIMIT_CHECKS):
            raise ValueError(f"Robot {self.kind}: enforced must be among {LIMIT_CHECKS}")

    def make(self, scenario: Any, params: Any) -> Plant:
        """The plant of `scenario` with the [plant] parameters `params` (`factory`)."""
        module, _, name = self.factory.partition(":")
        return getattr(importlib.import_module(module), name)(scenario, params)

    def wheel_geometry(self, model: Any = None) -> tuple[float, float, float] | None:
        """(track, wheel radius, wheel-speed limit) of the model file `model` (`wheels`), or
        None for a robot steered by a bicycle angle."""
        if not self.wheels:
            return None
        module, _, name = self.wheels.partition(":")
        return tuple(getattr(importlib.import_module(module), name)(model))

    def enforced_limits(self, limits: bool) -> tuple[str, ...]:
        """The reference checks the plant enforces with plant.limits = `limits`."""
        return self.enforced if limits else ()


ROBOTS: dict[str, Robot] = {}


def register(robot: Robot) -> Robot:
    """Add `robot` to ROBOTS (its kind must be new)."""
    if robot.kind in ROBOTS:
        raise ValueError(f"robot kind {robot.kind!r} is registered twice")
    ROBOTS[robot.kind] = robot
    return robot


def robot(kind: str) -> Robot:
    """The entry of plant.kind `kind`; an unknown kind is the user's error."""
    try:
        return ROBOTS[kind]
    except KeyError:
        raise JetracerError(
            f"plant.kind {kind!r} is unknown; use one of {', '.join(ROBOTS)}"
        ) from None


def kinds() -> tuple[str, ...]:
    """Every registered plant.kind, in registration order (the CLI's --plant choices)."""
    return tuple(ROBOTS)


def kinds_where(test: Callable[[Robot], bool], *, quote: bool = True) -> str:
    """The kinds whose entry passes `test`, as a message names them: 'a' or 'b' (quote
    False: a or b)."""
    q = "'" if quote else ""
    return " or ".join(f"{q}{r.kind}{q}" for r in ROBOTS.values() if test(r))


def key_owners(key: str, *, quote: bool = True) -> str:
    """The kinds a kind-specific [plant] key applies to, as a message names them."""
    return kinds_where(lambda r: key in r.keys, quote=quote)


def section_owners(section: str, *, quote: bool = True) -> str:
    """The kinds a scenario section of some kinds only (Robot.sections) applies to."""
    return kinds_where(lambda r: section in r.sections, quote=quote)


def _bicycle_input(u: Any, vehicle: Any) -> Any:
    """The bicycle's input map (Robot.input_map): ilc.limits.project with the car's limits
    (imported here: reading the registry loads no numpy)."""
    from ilc.limits import project

    return project(u, vehicle.v_min, vehicle.v_max, vehicle.delta_max, vehicle.wheelbase)


register(
    Robot(
        kind="kinematic",
        summary="the paper's kinematic model (eq. 23): unicycle, or bicycle with plant.limits",
        factory="sim.robots.kinematic:make",
        # s, the paper's simulation grid
        control_period=0.02,
        limits="optional",
        enforced=("steering", "speed"),
        integrators=("rk45", "fixed"),
        channels=("delta",),
        world="box",
        input_map=_bicycle_input,
        design_model="kinematic",
        in_loop_law="dlrp",
    )
)

register(
    Robot(
        kind="mujoco",
        summary="the MuJoCo JetRacer (sim/models/jetracer.xml): full dynamics, Ackermann",
        factory="sim.robots.jetracer.plant:make",
        # s, the robot's control loop (the paper's Sec. 6), which the MuJoCo car reproduces
        control_period=0.06,
        keys=("friction_per_trial", "friction_random", "model", "patches", "car"),
        sections=("tyre", "payload"),
        limits="always",
        limits_why="the car steers at most steering_limit_deg",
        enforced=("steering", "speed", "lateral_accel", "run_up_accel"),
        integrators=("fixed",),
        # the extras every step reports (units, shapes and meaning: sim/robots/channels.py)
        channels=(
            "delta",
            "delta_cmd_left",
            "delta_cmd_right",
            "delta_left",
            "delta_right",
            "wheel_speed",
            "sideslip",
            "sideslip_kinematic",
            "slip_angle",
            "slip_ratio",
            "normal_force",
        ),
        world="mjcf",
        input_map=_bicycle_input,
        dynamics=True,
        fitted=True,
        design_model="lag",
        in_loop_law="noilc_box",
    )
)

# the differential-drive robot's CSV: time, the unicycle input and the two wheel-speed
# commands (v -+ omega b / 2) / r after its wheel-speed limit (sim/robots/diffdrive)
WHEEL_COLUMNS = ("t", "v", "omega", "wheel_left", "wheel_right")


def _wheel_input(u: Any, vehicle: Any) -> Any:
    """The differential-drive robot's input map (Robot.input_map): both wheel speeds scaled
    together into the motors' range, the curvature kept (sim.robots.diffdrive.limits; the
    geometry is the packaged model file's, the vehicle's bicycle limits do not apply)."""
    del vehicle
    from sim.robots.diffdrive.limits import project

    return project(u)


register(
    Robot(
        kind="diffdrive",
        summary="a JetBot-like differential-drive robot on MuJoCo (sim/robots/diffdrive): "
        "unicycle kinematics (eq. 23), two driven wheels and a caster",
        factory="sim.robots.diffdrive.plant:make",
        # s, the robot's control loop, as the car's
        control_period=0.06,
        keys=("friction_per_trial", "friction_random", "model"),
        limits="always",
        limits_why="its motors turn the wheels at most at their top speed (the model file's)",
        # no steering: the car's steering and lateral checks are information; its wheel
        # limit scales the command and keeps the path (sim/robots/diffdrive/plant.py)
        enforced=(),
        integrators=("fixed",),
        # the extras every step reports (units, shapes and meaning: sim/robots/channels.py)
        channels=(
            "drive_command",
            "drive_speed",
            "axle_slip_angle",
            "drive_slip_ratio",
            "drive_normal_force",
        ),
        world="mjcf",
        export=WHEEL_COLUMNS,
        input_map=_wheel_input,
        dynamics=True,
        learner_limits=False,  # no steering: the replay protocols learn on the unicycle
        # eq. (23) is its exact kinematics, behind its wheel-speed loops' lags: the design
        # on the kinematic model alone diverges after trial 6 on lissajous_diffdrive
        # (docs/diffdrive.md). The lags as validate-model measures them: speed 63 % rise
        # 0.115 s, yaw rate 0.143 and 0.160 s at 0.3 and 0.5 m/s, yaw gain 0.976-0.993
        design_model="lag",
        design_lags=(
            ("tau_v", (0.10, 0.13)),
            ("delay_v", (0.0, 0.03)),
            ("tau_delta", (0.12, 0.17)),
            ("yaw_gain", (0.97, 1.0)),
        ),
        # the car's default law in its own commands: noilc_box in the wheel speeds, the
        # wheel limit its box (ilc.wheel_ilc; docs/diffdrive.md)
        in_loop_law="noilc_wheels",
        validation="sim.validation.diffdrive:report",
        wheels="sim.robots.diffdrive.limits:geometry",
    )
)
