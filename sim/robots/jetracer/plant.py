"""The MuJoCo JetRacer (sim/models/jetracer.xml) behind the Plant interface of sim/robots/plant.py.

One control period = an integer number of physics steps with the input held (zero-order
hold, as on the robot's 60 ms loop). The input u = [v, omega] goes through the vehicle
limits (sim/robots/vehicle.apply_limits), the bicycle angle delta = arctan(omega L / v) (eq. 25)
and the Ackermann split (eq. 21) to the two knuckle servos; v / r is the speed command of
the two rear DC motors.

Timing of what a step reports: `pose` is exact at the end of the period (from qpos);
the extras come from MuJoCo's sensors and contacts, which are evaluated at the start of
the last physics step, i.e. one timestep (2 ms) before the end of the period. So the
sensors are computed on that step alone (`_coarse`): nothing reads them on the others, and
they feed nothing back into the dynamics, so the trial is the same bits at ~4 % less
physics. A physics hook, the tyre model or a model with engine plugins, which may read
them, gets them on every step.

Parameters: sim.robots.params.PlantParams (kind "mujoco": period, floor friction, patches,
model file, the car's physical parameters `car`), TyreParams and Payload. `car` edits the
MJCF through mujoco.MjSpec before it is compiled (`apply_car`); `tyre` replaces the tyres'
MuJoCo friction by a slip-based tyre-force model (sim/robots/jetracer/tyre.py, docs/tyre_model.md);
`payload` adds a mass to the chassis (the model's inertials edited after load). All default
to off, and then nothing differs from the plain model: the same file, the same calls, bit
for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ilc.errors import JetracerError
from ilc.limits import inside
from ilc.update import OpenLoop, TrialController
from sim.robots import robot
from sim.robots.channels import extras_template
from sim.robots.chassis import (
    chassis_frame,
    check_start,
    drop_to_floor,
    floor_half,
    place,
    roll,
    sensor_adr,
)
from sim.robots.jetracer.tyre import WHEELS, TyreForces, add_tyre_actuators
from sim.robots.params import (
    DEFAULT_MODEL_PATH,
    CarParams,
    FrictionPatch,
    Payload,
    PlantParams,
    TyreParams,
)
from sim.robots.plant import PlayedTrial, StartMotion, StepResult, World, conforms
from sim.robots.vehicle import (
    V_EPS,
    VehicleParams,
    ackermann_angles,
    apply_limits,
    steering_from_omega,
)

if TYPE_CHECKING:
    from sim.scenario.config import Scenario

ROBOT = robot("mujoco")  # its entry in the registry (sim/robots)
# the extras every step reports (units, shapes and meaning: sim/robots/channels.py)
MUJOCO_CHANNELS = ROBOT.channels

SETTLE_TIME = 0.6  # s, zero-input settle on the tyres at construction (sink converges in ~0.3 s)
SLIP_EPS = 0.05  # m/s, speed floor of slip angle / ratio / sideslip: below it they are 0
FLIP_UP_Z = 0.25  # 1, failed when the chassis z axis' world z component is below this (75.5 deg)
Z_MAX = 0.5  # m, failed when the chassis origin (axle height) is above this (airborne)
Z_MIN = -0.05  # m, failed when the chassis origin is below this (fell through the floor)
PATCH_REACH_ACC = 30.0  # m/s^2, bound on wheel acceleration used to decide fine stepping (3 g)
PATCH_REACH_MARGIN = 0.01  # m, extra distance to a patch edge that triggers fine stepping
WHEEL_REACH_ARM = 0.25  # m, bound on a wheel's distance from the chassis origin (yaw term)

_F64 = np.dtype(np.float64)  # numpy's float64 dtype instance (native byte order)
_SLIP_EPS = np.float64(SLIP_EPS)  # as a numpy scalar: no conversion in each np.maximum
# MuJoCo's disable bit for its sensor stage: set on every physics step of a control period
# but the last (`_coarse`), where nothing reads the sensors
_SENSORS_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
_WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING)))

PhysicsHook = Callable[[mujoco.MjModel, mujoco.MjData], None]


class _MujocoWarnings:
    """MuJoCo's own warnings (mju_warning), counted instead of printed: MuJoCo's default
    handler writes each to stderr and appends it to MUJOCO_LOG.TXT in the working folder.
    The trial a warning breaks is marked failed by the plant (`_measure`); the CLI prints
    `summary_line()` once at the end of a run."""

    def __init__(self) -> None:
        self.count = 0
        self.first: str | None = None

    def __call__(self, message: str) -> None:
        self.count += 1
        if self.first is None:
            self.first = " ".join(str(message).split())

    def clear(self) -> None:
        self.count, self.first = 0, None

    def summary_line(self) -> str | None:
        """One line for stderr, or None when MuJoCo warned of nothing."""
        if not self.count:
            return None
        return (
            f"mujoco: {self.count} warning(s) (first: {self.first}); the trials they broke "
            "are marked failed in summary.json"
        )


#: the process-wide collector, installed as MuJoCo's warning handler by `load_model`.
MUJOCO_WARNINGS = _MujocoWarnings()


def capture_mujoco_warnings() -> None:
    """Route MuJoCo's warnings to MUJOCO_WARNINGS (idempotent; MuJoCo's hook is global)."""
    if mujoco.get_mju_user_warning() is not MUJOCO_WARNINGS:
        mujoco.set_mju_user_warning(MUJOCO_WARNINGS)


def add_payload(m: mujoco.MjModel, body: int, payload: Payload) -> None:
    """Combine `payload` with body `body`'s inertial in place (parallel-axis theorem, principal
    axes by eigendecomposition) and recompute the model's derived constants (mj_setConst)."""
    m0, mp = float(m.body_mass[body]), float(payload.mass)
    p0 = m.body_ipos[body].copy()
    pp = np.array((payload.offset_x, payload.offset_y, payload.offset_z))
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, m.body_iquat[body])
    rot = rot.reshape(3, 3)
    total = m0 + mp
    com = (m0 * p0 + mp * pp) / total

    def about_com(inertia: np.ndarray, mass: float, at: np.ndarray) -> np.ndarray:
        r = at - com
        return inertia + mass * (float(r @ r) * np.eye(3) - np.outer(r, r))

    inertia = about_com(rot @ np.diag(m.body_inertia[body]) @ rot.T, m0, p0)
    inertia = inertia + about_com(np.diag(payload.inertia), mp, pp)
    inertia = 0.5 * (inertia + inertia.T)
    if not np.any(inertia - np.diag(np.diag(inertia))):
        principal, axes = np.diag(inertia).copy(), np.eye(3)
    else:
        principal, axes = np.linalg.eigh(inertia)
        # the principal frame nearest the chassis axes: axis i closest to body axis i
        order = np.argsort(np.argmax(np.abs(axes), axis=0))
        if len(set(order.tolist())) == 3:
            principal, axes = principal[order], axes[:, order]
        axes = axes * np.where(np.diag(axes) < 0, -1.0, 1.0)
        if np.linalg.det(axes) < 0:
            axes[:, 0] = -axes[:, 0]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, axes.flatten())
    m.body_mass[body] = total
    m.body_ipos[body] = com
    m.body_inertia[body] = principal
    m.body_iquat[body] = quat
    mujoco.mj_setConst(m, mujoco.MjData(m))


