"""The MuJoCo differential-drive robot (diffdrive.xml) behind the Plant interface of
sim/robots/plant.py.

The learner's input u = [v, omega] is the unicycle's (eq. 23) and maps to the two wheel
speeds w_left, w_right = (v -+ omega b / 2) / r (track b, wheel radius r, both read from the
model file), the speed commands of the two DC motors. A wheel command beyond the motors'
range (the actuators' ctrlrange) scales both commands by the same factor, so the commanded
curvature omega / v is kept and the robot drives the same path slower; `applied` is the
(v, omega) of the scaled commands, `saturated` says that the limit clipped. There is no
steering: the robot turns in place (v = 0) and drives the paper's Lissajous (Sec. 5.2).

One control period = an integer number of physics steps with the commands held (zero-order
hold, as the robot's 60 ms loop), the sensor stage on only in the last of them (nothing
reads the sensors in between: the same bits at less physics, as sim/robots/jetracer/plant.py). The
pose is the axle midpoint (site "rear_axle") at the end of the period; the channels
(DIFFDRIVE_CHANNELS, registered in sim/robots/channels.py) are derived from the stored sensor rows
by one function, `_channels`, for a step and for a whole played trial alike.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ilc.errors import JetracerError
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
from sim.robots.diffdrive.limits import wheel_commands
from sim.robots.diffdrive.params import DiffDriveParams
from sim.robots.jetracer.plant import capture_mujoco_warnings, mjcf_error
from sim.robots.plant import PlayedTrial, StartMotion, StepResult, World, conforms

if TYPE_CHECKING:
    from sim.robots.params import PlantParams
    from sim.scenario.config import Scenario

ROBOT = robot("diffdrive")  # its entry in the registry (sim/robots)
# the extras every step reports (units, shapes and meaning: sim/robots/channels.py)
DIFFDRIVE_CHANNELS = ROBOT.channels

SETTLE_TIME = 0.6  # s, zero-input settle on the tyres and caster at construction
SLIP_EPS = 0.05  # m/s, speed floor of the slip angle / ratio: below it the angle is 0
FLIP_UP_Z = 0.25  # 1, failed when the chassis z axis' world z component is below this
Z_MAX = 0.5  # m, failed when the chassis origin (axle height) is above this (airborne)
Z_MIN = -0.05  # m, failed when the chassis origin is below this (fell through the floor)

_SENSORS_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
_WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING)))
_SIDES = ("left", "right")


def load_model(path: Path) -> mujoco.MjModel:
    """Compile the MJCF at `path` (a missing or malformed file is a JetracerError), with
    MuJoCo's warnings counted by sim.robots.jetracer.plant.MUJOCO_WARNINGS instead of printed."""
    capture_mujoco_warnings()
    path = Path(path)
    if not path.is_file():
        raise JetracerError(
            f"model file {path} not found; set plant.model to an MJCF file "
            "(default: the packaged diffdrive.xml)"
        )
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise JetracerError(f"model file {path} is not valid MJCF: {mjcf_error(exc)}") from None


def make(scenario: Scenario, params: PlantParams) -> DiffDrivePlant:
    """The registry's factory (sim.robots.Robot.factory): the robot of a scenario, from the
    [plant] keys that apply to it (friction_random is drawn into friction_per_trial by
    sim.run.build; no model: the packaged diffdrive.xml)."""
    del scenario  # the [vehicle] is the car's; the robot's geometry is its model file's
    return DiffDrivePlant(
        DiffDriveParams(
            control_period=params.control_period,
            friction=params.friction,
            friction_per_trial=params.friction_per_trial,
            model=params.model,
            start=params.start,
        )
    )


