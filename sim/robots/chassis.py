"""What every MuJoCo robot of the rig shares about its chassis, written once: the free joint
'root' and the 'rear_axle' site its pose is measured at, the floor plane, the sensors by
name, and the rigid motions that set a settled robot down at a start pose (at rest or
rolling). The car (sim/robots/jetracer) and the differential drive (sim/robots/diffdrive)
call these; each keeps what is its own (steering, wheels, actuators).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from ilc.errors import JetracerError


def mat_from_quat(q: Sequence[float]) -> tuple[float, ...]:
    """Row-major 3x3 rotation of the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q
    return (
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    )  # fmt: skip


def chassis_frame(m: mujoco.MjModel) -> tuple[int, int, int, tuple[float, float, float]]:
    """(chassis body id, root qpos address, root dof address, the rear_axle site's position
    in the chassis frame, m) of a model whose 'chassis' rides a free joint 'root' and
    carries the site 'rear_axle' with the chassis' axes."""
    body = m.body("chassis").id
    jnt = m.joint("root")
    if int(jnt.type[0]) != mujoco.mjtJoint.mjJNT_FREE:
        raise JetracerError("model joint 'root' must be a free joint")
    site = m.site("rear_axle")
    if site.bodyid[0] != body or not np.allclose(site.quat, [1, 0, 0, 0]):
        raise JetracerError("model site 'rear_axle' must sit on 'chassis' with its axes")
    return body, int(jnt.qposadr[0]), int(jnt.dofadr[0]), tuple(float(c) for c in site.pos)


def floor_half(m: mujoco.MjModel) -> tuple[float, float]:
    """The half sizes (m; 0 = infinite) of the model's plane 'floor'."""
    floor = m.geom("floor")
    if int(floor.type[0]) != mujoco.mjtGeom.mjGEOM_PLANE:
        raise JetracerError("model geom 'floor' must be a plane (docs/theory.md §9)")
    return float(floor.size[0]), float(floor.size[1])


def sensor_adr(m: mujoco.MjModel, name: str, dim: int) -> int:
    """The sensordata address of sensor `name`, which must have `dim` values."""
    s = m.sensor(name)
    if s.dim[0] != dim:
        raise JetracerError(f"model sensor {name!r} has dim {s.dim[0]}, expected {dim}")
    return int(s.adr[0])


def drop_to_floor(m: mujoco.MjModel, d: mujoco.MjData, qadr: int, geoms: Sequence[int]) -> None:
    """From reset data: the root raised so that the lowest of the sphere `geoms` just
    touches z = 0 (where a settling run starts)."""
    mujoco.mj_resetData(m, d)
    d.qpos[qadr + 2] = 0.0
    mujoco.mj_kinematics(m, d)
    bottom = float(np.min(d.geom_xpos[geoms, 2] - m.geom_size[geoms, 0]))
    d.qpos[qadr + 2] = -bottom


def check_start(pose0: np.ndarray, trial: int) -> np.ndarray:
    """pose0 as 3 finite floats [x, y, theta]; trial an integer >= 1."""
    pose0 = np.asarray(pose0, float)
    if pose0.shape != (3,) or not np.all(np.isfinite(pose0)):
        raise JetracerError(f"start pose must be 3 finite numbers [x, y, theta], got {pose0}")
    if int(trial) != trial or trial < 1:
        raise ValueError(f"trial must be an integer >= 1, got {trial}")
    return pose0


def place(
    settled: np.ndarray, qadr: int, axle: tuple[float, float, float], pose0: np.ndarray
) -> tuple[np.ndarray, tuple[float, float]]:
    """qpos of the settled robot moved so its rear axle (site offset `axle`) is at pose0,
    and where the chassis origin then lies from the axle (world frame, m): the planar rigid
    motion mapping the settled axle (a, yaw_s) onto pose0."""
    qs, q = settled, qadr
    qpos = qs.copy()
    r = mat_from_quat(qs[q + 3 : q + 7])
    sx, sy, sz = axle
    ax = qs[q] + r[0] * sx + r[1] * sy + r[2] * sz
    ay = qs[q + 1] + r[3] * sx + r[4] * sy + r[5] * sz
    dpsi = float(pose0[2]) - math.atan2(r[3], r[0])
    c, s = math.cos(dpsi), math.sin(dpsi)
    bx, by = qs[q] - ax, qs[q + 1] - ay
    qpos[q] = pose0[0] + c * bx - s * by
    qpos[q + 1] = pose0[1] + s * bx + c * by
    qz = np.array([math.cos(0.5 * dpsi), 0.0, 0.0, math.sin(0.5 * dpsi)])
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, qz, qs[q + 3 : q + 7])
    qpos[q + 3 : q + 7] = quat
    return qpos, (c * bx - s * by, s * bx + c * by)


def roll(d: mujoco.MjData, vadr: int, v: float, w: float, theta: float, origin) -> None:
    """The root's velocities of a robot driving with (v, omega): the rear axle at v along
    theta, the chassis turning at omega (its origin, `origin` m from the axle in the world
    frame, moves with v + omega x r)."""
    d.qvel[vadr] = v * math.cos(theta) - w * origin[1]
    d.qvel[vadr + 1] = v * math.sin(theta) + w * origin[0]
    d.qvel[vadr + 5] = w  # the free joint's angular velocity is in the chassis frame (z up)