_SERVOS = ("servo_fl", "servo_fr")
_MOTORS = ("motor_rl", "motor_rr")
_KNUCKLES = ("steer_fl", "steer_fr")
_WHEEL_BODIES = tuple(f"wheel_{w}" for w in WHEELS)


def apply_car(spec: mujoco.MjSpec, car: CarParams) -> None:
    """Set the keys `car` gives (sim.robots.params.CarParams) on the uncompiled model, in place:
    the chassis' mass (its inertia scaled with it) and centre of mass; both rear motors'
    velocity gain (gainprm[0] = kv, biasprm[2] = -kv) and torque limit; both steering
    servos' stiffness (gainprm[0] = kp, biasprm[1] = -kp), knuckle damping, torque limit and
    trim (biasprm[0] = kp trim: force = kp (ctrl + trim - q)); the tyres' radius (collision
    spheres and visual cylinders, each wheel's inertia scaled with r^2). tyre_friction is
    not in the MJCF: the plant scales the floor's mu by it. A missing element: KeyError."""
    given = car.given
    chassis = spec.body("chassis")
    if chassis is None:
        raise KeyError("chassis")
    if "chassis_mass" in given:
        scale = given["chassis_mass"] / float(chassis.mass)
        chassis.mass = given["chassis_mass"]
        chassis.inertia = np.asarray(chassis.inertia, float) * scale
    ipos = np.array(chassis.ipos, float)
    for i, axis in enumerate("xyz"):
        if f"chassis_com_{axis}" in given:
            ipos[i] = given[f"chassis_com_{axis}"]
    chassis.ipos = ipos
    by_name = {a.name: a for a in spec.actuators}
    for name in (*_SERVOS, *_MOTORS):
        if name not in by_name:
            raise KeyError(name)
    for name in _MOTORS:
        a = by_name[name]
        if "motor_kv" in given:
            a.gainprm[0] = given["motor_kv"]
            a.biasprm[2] = -given["motor_kv"]
        if "motor_torque" in given:
            a.forcerange = [-given["motor_torque"], given["motor_torque"]]
    for name, joint in zip(_SERVOS, _KNUCKLES, strict=True):
        a = by_name[name]
        kp0 = float(a.gainprm[0])
        trim = float(a.biasprm[0]) / kp0 if kp0 else 0.0
        kp = given.get("servo_kp", kp0)
        trim = given.get("steering_trim", trim)
        if "servo_kp" in given or "steering_trim" in given:
            a.gainprm[0] = kp
            a.biasprm[0] = kp * trim
            a.biasprm[1] = -kp
        if "servo_torque" in given:
            a.forcerange = [-given["servo_torque"], given["servo_torque"]]
        if "servo_damping" in given:
            j = spec.joint(joint)
            if j is None:
                raise KeyError(joint)
            j.damping[0] = given["servo_damping"]
    if "wheel_radius" in given:
        r = given["wheel_radius"]
        for name in _WHEEL_BODIES:
            body = spec.body(name)
            if body is None:
                raise KeyError(name)
            tyre = spec.geom(f"tyre_{name.removeprefix('wheel_')}")
            if tyre is None:
                raise KeyError(f"tyre_{name.removeprefix('wheel_')}")
            r0 = float(tyre.size[0])
            for g in body.geoms:
                if g.type in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CYLINDER):
                    g.size[0] = r
            body.inertia = np.asarray(body.inertia, float) * (r / r0) ** 2


def car_values(m: mujoco.MjModel, tyre_friction: float = 1.0) -> CarParams:
    """Every CarParams key as the compiled model `m` has it (before any payload)."""
    chassis = m.body("chassis").id
    servo, motor = m.actuator(_SERVOS[0]).id, m.actuator(_MOTORS[0]).id
    kp = float(m.actuator_gainprm[servo, 0])
    com = m.body_ipos[chassis]
    return CarParams(
        chassis_mass=float(m.body_mass[chassis]),
        chassis_com_x=float(com[0]),
        chassis_com_y=float(com[1]),
        chassis_com_z=float(com[2]),
        motor_kv=float(m.actuator_gainprm[motor, 0]),
        motor_torque=float(m.actuator_forcerange[motor, 1]),
        servo_kp=kp,
        servo_damping=float(m.dof_damping[m.joint(_KNUCKLES[0]).dofadr[0]]),
        servo_torque=float(m.actuator_forcerange[servo, 1]),
        steering_trim=float(m.actuator_biasprm[servo, 0]) / kp,
        wheel_radius=float(m.geom_size[m.geom("tyre_rl").id, 0]),
        tyre_friction=float(tyre_friction),
    )


def load_model(
    path: Path, tyre_actuators: bool = False, car: CarParams | None = None
) -> mujoco.MjModel:
    """Compile the MJCF at `path`, with the car's parameters `car` set (`apply_car`) and
    sim/robots/jetracer/tyre.py's patch sites and actuators added when `tyre_actuators`; a missing
    or
    malformed file is a JetracerError. Installs the collector of MuJoCo's warnings
    (MUJOCO_WARNINGS)."""
    capture_mujoco_warnings()
    path = Path(path)
    if not path.is_file():
        raise JetracerError(
            f"model file {path} not found; set plant.model to an MJCF file "
            f"(default: the packaged {DEFAULT_MODEL_PATH.name})"
        )
    edits = car is not None and bool(car.given)
    try:
        if not (tyre_actuators or edits):
            return mujoco.MjModel.from_xml_path(str(path))
        spec = mujoco.MjSpec.from_file(str(path))
        if edits:
            try:
                apply_car(spec, car)
            except KeyError as exc:
                raise JetracerError(
                    f"model file {path} lacks an element plant.car sets: {exc}"
                ) from None
        if tyre_actuators:
            add_tyre_actuators(spec)
        return spec.compile()
    except KeyError as exc:
        raise JetracerError(
            f"model file {path} lacks an element the tyre model needs: {exc}"
        ) from None
    except ValueError as exc:
        raise JetracerError(f"model file {path} is not valid MJCF: {mjcf_error(exc)}") from None