class DiffDrivePlant:
    """Plant protocol (and TrialPlayer) over the MJCF differential-drive robot; timing and
    the input map: module doc. Elements are looked up by name once here; `model` and `data`
    are exposed for tests and figures."""

    name = ROBOT.kind
    channels = DIFFDRIVE_CHANNELS
    plays_trials = True  # sim.robots.plant.TrialPlayer

    def __init__(self, params: DiffDriveParams | None = None) -> None:
        params = DiffDriveParams() if params is None else params
        if not isinstance(params, DiffDriveParams):
            raise JetracerError(f"DiffDrivePlant takes DiffDriveParams, got {params!r}")
        self.params = params
        self.model_path = params.model_path
        self.model = m = load_model(params.model_path)
        self.data = d = mujoco.MjData(m)
        n = round(params.control_period / m.opt.timestep)
        if n < 1 or abs(n * m.opt.timestep - params.control_period) > 1e-9 * params.control_period:
            raise JetracerError(
                f"plant control_period {params.control_period} s is not an integer multiple of "
                f"the model timestep {m.opt.timestep} s"
            )
        self.nstep = n
        self.control_period = n * m.opt.timestep  # s
        try:
            self._lookup(m)
        except KeyError as exc:
            raise JetracerError(
                f"model file {params.model_path} lacks an element the plant needs: {exc}"
            ) from None
        self._root_qpos = d.qpos[self._qadr_root : self._qadr_root + 7]
        self._sd = d.sensordata
        self._warnings = d.warning.number
        self._no_warnings = np.zeros_like(self._warnings).tobytes()
        self._quiet = n - 1 if m.nplugin == 0 else 0
        self._settled_qpos = self._settle()
        self._theta = 0.0
        self._yaw = 0.0
        self._failed: str | None = None
        self._last_pose = np.zeros(3)

    # -- construction ------------------------------------------------------------------

    def _lookup(self, m: mujoco.MjModel) -> None:
        """Ids, addresses and the geometry of every element the plant uses, by name."""
        # m, the axle in the chassis frame
        self._body_chassis, self._qadr_root, self._vadr_root, self._axle_offset = chassis_frame(m)
        wheels = [m.body(f"wheel_{s}") for s in _SIDES]
        for s, b in zip(_SIDES, wheels, strict=True):
            if b.parentid[0] != self._body_chassis:
                raise JetracerError(f"model body 'wheel_{s}' must be a child of 'chassis'")
            if abs(float(b.pos[0]) - self._axle_offset[0]) > 1e-9:
                raise JetracerError(f"model body 'wheel_{s}' must sit on the axle (site x)")
        #: m, between the two wheel centres (the unicycle map's b)
        self.track = float(wheels[0].pos[1] - wheels[1].pos[1])
        if not self.track > 0:
            raise JetracerError("model body 'wheel_left' must lie left (+y) of 'wheel_right'")
        tyres = [m.geom(f"tyre_{s}") for s in _SIDES]
        if any(int(t.type[0]) != mujoco.mjtGeom.mjGEOM_SPHERE for t in tyres):
            raise JetracerError("model tyre geoms must be spheres (docs/theory.md §9)")
        self._tyre = [t.id for t in tyres]
        self.wheel_radius = float(tyres[0].size[0])  # m
        # per wheel the speed loop's proportional (velocity) and integral (intvelocity)
        # actuators, both commanded with the wheel speed (diffdrive.xml)
        self._act = [m.actuator(f"motor_{s}").id for s in _SIDES]
        self._act_i = [m.actuator(f"motor_{s}_i").id for s in _SIDES]
        self._actadr = [int(m.actuator_actadr[a]) for a in self._act_i]
        if min(self._actadr) < 0:
            raise JetracerError("model actuators 'motor_*_i' must be intvelocity actuators")
        self._qadr_spin = [int(m.joint(f"spin_{s}").qposadr[0]) for s in _SIDES]
        ranges = m.actuator_ctrlrange[self._act + self._act_i]
        #: rad/s, the largest wheel speed both motors reach both ways (their ctrlrange)
        self.wheel_speed_max = float(np.min(np.abs(ranges)))
        self._vadr_spin = [int(m.joint(f"spin_{s}").dofadr[0]) for s in _SIDES]
        self._floor_half = floor_half(m)

        def adr(name: str, dim: int) -> int:
            return sensor_adr(m, name, dim)

        axle = adr("axle_vel", 3)
        hubs = [adr(f"hub_{s}_vel", 3) for s in _SIDES]
        spins = [adr(f"spin_{s}_vel", 1) for s in _SIDES]
        contacts = [adr(f"{g}_contact", 7) for g in ("tyre_left", "tyre_right", "caster")]
        self._s_hub = hubs
        # sensordata columns `_channels` reads: axle vx, vy; hub vx left, right; spins;
        # normal forces (contact slot = [found, f_normal, f_t1, f_t2, px, py, pz])
        self._gather = np.array(
            (axle, axle + 1, hubs[0], hubs[1], *spins, *(a + 1 for a in contacts)), np.intp
        )

    def _settle(self) -> np.ndarray:
        """qpos of the robot resting on its wheels and caster at the origin, heading +x: the
        chassis dropped from where the lowest geom just touches z = 0, left SETTLE_TIME with
        the motors holding the wheels still (deterministic)."""
        m, d = self.model, self.data
        drop_to_floor(m, d, self._qadr_root, [*self._tyre, m.geom("caster").id])
        self._set_friction(self.params.friction)
        mujoco.mj_step(m, d, nstep=round(SETTLE_TIME / m.opt.timestep))
        if not np.all(np.isfinite(d.qpos)) or self._warnings.any():
            raise JetracerError(f"model {self.params.model_path} does not settle on its wheels")
        return d.qpos.copy()

    def _set_friction(self, mu: float) -> None:
        for g in self._tyre:
            self.model.geom_friction[g, 0] = mu

    # -- Plant protocol ----------------------------------------------------------------

    def world(self) -> World:
        """The robot of the model file (drawn from its geoms). wheelbase: the caster's
        distance ahead of the axle (the robot's length scale for a box drawing)."""
        caster = float(self.model.geom("caster").pos[0]) - self._axle_offset[0]
        return World(self.name, caster, self.track, self.model_path, model=self.model)

    def reset(self, pose0: np.ndarray, trial: int, motion: StartMotion | None = None) -> StepResult:
        """Place the settled robot with its axle midpoint at pose0 = [x, y, theta] (m, m,
        rad), at rest or rolling with `motion` (v, omega; its delta is ignored: no
        steering), on trial `trial`'s floor mu (1-based); returns the first sample."""
        pose, failed = self._reset(pose0, trial, motion)
        row = self._channels(self._sd[None, :], np.zeros((1, 2)))
        return StepResult(pose, np.zeros(2), False, _row(row, 0), failed)

    def _reset(
        self, pose0: np.ndarray, trial: int, motion: StartMotion | None
    ) -> tuple[np.ndarray, str | None]:
        pose0 = check_start(pose0, trial)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        qpos, origin = self._place(pose0)
        d.qpos[:] = qpos
        d.qvel[:] = 0.0
        self._set_friction(self.params.friction_for_trial(int(trial)))
        if motion is not None:
            self._set_rolling(motion, float(pose0[2]), origin)
        for adr, q in zip(self._actadr, self._qadr_spin, strict=True):
            d.act[adr] = d.qpos[q]  # the speed loops' integrators start without an error
        mujoco.mj_forward(m, d)
        self._yaw = 0.0
        self._theta = float(pose0[2])
        pose, failed = self._measure(first=True)
        self._failed = failed
        return pose, failed

    def _place(self, pose0: np.ndarray) -> tuple[np.ndarray, tuple[float, float]]:
        """qpos of the settled robot moved so that its axle midpoint is at pose0, and the
        chassis origin's offset from the axle then (world frame, m): sim.robots.chassis."""
        return place(self._settled_qpos, self._qadr_root, self._axle_offset, pose0)

    def _set_rolling(self, motion: StartMotion, theta: float, origin: tuple[float, float]) -> None:
        """Velocities of a robot already driving with (v, omega): the axle midpoint at v along
        theta, the chassis turning at omega, each wheel spinning at its hub's forward speed
        over r (no slip)."""
        m, d = self.model, self.data
        roll(d, self._vadr_root, float(motion.v), float(motion.omega), theta, origin)
        mujoco.mj_forward(m, d)
        for k, hub in enumerate(self._s_hub):
            d.qvel[self._vadr_spin[k]] = d.sensordata[hub] / self.wheel_radius

    def command(self, v: float, omega: float) -> tuple[float, float, bool, float, float]:
        """`wheel_commands` with this robot's track, wheel radius and wheel-speed limit."""
        return wheel_commands(v, omega, self.track, self.wheel_radius, self.wheel_speed_max)

    def step(self, u: np.ndarray) -> StepResult:
        """Hold u = [v, omega] (m/s, rad/s) for one control period (module doc)."""
        u = np.asarray(u, float)
        if u.shape != (2,):
            raise ValueError(f"input u must have shape (2,) [v, omega], got {u.shape}")
        if self._failed is not None:
            return self._failed_result(self._failed)
        v_in, w_in = u.tolist()
        if not (math.isfinite(v_in) and math.isfinite(w_in)):
            return self._failed_result(f"non-finite input u = [{v_in}, {w_in}]")
        v, w, saturated, left, right = self.command(v_in, w_in)
        self._advance(left, right)
        pose, failed = self._measure()
        self._failed = failed
        row = self._channels(self._sd[None, :], np.array([[left, right]]))
        return StepResult(pose, np.array((v, w)), saturated, _row(row, 0), failed)

    # -- a whole trial -----------------------------------------------------------------

    def play(
        self,
        controller: TrialController,
        time: np.ndarray,
        pose0: np.ndarray,
        trial: int,
        motion: StartMotion | None = None,
    ) -> PlayedTrial:
        """One trial on the grid `time` (sim.robots.plant.TrialPlayer): the bits of reset + step,
        without a StepResult or channel dict per period (the sensor rows are stored and the
        channels derived once); an open-loop controller's inputs are taken before the trial."""
        time = np.asarray(time, float)
        n = len(time)
        table = None
        if conforms(controller, OpenLoop):
            table = np.asarray(controller.open_loop_inputs(time), float)
        pose, failed = self._reset(pose0, trial, motion)
        sd = self._sd
        sdrows = np.empty((n, len(sd)))
        sdrows[0] = sd
        poses = [pose]
        given: list[np.ndarray] = []
        cols = [(0.0, 0.0, 0.0, 0.0, 0.0)]  # v, omega, saturated, left, right
        times = time.tolist()
        bad = None
        for j in range(n):
            if failed is not None:
                break
            u = table[j] if table is not None else np.asarray(controller(times[j], pose), float)
            given.append(u)
            if j == n - 1:
                break
            if u.shape != (2,):
                raise ValueError(f"input u must have shape (2,) [v, omega], got {u.shape}")
            v_in, w_in = u.tolist()
            if not (math.isfinite(v_in) and math.isfinite(w_in)):
                bad = (v_in, w_in)
                break
            c = self.command(v_in, w_in)
            cols.append(c)
            self._advance(c[3], c[4])
            pose, failed = self._measure()
            poses.append(pose)
            sdrows[j + 1] = sd
        got = len(poses)
        cols_arr = np.array(cols, float)
        extras = self._channels(sdrows[:got], cols_arr[:, 3:5])
        applied, saturated = cols_arr[:, :2], cols_arr[:, 2]
        self._failed = failed
        pose_rows = np.array(poses)
        if bad is not None:  # the step that got the non-finite input, as `step` reports it
            last = self._failed_result(f"non-finite input u = [{bad[0]}, {bad[1]}]")
            pose_rows = np.concatenate((pose_rows, last.pose[None]))
            applied = np.concatenate((applied, np.zeros((1, 2))))
            saturated = np.concatenate((saturated, np.zeros(1)))
            extras = {
                k: np.concatenate((a, np.asarray(last.extras[k], float)[None]))
                for k, a in extras.items()
            }
            failed = last.failed
        command = np.array(given, float).reshape(len(given), 2)
        return PlayedTrial(pose_rows, applied, saturated, extras, command, failed)

    # -- stepping and measurement ------------------------------------------------------

    def _advance(self, left: float, right: float) -> None:
        """One control period with the wheel commands (rad/s) held: nstep physics steps,
        all but the last with the sensor stage off (module doc)."""
        m, d, opt = self.model, self.data, self.model.opt
        ctrl, a, ai = d.ctrl, self._act, self._act_i
        ctrl[a[0]] = ctrl[ai[0]] = left
        ctrl[a[1]] = ctrl[ai[1]] = right
        quiet = 0 if opt.disableflags & _SENSORS_OFF else self._quiet
        if quiet:
            loud = opt.disableflags
            opt.disableflags = loud | _SENSORS_OFF
            try:
                mujoco.mj_step(m, d, nstep=quiet)
            finally:
                opt.disableflags = loud
        mujoco.mj_step(m, d, nstep=self.nstep - quiet)

    def _measure(self, first: bool = False) -> tuple[np.ndarray, str | None]:
        """Axle-midpoint [x, y, theta] at the current qpos (theta unwrapped over the trial)
        and why the trial cannot go on, if so: non-finite state, a MuJoCo warning, tipped
        over, off the floor."""
        px, py, pz, qw, qx, qy, qz = self._root_qpos.tolist()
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
        hx, hy = self._floor_half
        failed = None
        if self._warnings.tobytes() != self._no_warnings:
            which = [
                f"{_WARNING_NAMES[i]} x{n}" for i, n in enumerate(self._warnings.tolist()) if n
            ]
            failed = f"MuJoCo warning {', '.join(which)} (simulation diverged)"
        elif r8 < FLIP_UP_Z:
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, r8))))
            failed = f"robot tipped over: chassis tilted {tilt:.0f} deg from upright"
        elif hx > 0 and hy > 0 and (abs(x) > hx or abs(y) > hy):
            failed = (
                f"robot left the floor: axle at ({x:.2f}, {y:.2f}) m, "
                f"floor is +-{hx:g} x +-{hy:g} m"
            )
        elif not Z_MIN <= pz <= Z_MAX:
            failed = f"robot left the floor: chassis height {pz:.3f} m"
        return pose, failed

    def _channels(self, sdrows: np.ndarray, command: np.ndarray) -> dict[str, np.ndarray]:
        """DIFFDRIVE_CHANNELS of R sensor rows (R, nsensordata) and the wheel commands
        (R, 2), channel -> (R, ...): the one derivation, for a step (R = 1) and a trial.
        The slip angle goes through math.atan2 value by value (numpy's SIMD arctan2 may
        differ in the last bit between array lengths)."""
        g = sdrows[:, self._gather]
        vx, vy = g[:, 0].tolist(), g[:, 1].tolist()
        eps, eps2, r = SLIP_EPS, SLIP_EPS * SLIP_EPS, self.wheel_radius
        angle = [
            math.atan2(b, a) if a * a + b * b > eps2 else 0.0 for a, b in zip(vx, vy, strict=True)
        ]
        hub, spin = g[:, 2:4], g[:, 4:6]
        return {
            "drive_command": np.array(command, float),
            "drive_speed": spin,
            "axle_slip_angle": np.array(angle, float),
            "drive_slip_ratio": (spin * r - hub) / np.maximum(np.abs(hub), eps),
            "drive_normal_force": g[:, 6:9],
        }

    def _failed_result(self, reason: str) -> StepResult:
        self._failed = reason
        return StepResult(
            self._last_pose.copy(), np.zeros(2), False, extras_template(self.channels), reason
        )


def _row(channels: dict[str, np.ndarray], j: int) -> dict[str, np.ndarray]:
    """Row j of each channel of `_channels` (a float for a scalar channel)."""
    return {k: (float(a[j]) if a.ndim == 1 else a[j].copy()) for k, a in channels.items()}


__all__ = ["DIFFDRIVE_CHANNELS", "DiffDrivePlant", "make"]