def mjcf_error(exc: ValueError) -> str:
    """MuJoCo's multi-line parse/compile error as one line: the message and where it is
    ("XML parse error 14:\nError=... Line number=4: ..." -> "... Line number=4: ...")."""
    lines = [ln.strip() for ln in str(exc).strip().splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    if lines[0].startswith("XML parse error") and len(lines) > 1:
        lines = lines[1:]  # the header carries only tinyxml's error number
    return "; ".join(lines)


def make(scenario: Scenario, params: PlantParams) -> MujocoPlant:
    """The registry's factory (sim.robots.Robot.factory): the car of a scenario, with its
    tyre model and payload; the scenario's wheel radius must be the model file's."""
    plant = MujocoPlant(scenario.vehicle, params, scenario.tyre, scenario.payload)
    r = scenario.vehicle.wheel_radius
    if abs(r - plant.drive_radius) > 1e-9:  # the file's radius (plant.car may change the tyres)
        raise JetracerError(
            f"vehicle.wheel_radius {r} m disagrees with the model's tyre radius "
            f"{plant.drive_radius:g} m ({params.model_path}); make them equal"
        )
    return plant


class MujocoPlant:
    """Plant protocol over an MJCF car (default sim/models/jetracer.xml); timing: module doc.

    Elements are looked up by name once here. `model` and `data` are exposed for hooks,
    tests and figures; a caller that changes them is responsible for the consequences.
    """

    name = ROBOT.kind
    channels = MUJOCO_CHANNELS

    def __init__(
        self,
        vehicle: VehicleParams,
        params: PlantParams | None = None,
        tyre: TyreParams | None = None,
        payload: Payload | None = None,
    ) -> None:
        params = PlantParams(kind=self.name) if params is None else params
        if not isinstance(params, PlantParams) or robot(params.kind) is not ROBOT:
            raise JetracerError(
                f"MujocoPlant takes PlantParams(kind='{self.name}', ...), got {params!r}"
            )
        if not isinstance(tyre, TyreParams | None):
            raise JetracerError(f"MujocoPlant tyre must be TyreParams, got {tyre!r}")
        if not isinstance(payload, Payload | None):
            raise JetracerError(f"MujocoPlant payload must be a Payload, got {payload!r}")
        self.vehicle = vehicle
        self.params = params
        self.tyre_params = tyre = tyre or TyreParams()
        self.payload = payload = payload or Payload()
        self.model_path = params.model_path  # the MJCF the car is built from
        car = params.car
        self.model = m = load_model(params.model_path, tyre_actuators=tyre.enabled, car=car)
        self.data = d = mujoco.MjData(m)
        # mu of the tyre contacts = this x the floor's (CarParams.tyre_friction)
        grip = 1.0 if car is None or car.tyre_friction is None else car.tyre_friction
        self._grip = grip

        n = round(params.control_period / m.opt.timestep)
        if n < 1 or abs(n * m.opt.timestep - params.control_period) > 1e-9 * params.control_period:
            raise JetracerError(
                f"plant control_period {params.control_period} s is not an integer multiple of "
                f"the model timestep {m.opt.timestep} s"
            )
        self.nstep = n  # physics steps per control period
        self.control_period = n * m.opt.timestep  # s

        try:
            self._lookup(m)
        except KeyError as exc:
            raise JetracerError(
                f"model file {params.model_path} lacks an element the plant needs: {exc}"
            ) from None
        try:
            #: CarParams: every key as this car has it (the model file's value where not set)
            self.car = car_values(m, grip)
        except KeyError as exc:
            raise JetracerError(
                f"model file {params.model_path} lacks an element the plant needs: {exc}"
            ) from None
        moved = car is not None and any(
            k in car.given for k in ("chassis_mass", *(f"chassis_com_{a}" for a in "xyz"))
        )
        if payload.mass > 0:
            add_payload(m, self._body_chassis, payload)
        if payload.mass > 0 or moved:
            self._move_cog_site()
        self._check_vehicle()

        # held views into d: valid for the life of d (reset uses mj_resetData, not a new MjData)
        self._qpos = d.qpos
        q = self._qadr_root
        self._root_qpos = d.qpos[q : q + 7]  # [x, y, z, qw, qx, qy, qz] of the chassis
        self._qvel = d.qvel
        self._ctrl = d.ctrl
        self._sd = d.sensordata
        self._geom_xpos = d.geom_xpos
        self._geom_friction = m.geom_friction
        self._opt = m.opt
        # physics steps of a period with the sensor stage off (`_quiet_steps`): all but the
        # last, unless engine plugins may read the sensors inside the dynamics
        self._quiet = n - 1 if m.nplugin == 0 else 0
        self._warnings = d.warning.number
        self._no_warnings = np.zeros_like(self._warnings).tobytes()
        # for step's fast path when no limit is hit: the vehicle is fixed (checked above);
        # apply_limits' steering bound abs(v) * tan(delta_max) / L gives the same float
        tan_delta_max = float(np.tan(vehicle.delta_max))
        self._limits = (vehicle.v_min, vehicle.v_max, tan_delta_max, vehicle.wheelbase)
        self._hooks: list[PhysicsHook] = []
        self._settled_qpos = self._settle()
        # pose0 bytes -> (qpos placed there, chassis origin from the axle): `_place`
        self._placed: dict[bytes, tuple[np.ndarray, tuple[float, float]]] = {}
        # the tyre model starts after the settle: the car rests on the same normal forces
        self.tyre: TyreForces | None = None
        if tyre.enabled:
            try:
                self.tyre = TyreForces(m, tyre, self.wheel_radius)
            except KeyError as exc:
                raise JetracerError(
                    f"model file {params.model_path} lacks an element the tyre model needs: {exc}"
                ) from None
            self.tyre.setup(m)
        # x 1.0 is exact: without tyre_friction every mu is the floor's, bit for bit
        self._wheel_mu = [params.friction * grip] * 4
        self._trial_mu = params.friction * grip
        self._patches = params.patches
        self._theta = 0.0
        self._yaw = 0.0
        self._failed: str | None = None
        self._last_pose = np.zeros(3)

    # -- construction ------------------------------------------------------------------

    def _lookup(self, m: mujoco.MjModel) -> None:
        """Ids and addresses of every element the plant uses, by name."""
        # m, the rear axle in the chassis frame
        self._body_chassis, self._qadr_root, self._vadr_root, self._axle_offset = chassis_frame(m)
        self._qadr_steer = [int(m.joint(f"steer_{w}").qposadr[0]) for w in ("fl", "fr")]
        self._vadr_spin = [int(m.joint(f"spin_{w}").dofadr[0]) for w in WHEELS]
        self._act = [m.actuator(f"servo_{w}").id for w in ("fl", "fr")]
        self._act += [m.actuator(f"motor_{w}").id for w in ("rl", "rr")]
        self._tyre = [m.geom(f"tyre_{w}").id for w in WHEELS]
        self._floor_half = floor_half(m)  # m; 0 = infinite

        def adr(name: str, dim: int) -> int:
            return sensor_adr(m, name, dim)

        # sensordata addresses, read with one tolist() per step
        self._s_cog = adr("cog_vel", 3)
        self._s_hub = [adr(f"hub_{w}_vel", 3) for w in WHEELS]
        self._s_steer = [adr(f"steer_{w}_pos", 1) for w in ("fl", "fr")]
        self._s_spin = [adr(f"spin_{w}_vel", 1) for w in WHEELS]
        self._s_contact = [adr(f"tyre_{w}_contact", 7) for w in WHEELS]
        # sensordata indices of the channels (`_channels`), read with one take:
        # the CoG's and the four hubs' (x, y) velocities interleaved, the wheel spins, the
        # knuckle angles and the normal forces (contact slot = [found, f_normal, f_t1, f_t2,
        # px, py, pz], all 0 when the tyre is off the floor)
        self._gather = np.array((
            self._s_cog, self._s_cog + 1,
            *(a + j for a in self._s_hub for j in (0, 1)),
            *self._s_spin, *self._s_steer,
            *(a + 1 for a in self._s_contact),
        ), dtype=np.intp)  # fmt: skip

    def _move_cog_site(self) -> None:
        """Put site 'cog' at the whole car's centre of mass (chassis frame, wheels straight)."""
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        b = self._body_chassis
        rot = d.xmat[b].reshape(3, 3)
        site = m.site("cog")
        if site.bodyid[0] != b:
            raise JetracerError("model site 'cog' must sit on 'chassis'")
        m.site_pos[site.id] = rot.T @ (d.subtree_com[b] - d.xpos[b])

    def _check_vehicle(self) -> None:
        """Read L, track and wheel radius from the model; refuse a disagreeing vehicle."""
        m = self.model
        kl, kr = m.body("knuckle_fl").pos, m.body("knuckle_fr").pos
        for b in ("knuckle_fl", "knuckle_fr"):
            if m.body(b).parentid[0] != self._body_chassis:
                raise JetracerError(f"model body {b!r} must be a child of 'chassis'")
        self.wheelbase = float(0.5 * (kl[0] + kr[0]) - self._axle_offset[0])  # m
        self.track = float(kl[1] - kr[1])  # m, between the steering pivots
        tyre = m.geom("tyre_rl")
        if int(tyre.type[0]) not in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
            raise JetracerError(
                "model tyre geoms must be spheres or ellipsoids (docs/theory.md §9)"
            )
        self.wheel_radius = float(tyre.size[0])  # m, the tyres' rolling radius
        # m, the radius the drive converts speed commands with: the model file's, as the
        # car's firmware knows it (a plant.car.wheel_radius beside it is a speed gain)
        self.drive_radius = self.wheel_radius
        if self.params.car is not None and self.params.car.wheel_radius is not None:
            self.drive_radius = float(load_model(self.params.model_path).geom_size[tyre.id, 0])
        cog = m.site("cog")
        if cog.bodyid[0] != self._body_chassis:
            raise JetracerError("model site 'cog' must sit on 'chassis'")
        self.cog_distance = float(cog.pos[0] - self._axle_offset[0])  # m, CoG ahead of rear axle
        for what, model_v, veh_v in (
            ("wheelbase", self.wheelbase, self.vehicle.wheelbase),
            ("track", self.track, self.vehicle.track),
        ):
            if abs(model_v - veh_v) > 1e-9:
                raise JetracerError(
                    f"vehicle {what} {veh_v} m disagrees with the model's {model_v:.6g} m "
                    f"({self.params.model_path}); make them equal"
                )
        left, right = ackermann_angles(self.vehicle.delta_max, self.wheelbase, self.track)
        for a, name in ((self._act[0], "servo_fl"), (self._act[1], "servo_fr")):
            lo, hi = m.actuator_ctrlrange[a]
            if not (lo <= -left and left <= hi):
                raise JetracerError(
                    f"model actuator {name} range [{lo}, {hi}] rad cannot reach the inner wheel "
                    f"angle {float(left):.3f} rad of vehicle delta_max; lower delta_max"
                )
        w_top = self.vehicle.v_max / self.drive_radius
        for a, name in ((self._act[2], "motor_rl"), (self._act[3], "motor_rr")):
            lo, hi = m.actuator_ctrlrange[a]
            if not (w_top <= hi and lo <= self.vehicle.v_min / self.drive_radius):
                raise JetracerError(
                    f"model actuator {name} range [{lo}, {hi}] rad/s cannot reach vehicle "
                    f"v_max / r = {w_top:.1f} rad/s; lower v_max"
                )

    def _settle(self) -> np.ndarray:
        """qpos of the car resting on its tyres at the origin, heading +x (deterministic).

        The chassis is dropped from the height where the lowest tyre just touches z = 0 and
        left for SETTLE_TIME with zero inputs, so the soft contacts reach their static sink.
        """
        m, d = self.model, self.data
        drop_to_floor(m, d, self._qadr_root, self._tyre)
        for g in self._tyre:
            self._geom_friction[g, 0] = self.params.friction * self._grip
        mujoco.mj_step(m, d, nstep=round(SETTLE_TIME / m.opt.timestep))
        if not np.all(np.isfinite(d.qpos)) or self._warnings.any():  # a broken model file
            raise JetracerError(f"model {self.params.model_path} does not settle on its tyres")
        return d.qpos.copy()

    # -- hooks -------------------------------------------------------------------------

    def add_physics_hook(self, hook: PhysicsHook) -> None:
        """Call hook(model, data) before every physics step (e.g. to set xfrc_applied for an
        external force). With a hook the period is stepped one physics step at a time; the
        hook must be deterministic for trials to stay bit-identical. With the tyre model on
        the hook runs before its place / mj_step1 and must leave the tyre_* sites and
        actuators alone."""
        self._hooks.append(hook)

    # -- Plant protocol ----------------------------------------------------------------

    def world(self) -> World:
        """The car of the model file (drawn from its geoms) and the friction patches."""
        return World(
            self.name,
            self.wheelbase,
            self.track,
            self.params.model_path,
            self.params.patches,
            model=self.model,
        )

    def reset(self, pose0: np.ndarray, trial: int, motion: StartMotion | None = None) -> StepResult:
        """Place the settled car with its rear axle at pose0 = [x, y, theta] (m, m, rad), at
        rest or rolling with `motion` (`_set_rolling`), with trial `trial`'s friction
        (1-based); returns the first sample."""
        pose, failed = self._reset(pose0, trial, motion)
        return StepResult(pose, np.zeros(2), False, self._channels(self._sd, 0.0, 0.0, 0.0), failed)

    def _reset(
        self, pose0: np.ndarray, trial: int, motion: StartMotion | None
    ) -> tuple[np.ndarray, str | None]:
        """`reset` up to its first pose and failure (mj_kinematics only where friction
        patches need the tyres' positions: mj_forward computes them again anyway)."""
        pose0 = check_start(pose0, trial)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        if self.tyre is not None:
            self.tyre.reset(m)
        key = pose0.tobytes()
        placed = self._placed.get(key)
        if placed is None:  # every trial starts on the same pose: computed once
            placed = self._placed[key] = self._place(pose0)
        qpos, origin = placed
        d.qpos[:] = qpos
        d.qvel[:] = 0.0
        if motion is not None:
            self._set_rolling(motion, float(pose0[2]), origin)

        self._trial_mu = self.params.friction_for_trial(int(trial)) * self._grip
        self._patches = tuple(p for p in self.params.patches if p.active(int(trial)))
        self._wheel_mu = [math.nan] * 4
        if self._patches:  # the tyres' positions, to find the surface under each
            mujoco.mj_kinematics(m, d)
        self._update_patch_friction()
        mujoco.mj_forward(m, d)
        self._yaw = 0.0
        self._theta = float(pose0[2])
        pose, failed = self._measure(first=True)
        self._failed = failed
        return pose, failed

    def _place(self, pose0: np.ndarray) -> tuple[np.ndarray, tuple[float, float]]:
        """qpos of the settled car moved so its rear axle is at pose0, and where the
        chassis origin then lies from the axle (world frame, m): the planar rigid motion
        mapping the settled rear axle (a, yaw_s) onto pose0 (sim.robots.chassis.place)."""
        if len(self._placed) >= 16:  # a few start poses per run; keep the memory bounded
            self._placed.clear()
        return place(self._settled_qpos, self._qadr_root, self._axle_offset, pose0)

    def _set_rolling(self, motion: StartMotion, theta: float, origin: tuple[float, float]) -> None:
        """Velocities of a car already driving with `motion`: the rear axle at speed v along
        theta, the chassis turning at omega (its origin, `origin` m from the axle in the world
        frame, moves with v + omega x r), the knuckles at the Ackermann angles of delta
        (eq. 21) and every wheel spinning at its hub's forward speed over r (no slip)."""
        m, d = self.model, self.data
        roll(d, self._vadr_root, float(motion.v), float(motion.omega), theta, origin)
        left, right = ackermann_angles(float(motion.delta), self.wheelbase, self.track)
        d.qpos[self._qadr_steer[0]] = left
        d.qpos[self._qadr_steer[1]] = right
        mujoco.mj_forward(m, d)  # hub velocimeters at these velocities, wheels not spinning
        for k, hub in enumerate(self._s_hub):
            d.qvel[self._vadr_spin[k]] = d.sensordata[hub] / self.wheel_radius

    def step(self, u: np.ndarray) -> StepResult:
        """Hold u = [v, omega] (m/s, rad/s) for one control period; see the module docstring."""
        # This runs once per control period beside ~30 mj_step: the fast paths below keep the
        # Python work small and give exactly what the general code gives (bit for bit).
        if type(u) is np.ndarray and u.dtype is _F64 and u.shape == (2,):
            v_in, w_in = u.tolist()  # the same floats as float(u[0]), float(u[1])
        else:
            u = np.asarray(u, float)
            if u.shape != (2,):
                raise ValueError(f"input u must have shape (2,) [v, omega], got {u.shape}")
            v_in, w_in = float(u[0]), float(u[1])
        if self._failed is not None:
            return self._failed_result(self._failed)
        if not (math.isfinite(v_in) and math.isfinite(w_in)):
            return self._failed_result(f"non-finite input u = [{v_in}, {w_in}]")
        v, w, saturated, delta, left, right = self._period(v_in, w_in)
        pose, failed = self._measure()
        self._failed = failed
        return StepResult(
            pose, np.array((v, w)), saturated, self._channels(self._sd, delta, left, right), failed
        )

    def _period(self, v_in: float, w_in: float) -> tuple[float, float, bool, float, float, float]:
        """One control period of the finite input (v_in, w_in) (`step` and `_play_closed`):
        `_command`, the servo and motor targets, the physics; returns `_command`'s tuple."""
        c = self._command(v_in, w_in)
        ctrl, act = self._ctrl, self._act
        ctrl[act[0]] = c[4]
        ctrl[act[1]] = c[5]
        ctrl[act[2]] = ctrl[act[3]] = c[0] / self.drive_radius
        if self._plain():  # what _advance would do, without its checks
            self._coarse()
        else:
            self._advance()
        return c

    def _command(self, v_in: float, w_in: float) -> tuple[float, float, bool, float, float, float]:
        """(v, omega, saturated, delta, left, right) for the finite input (v_in, w_in): the
        vehicle limits, the bicycle angle (eq. 25) and the Ackermann split (eq. 21)."""
        if inside(v_in, w_in, *self._limits):
            # within the limits apply_limits returns its (float) inputs, unsaturated, and
            # the vehicle functions take their float fast paths
            delta = steering_from_omega(v_in, w_in, self.wheelbase)
            left, right = ackermann_angles(delta, self.wheelbase, self.track)
            return v_in, w_in, False, delta, left, right
        # a limit clips: the general path (apply_limits returns numpy scalars)
        v, w, saturated = apply_limits(v_in, w_in, self.vehicle)
        delta = float(steering_from_omega(v, w, self.wheelbase))
        left, right = ackermann_angles(delta, self.wheelbase, self.track)
        return v, w, saturated, delta, float(left), float(right)

    # -- a whole trial -----------------------------------------------------------------

    plays_trials = True  # sim.robots.plant.TrialPlayer

    def play(
        self,
        controller: TrialController,
        time: np.ndarray,
        pose0: np.ndarray,
        trial: int,
        motion: StartMotion | None = None,
    ) -> PlayedTrial:
        """One trial on the grid `time` (sim.robots.plant.TrialPlayer): reset(pose0, trial,
        motion), then u_j = controller(t_j, pose_j) held for each period, stopping after the
        first failed step; the same bits as reset + step. No StepResult or channel dict is
        built per period: the sensordata of every period is stored and the channels are
        derived once after the trial (`_channels`). An open-loop controller on the plain
        model (no physics hooks, patches or tyre model) takes the faster `_play_open`."""
        time = np.asarray(time, float)
        if conforms(controller, OpenLoop) and not (
            self._hooks or self.params.patches or self.tyre is not None
        ):
            inputs = np.asarray(controller.open_loop_inputs(time), float)
            played = self._play_open(inputs, pose0, trial, motion)
            if played is not None:
                return played
        return self._play_closed(controller, time, pose0, trial, motion)

    def _play_closed(
        self,
        controller: TrialController,
        time: np.ndarray,
        pose0: np.ndarray,
        trial: int,
        motion: StartMotion | None,
    ) -> PlayedTrial:
        """`play` period by period: `step` without its StepResult and channels."""
        n = len(time)
        pose, failed = self._reset(pose0, trial, motion)
        sd = self._sd
        sdrows = np.empty((n, len(sd)))
        sdrows[0] = sd
        poses = [pose]
        given: list[np.ndarray] = []
        cols = [(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]  # v, omega, saturated, delta, left, right
        times = time.tolist()
        bad = None
        for j in range(n):
            if failed is not None:
                break
            u = np.asarray(controller(times[j], pose), float)
            given.append(u)
            if j == n - 1:
                break
            if u.shape != (2,):
                raise ValueError(f"input u must have shape (2,) [v, omega], got {u.shape}")
            v_in, w_in = u.tolist()
            if not (math.isfinite(v_in) and math.isfinite(w_in)):
                bad = (v_in, w_in)
                break
            cols.append(self._period(v_in, w_in))
            pose, failed = self._measure()
            poses.append(pose)
            sdrows[j + 1] = sd
        command = np.array(given, float).reshape(len(given), 2)
        return self._played(np.array(poses), np.array(cols, float), sdrows, failed, bad, command)

    def _played(
        self,
        poses: np.ndarray,
        cols: np.ndarray,
        sdrows: np.ndarray,
        failed: str | None,
        bad: Sequence[float] | None,
        inputs: np.ndarray,
    ) -> PlayedTrial:
        """The PlayedTrial of the P samples measured, `step`'s rows (`_play_closed`,
        `_play_open`): poses (P, 3); the `_command` columns cols and the sensordata rows
        sdrows of the samples (first P rows used, row 0 the reset's); the failure; `bad`,
        the non-finite input that ended the trial unfailed (its step appended as `step`
        reports it: the last pose, no input applied, every channel NaN); the inputs the
        controller gave (the first of them kept: all, or one per period stepped)."""
        got = len(poses)
        cols = cols[:got]
        extras = self._channels(sdrows[:got], cols[:, 3], cols[:, 4], cols[:, 5])
        applied, saturated = cols[:, :2], cols[:, 2]
        self._failed = failed
        if failed is None and bad is not None:
            last = self._failed_result(f"non-finite input u = [{bad[0]}, {bad[1]}]")
            poses = np.concatenate((poses, last.pose[None]))
            applied = np.concatenate((applied, np.zeros((1, 2))))
            saturated = np.concatenate((saturated, np.zeros(1)))
            extras = {
                k: np.concatenate((a, np.asarray(last.extras[k], float)[None]))
                for k, a in extras.items()
            }
            failed = last.failed
        given = len(inputs) if failed is None else len(poses) - 1
        return PlayedTrial(poses, applied, saturated, extras, inputs[:given].copy(), failed)

    def _play_open(
        self,
        inputs: np.ndarray,
        pose0: np.ndarray,
        trial: int,
        motion: StartMotion | None,
    ) -> PlayedTrial | None:
        """`play` of the open-loop inputs (S, 2) on the plain model: the commands computed
        before the physics, the poses and failure checks after it from the stored chassis
        qpos rows (`_poses`), so the Python between two mj_step calls is two row copies.
        The physics may run on past a period the checks fail (a flipped car): those samples
        are dropped, and the next trial resets the plant. None (play it period by period)
        when the start fails or MuJoCo warned in some period (a diverging simulation: which
        period is not known here)."""
        pose, failed = self._reset(pose0, trial, motion)
        if failed is not None:
            return None
        held = inputs[:-1]  # the last sample's input is given, never applied
        finite = np.isfinite(held).all(axis=1)
        bad = None if finite.all() else int(np.argmin(finite))  # the first non-finite row
        n = len(held) if bad is None else bad
        cols = np.zeros((n + 1, 6))  # v, omega, saturated, delta, left, right; row 0 reset
        if n:
            self._commands(inputs[:n], cols[1:])
        v, left, right = cols[1:, 0], cols[1:, 4], cols[1:, 5]
        ctrl, act = self._ctrl, self._act
        table = np.tile(ctrl, (n, 1))
        table[:, act[0]] = left
        table[:, act[1]] = right
        table[:, act[2]] = table[:, act[3]] = v / self.drive_radius
        root, sd = self._root_qpos, self._sd
        qrows = np.empty((n + 1, 7))
        sdrows = np.empty((n + 1, len(sd)))
        sdrows[0] = sd
        m, d, mj_step = self.model, self.data, mujoco.mj_step
        opt, loud = self._opt, self._opt.disableflags
        # `_coarse` inlined: the physics, nothing else between two mj_step calls
        first = self._quiet_steps()
        quiet = loud | _SENSORS_OFF
        try:
            for j in range(n):
                ctrl[:] = table[j]
                if first:
                    opt.disableflags = quiet
                    mj_step(m, d, nstep=first)
                    opt.disableflags = loud
                    mj_step(m, d)
                else:
                    mj_step(m, d, nstep=self.nstep)
                qrows[j + 1] = root
                sdrows[j + 1] = sd
        finally:
            opt.disableflags = loud
        if self._warnings.tobytes() != self._no_warnings:
            return None
        poses, failed = self._poses(pose, qrows[1:])
        nonfinite = None if bad is None else held[bad].tolist()
        return self._played(poses, cols, sdrows, failed, nonfinite, inputs)

    def _poses(self, pose0: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, str | None]:
        """`_measure` of the chassis qpos rows q (R, 7) stored after R periods without a
        MuJoCo warning, in order, up to and including the first row that fails: the poses
        (1 + rows, 3) from the reset's pose0 and the failure. The same bits: the
        arithmetic over all rows at once (elementwise IEEE, in `_measure`'s order), the
        headings through math.atan2 and unwrapped one by one as there; the failing row
        itself goes through `_measure`."""
        poses = np.empty((len(q) + 1, 3))
        poses[0] = pose0
        self._last_pose = pose0
        if not len(q):
            return poses, None
        px, py, pz, qw, qx, qy, qz = q.T
        r0 = 1 - 2 * (qy * qy + qz * qz)
        r3 = 2 * (qx * qy + qw * qz)
        r8 = 1 - 2 * (qx * qx + qy * qy)
        sx, sy, sz = self._axle_offset
        x = poses[1:, 0]
        y = poses[1:, 1]
        np.add(px + r0 * sx + 2 * (qx * qy - qw * qz) * sy, 2 * (qx * qz + qw * qy) * sz, out=x)
        r4 = 1 - 2 * (qx * qx + qz * qz)
        np.add(py + r3 * sx + r4 * sy, 2 * (qy * qz - qw * qx) * sz, out=y)
        atan2, pi, tau = math.atan2, math.pi, 2 * math.pi
        yaws = [atan2(a, b) for a, b in zip(r3.tolist(), r0.tolist(), strict=True)]
        theta: list[float] = []
        th, prev = self._theta, self._yaw
        for now in yaws:
            th += (now - prev + pi) % tau - pi
            theta.append(th)
            prev = now
        poses[1:, 2] = theta
        hx, hy = self._floor_half
        bad = ~(np.isfinite(x) & np.isfinite(y) & np.isfinite(np.array(yaws) + pz))
        bad |= (r8 < FLIP_UP_Z) | ~((pz >= Z_MIN) & (pz <= Z_MAX))
        if hx > 0 and hy > 0:
            bad |= (np.abs(x) > hx) | (np.abs(y) > hy)
        cut = int(np.argmax(bad)) if bad.any() else len(q)
        if cut:  # the state _measure leaves after row cut - 1
            self._theta, self._yaw, self._last_pose = theta[cut - 1], yaws[cut - 1], poses[cut]
        if cut == len(q):
            return poses, None
        pose, failed = self._measure(q=q[cut].tolist(), warnings=False)
        poses[cut + 1] = pose
        return poses[: cut + 2], failed

    def _channels(
        self,
        sd: np.ndarray,
        delta: np.ndarray | float,
        left: np.ndarray | float,
        right: np.ndarray | float,
    ) -> dict[str, np.ndarray | float]:
        """The channels of MUJOCO_CHANNELS from sensordata and the commanded angles (rad):
        the bicycle angle delta and the knuckle targets left, right. The one derivation of
        the channels, over leading axes: R rows sd (R, nsensordata) and angles (R,) give
        channel -> (R, ...) (a played trial's stored rows), one row sd (nsensordata,) and
        angles as numbers give one sample, a number or a (4,) array per channel (`step`).
        The arithmetic is numpy's, elementwise IEEE; the angles go through math.atan2 /
        atan / tan value by value (numpy's SIMD arctan2 and tan may differ from them in the
        last bit), so a value does not depend on how many rows came with it."""
        g = sd.take(self._gather, axis=-1)
        lead = g.shape[:-1]  # (R,) or ()
        hx = g[..., 2:10:2]  # hub velocity along the wheel (wheel frame)
        spin = g[..., 10:14]
        eps2 = SLIP_EPS * SLIP_EPS
        atan2, atan, tan = math.atan2, math.atan, math.tan
        # the CoG's and the four hubs' velocity angles in one pass over their (x, y) pairs
        xy = iter(g[..., :10].ravel().tolist())
        angles = np.array(
            [atan2(y, x) if x * x + y * y > eps2 else 0.0 for x, y in zip(xy, xy, strict=True)],
            float,
        ).reshape(*lead, 5)
        cog, wheelbase = self.cog_distance, self.wheelbase
        kinematic = np.array(
            [atan(cog * tan(d) / wheelbase) for d in np.asarray(delta).ravel().tolist()], float
        ).reshape(lead)
        return {  # [()]: a number for one sample, the (R,) rows as they are
            "delta": delta,
            "delta_cmd_left": left,
            "delta_cmd_right": right,
            "delta_left": g[..., 14][()],
            "delta_right": g[..., 15][()],
            "wheel_speed": spin,
            "sideslip": angles[..., 0][()],
            "sideslip_kinematic": kinematic[()],
            "slip_angle": angles[..., 1:],
            "slip_ratio": (spin * self.wheel_radius - hx) / np.maximum(np.abs(hx), _SLIP_EPS),
            "normal_force": g[..., 16:20],
        }

    def _commands(self, u: np.ndarray, out: np.ndarray) -> None:
        """`_command` of every row of the finite inputs u (P, 2) into out (P, 6), the same
        bits: the rows within the limits take `_command`'s first branch with its
        arithmetic elementwise (IEEE, the same order) and its angles through math.atan,
        math.tan and math.atan2 value by value; the others go through `_command` itself."""
        v, w = u[:, 0], u[:, 1]
        within = inside(v, w, *self._limits)
        L, half = self.wheelbase, 0.5 * self.track
        atan, tan, atan2 = math.atan, math.tan, math.atan2
        idx = np.flatnonzero(within)
        vi, wi = v[idx], w[idx]
        with np.errstate(divide="ignore", invalid="ignore"):  # v ~ 0 rows take delta = 0
            ratio = (wi * L / vi).tolist()
        moving = (np.abs(vi) >= V_EPS).tolist()
        delta = [atan(r) if go else 0.0 for r, go in zip(ratio, moving, strict=True)]
        t = np.array([tan(d) for d in delta])
        lt, ht = (L * t).tolist(), half * t
        rows = out[idx]
        rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3] = vi, wi, 0.0, delta
        rows[:, 4] = [atan2(a, b) for a, b in zip(lt, (L - ht).tolist(), strict=True)]
        rows[:, 5] = [atan2(a, b) for a, b in zip(lt, (L + ht).tolist(), strict=True)]
        out[idx] = rows
        for j in np.flatnonzero(~within).tolist():
            out[j] = self._command(float(v[j]), float(w[j]))

    # -- stepping ----------------------------------------------------------------------

    def _plain(self) -> bool:
        """Whether a period is `_coarse`: no physics hooks, no friction patch active in this
        trial, no tyre model (else `_advance` steps it finely)."""
        return not (self._hooks or self._patches or self.tyre is not None)

    def _quiet_steps(self) -> int:
        """How many of a period's physics steps run with MuJoCo's sensor stage off: all but
        the last (module docstring), none if the model has it off already or has engine
        plugins (which may read the sensors during the dynamics)."""
        return 0 if self._opt.disableflags & _SENSORS_OFF else self._quiet

    def _coarse(self) -> None:
        """One control period of the plain model: nstep physics steps, the first
        `_quiet_steps` of them with the sensor stage off."""
        m, d, opt, quiet = self.model, self.data, self._opt, self._quiet_steps()
        if not quiet:
            mujoco.mj_step(m, d, nstep=self.nstep)
            return
        loud = opt.disableflags
        opt.disableflags = loud | _SENSORS_OFF
        try:
            mujoco.mj_step(m, d, nstep=quiet)
        finally:
            opt.disableflags = loud
        mujoco.mj_step(m, d, nstep=self.nstep - quiet)

    def _advance(self) -> None:
        """One control period: nstep physics steps, fine-grained only when needed."""
        m, d = self.model, self.data
        tyre = self.tyre
        fine = bool(self._hooks) or tyre is not None
        if self._patches:
            fine = self._update_patch_friction(reach=self._reach()) or fine
        if not fine:
            self._coarse()
            return
        hooks = self._hooks
        patches = bool(self._patches)
        for _ in range(self.nstep):
            if patches:
                self._update_patch_friction()
            for hook in hooks:
                hook(m, d)
            if tyre is None:
                mujoco.mj_step(m, d)
            else:  # mj_step split so that the tyre sees this step's velocities
                tyre.place(m, d)
                mujoco.mj_step1(m, d)
                tyre.apply(m, d)
                mujoco.mj_step2(m, d)

    def _reach(self) -> float:
        """m, bound on how far any wheel can travel during the coming control period."""
        qv = self._qvel
        a = self._vadr_root
        speed = math.sqrt(qv[a] ** 2 + qv[a + 1] ** 2 + qv[a + 2] ** 2)
        spin = math.sqrt(qv[a + 3] ** 2 + qv[a + 4] ** 2 + qv[a + 5] ** 2)
        t = self.control_period
        return (
            (speed + WHEEL_REACH_ARM * spin) * t
            + 0.5 * PATCH_REACH_ACC * t * t
            + PATCH_REACH_MARGIN
        )

    def _update_patch_friction(self, reach: float = -1.0) -> bool:
        """Set each tyre's mu to the surface under its centre: the trial's floor mu, or the
        last patch listed that contains it. Uses geom_xpos (positions of the last
        kinematics pass, at most one timestep old). Returns whether some wheel is within
        `reach` (m) of a patch edge, i.e. may change surface during the coming period."""
        xp = self._geom_xpos
        near = False
        for i, g in enumerate(self._tyre):
            x, y = xp[g, 0], xp[g, 1]
            mu = self._trial_mu
            for patch in self._patches:
                if patch.contains(x, y):
                    mu = patch.friction * self._grip
                if reach >= 0 and not near and patch.edge_distance(x, y) < reach:
                    near = True
            if mu != self._wheel_mu[i]:
                self._geom_friction[g, 0] = mu
                self._wheel_mu[i] = mu
        return near

    # -- measurement -------------------------------------------------------------------

    def _measure(
        self, first: bool = False, q: list[float] | None = None, warnings: bool = True
    ) -> tuple[np.ndarray, str | None]:
        """Rear-axle [x, y, theta] at the current qpos (theta unwrapped over the trial) and
        why the trial cannot go on, if so: non-finite state, a MuJoCo warning (MuJoCo checks
        qpos, qvel and qacc every step and resets on a bad value), flipped, off the floor.
        q: the chassis' 7 qpos values stored after a period (`play`) instead of the current
        ones; warnings=False: MuJoCo's warning counts are known to have been zero then."""
        px, py, pz, qw, qx, qy, qz = self._root_qpos.tolist() if q is None else q
        # the entries of sim.robots.chassis.mat_from_quat used here (r0..r5 and r8), its
        # expressions inlined
        r0 = 1 - 2 * (qy * qy + qz * qz)
        r1 = 2 * (qx * qy - qw * qz)
        r2 = 2 * (qx * qz + qw * qy)
        r3 = 2 * (qx * qy + qw * qz)
        r4 = 1 - 2 * (qx * qx + qz * qz)
        r5 = 2 * (qy * qz - qw * qx)
        r8 = 1 - 2 * (qx * qx + qy * qy)  # world z of the chassis z axis
        sx, sy, sz = self._axle_offset
        x = px + r0 * sx + r1 * sy + r2 * sz
        y = py + r3 * sx + r4 * sy + r5 * sz
        yaw = math.atan2(r3, r0)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw + pz)):
            return self._last_pose.copy(), "non-finite MuJoCo state"
        step = yaw - (self._theta if first else self._yaw)
        self._theta += (step + math.pi) % (2 * math.pi) - math.pi
        self._yaw = yaw
        pose = np.array((x, y, self._theta))
        self._last_pose = pose
        failed = None
        hx, hy = self._floor_half
        if warnings and self._warnings.tobytes() != self._no_warnings:
            which = [
                f"{_WARNING_NAMES[i]} x{n}" for i, n in enumerate(self._warnings.tolist()) if n
            ]
            failed = f"MuJoCo warning {', '.join(which)} (simulation diverged)"
        elif r8 < FLIP_UP_Z:
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, r8))))
            failed = f"car flipped: chassis tilted {tilt:.0f} deg from upright"
        elif hx > 0 and hy > 0 and (abs(x) > hx or abs(y) > hy):
            failed = (
                f"car left the floor: rear axle at ({x:.2f}, {y:.2f}) m, "
                f"floor is +-{hx:g} x +-{hy:g} m"
            )
        elif not Z_MIN <= pz <= Z_MAX:
            failed = f"car left the floor: chassis height {pz:.3f} m"
        return pose, failed

    def _failed_result(self, reason: str) -> StepResult:
        self._failed = reason
        extras = extras_template(self.channels)
        return StepResult(self._last_pose.copy(), np.zeros(2), False, extras, reason)


__all__ = [
    "DEFAULT_MODEL_PATH",
    "MUJOCO_WARNINGS",
    "MUJOCO_CHANNELS",
    "FrictionPatch",
    "MujocoPlant",
    "Payload",
    "WHEELS",
    "add_payload",
    "load_model",
]
