"""Every run streamed to a rerun recording (.rrd); all of the project's rerun calls live here.

A `Recorder` is attached to `sim.experiment.run_experiment` through its `on_trial` callback:
each finished trial is sent with one `send_columns` call per entity and flushed, so a run
killed mid-way leaves every finished trial readable. The file carries a default blueprint
(the views below) and the run's properties; log time is disabled and the recording id is the
run id, so identical runs record identical data (chunk and row ids still differ).

Timelines: `time` (duration, s within a trial) and `trial` (sequence, 1-based).

Entities (NNN = trial number, zero-padded; trial last in the path, so rows of different
trials never overwrite each other and views filter with a trailing `/**`):

- /reference/path, /reference/start        static LineStrips2D / Points2D, x-y (m)
- /trials/path/trial_NNN                   static LineStrips2D, the trial's x-y path (m)
- /signals/error/trial_NNN                 e_x (m), e_y (m), e_theta (rad) on `time`
- /signals/input/trial_NNN                 v (m/s), omega (rad/s), v_applied, omega_applied,
                                           delta, delta_cmd_left/right, delta_left/right (rad),
                                           wheel_speed_fl..rr (rad/s), saturated (0/1):
                                           those present
- /signals/sector/trial_NNN                active sector (controller) index, 0-based
- /signals/slip/trial_NNN                  tyres: sideslip, sideslip_kinematic,
                                           slip_angle_fl..rr (rad), slip_ratio_fl..rr (1),
                                           normal_force_fl..rr (N)
- /signals/other/trial_NNN                 any other extra a plant reports, by its key
- /metrics/<name>                          rms_error, max_error, rms_position_error,
                                           final_error, wall_time: one row per trial on `trial`
- /metrics/other                           the other numeric metrics (saturated_fraction,
                                           plant metrics), one channel each, on `trial`
- /convergence/log10_rms_error             static BarChart of log10 rms_error over trials
                                           (Figs. 7, 11: a log scale; re-logged every trial)
- /error_surface/log10_norm                static Tensor (trial, time) of log10 ||e||, rows =
                                           trials (Figs. 6, 10; at most SURFACE_MAX_COLUMNS);
                                           re-logged after trial 1, every SURFACE_EVERY-th,
                                           the last, and at close()
- /world/floor, /world/patches/patch_I     static Boxes3D: floor and friction patches
- /world/reference, /world/paths/trial_NNN static LineStrips3D on the floor (the paths
                                           of the animated trials)
- /world/car/trial_NNN                     Transform3D on `time` (rear-axle pose x, y, theta)
                                           and the body's shapes (static, car frame)
- /world/car/trial_NNN/wheel_XX            Transform3D on `time` (steer, spin) and the
                                           wheel's shapes (static, wheel frame)

Channels that a plant does not report are not logged. Signal rows are one per sample.
/reference and /trials carry a static Transform3D mirroring y, because 2D views draw y
down: the x-y view then shows y up; the logged values are the plain x, y (m).
With `connect`, the same stream also goes live to a viewer (gRPC); the file is written
either way.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings
from scipy.spatial.transform import Rotation

from ilc.errors import JetracerError
from ilc.trial import TrialData
from sim.colors import REFERENCE_RGB, grade, to_rgb8, trial_grade, trial_rgb8
from sim.references import ReferenceSamples
from sim.vehicle import ackermann_angles

APP_ID = "jetracer-ilc"
SURFACE_MAX_COLUMNS = 300  # time columns of the error surface (samples are picked evenly)
# the error surface is re-logged after trial 1, every SURFACE_EVERY-th, the last (and a
# failed one) and at close(): re-sending the whole (trial, time) tensor after every trial
# was a tenth of the recorder's time; a killed run's surface lacks at most the
# SURFACE_EVERY - 1 trials before the kill (their signals are all in the file)
SURFACE_EVERY = 5
WHEELS = ("fl", "fr", "rl", "rr")  # order of every per-wheel channel
LOG10_FLOOR = 1e-12  # ||e|| below this is drawn as this in the log10 views

# (channel name, source key, column or None). Source "input" is TrialData.input, the
# others are keys of TrialData.extras. A channel is logged when its source is present.
Channel = tuple[str, str, int | None]
ERROR_CHANNELS: tuple[Channel, ...] = (
    ("e_x", "error", 0),
    ("e_y", "error", 1),
    ("e_theta", "error", 2),
)
INPUT_CHANNELS: tuple[Channel, ...] = (
    ("v", "input", 0),
    ("omega", "input", 1),
    ("v_applied", "applied_input", 0),
    ("omega_applied", "applied_input", 1),
    ("delta", "delta", None),
    ("delta_cmd_left", "delta_cmd_left", None),
    ("delta_cmd_right", "delta_cmd_right", None),
    ("delta_left", "delta_left", None),
    ("delta_right", "delta_right", None),
    *((f"wheel_speed_{w}", "wheel_speed", i) for i, w in enumerate(WHEELS)),
    ("saturated", "saturated", None),  # 1 where a vehicle limit clipped the input
)
SECTOR_CHANNELS: tuple[Channel, ...] = (("sector", "sector", None),)
# The tyre channels: slip and the contact normal forces (one entity: fewer calls per trial).
SLIP_CHANNELS: tuple[Channel, ...] = (
    ("sideslip", "sideslip", None),
    ("sideslip_kinematic", "sideslip_kinematic", None),
    *((f"slip_angle_{w}", "slip_angle", i) for i, w in enumerate(WHEELS)),
    *((f"slip_ratio_{w}", "slip_ratio", i) for i, w in enumerate(WHEELS)),
    *((f"normal_force_{w}", "normal_force", i) for i, w in enumerate(WHEELS)),
)
SIGNAL_GROUPS: dict[str, tuple[Channel, ...]] = {
    "error": ERROR_CHANNELS,
    "input": INPUT_CHANNELS,
    "sector": SECTOR_CHANNELS,
    "slip": SLIP_CHANNELS,
}
METRIC_ORDER = ("rms_error", "max_error", "rms_position_error", "final_error", "wall_time")


@dataclass(frozen=True)
class WorldSpec:
    """What the 3D world view draws: the plant's car, the floor and its friction patches."""

    plant: str  # "kinematic" | "mujoco"
    model_path: Path | None = None  # MJCF for drawing the car from its geoms (mujoco)
    patches: tuple = ()  # objects with x_min, x_max, y_min, y_max (m), friction (1)
    wheelbase: float = 0.15  # m, for drawing the kinematic box car
    track: float = 0.16  # m
    world_every: int = 10  # animate the car for trial 1, the last, and every Nth

    def animated(self, k: int, n_trials: int) -> bool:
        """Whether trial k (1-based) of n_trials gets the animated car."""
        every = max(int(self.world_every), 1)
        return k == 1 or k == n_trials or k % every == 0


def trial_path(k: int) -> str:
    """The per-trial leaf of every per-trial entity: trial_001, trial_002, ..."""
    return f"trial_{k:03d}"


# ---------------------------------------------------------------------------------------
# The car drawn from shapes


@dataclass(frozen=True)
class Shape:
    """One primitive in its part's frame: kind box | ellipsoid | cylinder | capsule | mesh.

    size: box/ellipsoid half sizes (3,); cylinder/capsule (radius, half length); mesh
    unused. center (3,) m and quat (4,) x, y, z, w place the primitive in the part frame;
    a mesh carries its vertices (V, 3) already in the part frame and faces (F, 3).
    """

    name: str
    kind: str
    center: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    rgba: tuple[int, int, int, int]
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None


@dataclass(frozen=True)
class Wheel:
    """A wheel (with its knuckle) as one rigid part: frame at `pivot` in the car frame with
    the car's axes; steered about `steer_axis` through the pivot, spun about `spin_axis`
    through `center` (both unit vectors in the car frame)."""

    name: str  # fl | fr | rl | rr
    pivot: np.ndarray
    center: np.ndarray
    steer_axis: np.ndarray | None
    spin_axis: np.ndarray | None
    shapes: tuple[Shape, ...]
    radius: float  # m, for the spin of a car whose plant reports no wheel speed


@dataclass(frozen=True)
class CarGeometry:
    """The car in its own frame (origin the rear-axle midpoint, x forward, z up), raised
    `height` m above the floor: chassis shapes and four wheels."""

    body: tuple[Shape, ...]
    wheels: tuple[Wheel, ...]
    height: float


_IDENTITY_Q = np.array([0.0, 0.0, 0.0, 1.0])
WHEEL_RADIUS = 0.033  # m, box car wheel (JetRacer RC tyre, sim/models/jetracer.xml)
WHEEL_HALF_WIDTH = 0.0125  # m


def _spoke(radius: float, half_width: float) -> Shape:
    """A light bar across the wheel face, so its spin is visible."""
    return Shape(
        "spoke",
        "box",
        np.zeros(3),
        _IDENTITY_Q,
        np.array([0.9 * radius, 1.05 * half_width, 0.15 * radius]),
        (220, 220, 220, 255),
    )


def box_car(wheelbase: float, track: float) -> CarGeometry:
    """A simple car for the kinematic plant: chassis box and four cylinder wheels with
    Ackermann steering, rear axle at the origin."""
    r, w = WHEEL_RADIUS, WHEEL_HALF_WIDTH
    chassis = Shape(
        "chassis",
        "box",
        np.array([0.5 * wheelbase, 0.0, 0.04]),
        _IDENTITY_Q,
        np.array([0.5 * wheelbase + 0.045, 0.5 * track - w - 0.005, 0.03]),
        (200, 200, 200, 255),
    )
    # cylinder axis (z) turned onto the axle (y): -90 deg about x
    q_axle = Rotation.from_euler("x", -90.0, degrees=True).as_quat()
    tyre = Shape("tyre", "cylinder", np.zeros(3), q_axle, np.array([r, w]), (40, 40, 40, 255))
    wheels = []
    for name in WHEELS:
        x = wheelbase if name[0] == "f" else 0.0
        y = 0.5 * track if name[1] == "l" else -0.5 * track
        c = np.array([x, y, 0.0])
        wheels.append(
            Wheel(
                name,
                c,
                c,
                np.array([0.0, 0.0, 1.0]) if name[0] == "f" else None,
                np.array([0.0, 1.0, 0.0]),
                (tyre, _spoke(r, w)),
                r,
            )
        )
    return CarGeometry((chassis,), tuple(wheels), r)


def mjcf_car(model_path: Path) -> CarGeometry:
    """The car of an MJCF model from its geoms at qpos0, in the frame of site "rear_axle"
    (or, without it, the car's root body).

    The car is the subtree of the body with the free joint. Each child body of the root
    (a knuckle or a wheel) is one wheel part: its hinge joints with a (near-)vertical axis
    steer it, those with a (near-)lateral axis spin it. Invisible geoms (alpha 0: collision
    tyres, collision boxes) and planes are skipped.
    """
    import mujoco

    path = Path(model_path)
    if not path.is_file():
        raise JetracerError(f"recording: car model {path} not found; set the plant's model path")
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise JetracerError(f"recording: cannot load car model {path}: {exc}") from None
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)

    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if free:
        root = int(m.jnt_bodyid[free[0]])
    else:
        children = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0]
        if not children:
            raise JetracerError(f"recording: model {path} has no body to draw as the car")
        root = children[0]
    try:
        site = m.site("rear_axle").id
        frame_pos, frame_rot = d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()
    except KeyError:
        frame_pos, frame_rot = d.xpos[root].copy(), d.xmat[root].reshape(3, 3).copy()

    def in_frame(pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return frame_rot.T @ (pos - frame_pos), frame_rot.T @ rot

    def part_of(b: int) -> int:
        while b != root and m.body_parentid[b] != root:
            b = int(m.body_parentid[b])
        return b

    def rgba(g: int) -> tuple[int, int, int, int]:
        mat = int(m.geom_matid[g])
        c = m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g]
        return tuple(int(v) for v in np.clip(np.round(np.asarray(c) * 255), 0, 255))  # type: ignore[return-value]

    in_car = [b for b in range(m.nbody) if b == root or (b > 0 and _has_ancestor(m, b, root))]
    parts: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = {}
    skip = {mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD}
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b not in in_car or m.geom_type[g] in skip or m.geom_rgba[g][3] == 0:
            continue
        pos, rot = in_frame(d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3))
        parts.setdefault(part_of(b), []).append((g, pos, rot))

    def shape(g: int, pos: np.ndarray, rot: np.ndarray, origin: np.ndarray) -> Shape | None:
        name = m.geom(g).name or f"geom_{g}"
        t = m.geom_type[g]
        size = np.asarray(m.geom_size[g], float)
        quat = Rotation.from_matrix(rot).as_quat()
        c = pos - origin
        if t == mujoco.mjtGeom.mjGEOM_BOX:
            return Shape(name, "box", c, quat, size.copy(), rgba(g))
        if t == mujoco.mjtGeom.mjGEOM_SPHERE:
            return Shape(name, "ellipsoid", c, quat, np.full(3, size[0]), rgba(g))
        if t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            return Shape(name, "ellipsoid", c, quat, size.copy(), rgba(g))
        if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            return Shape(name, "cylinder", c, quat, size[:2].copy(), rgba(g))
        if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            return Shape(name, "capsule", c, quat, size[:2].copy(), rgba(g))
        if t == mujoco.mjtGeom.mjGEOM_MESH:
            mid = int(m.geom_dataid[g])
            va, vn = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
            fa, fn = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
            verts = np.asarray(m.mesh_vert[va : va + vn], float) @ rot.T + c
            faces = np.asarray(m.mesh_face[fa : fa + fn], np.uint32)
            return Shape(name, "mesh", c, quat, size.copy(), rgba(g), verts, faces)
        return None  # sdf and other exotic types: not drawn

    body_shapes = tuple(
        s for g, p, r in parts.get(root, []) if (s := shape(g, p, r, np.zeros(3))) is not None
    )
    raw_wheels = []
    for part in sorted(p for p in parts if p != root):
        pivot, _ = in_frame(d.xpos[part], d.xmat[part].reshape(3, 3))
        steer, spin, center = None, None, pivot
        for j in range(m.njnt):
            hinge = m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
            if not hinge or part_of(int(m.jnt_bodyid[j])) != part:
                continue
            axis = frame_rot.T @ d.xaxis[j]
            if abs(axis[2]) > 0.9:
                steer = axis
            elif abs(axis[1]) > 0.9:
                spin = axis
                center = frame_rot.T @ (d.xanchor[j] - frame_pos)
        shapes = tuple(s for g, p, r in parts[part] if (s := shape(g, p, r, pivot)) is not None)
        radius, half_width = _wheel_size(m, [g for g, _, _ in parts[part]])
        raw_wheels.append((pivot, center, steer, spin, shapes, radius, half_width))
    height = float(frame_pos[2])
    if not raw_wheels:
        return CarGeometry(body_shapes, (), height)
    xs = np.array([w[1][0] for w in raw_wheels])
    mid_x = 0.5 * (xs.min() + xs.max())
    wheels = []
    for pivot, center, steer, spin, shapes, radius, half_width in raw_wheels:
        name = ("f" if center[0] > mid_x else "r") + ("l" if center[1] > 0 else "r")
        spoke = dataclasses.replace(_spoke(radius, half_width), center=center - pivot)
        wheels.append(Wheel(name, pivot, center, steer, spin, (*shapes, spoke), radius))
    wheels.sort(key=lambda w: WHEELS.index(w.name) if w.name in WHEELS else len(WHEELS))
    return CarGeometry(body_shapes, tuple(wheels), height)


def _has_ancestor(m: Any, b: int, root: int) -> bool:
    while b > 0:
        if b == root:
            return True
        b = int(m.body_parentid[b])
    return False


def _wheel_size(m: Any, geoms: Sequence[int]) -> tuple[float, float]:
    """Radius and half width (m) of a wheel part: its largest cylinder (else sphere or
    capsule) radius; WHEEL_RADIUS, WHEEL_HALF_WIDTH if it has no round geom."""
    import mujoco

    cyl = [g for g in geoms if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER]
    if cyl:
        g = max(cyl, key=lambda g: m.geom_size[g][0])
        return float(m.geom_size[g][0]), float(m.geom_size[g][1])
    round_types = {mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE}
    radii = [float(m.geom_size[g][0]) for g in geoms if m.geom_type[g] in round_types]
    return (max(radii), 0.4 * max(radii)) if radii else (WHEEL_RADIUS, WHEEL_HALF_WIDTH)


def car_geometry(world: WorldSpec) -> CarGeometry:
    """The car a WorldSpec describes: from the MJCF when it has one, else the box car."""
    if world.plant == "mujoco" and world.model_path is not None:
        return mjcf_car(world.model_path)
    return box_car(world.wheelbase, world.track)


def _quat_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions x, y, z, w (N, 4) for rotations by angle (N,) rad about a unit axis."""
    half = 0.5 * np.asarray(angle, float)
    s = np.sin(half)[:, None]
    return np.concatenate([s * np.asarray(axis, float)[None, :], np.cos(half)[:, None]], axis=1)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions x, y, z, w, row by row (N, 4)."""
    ax, ay, az, aw = a.T
    bx, by, bz, bw = b.T
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector v (3,) by each quaternion of q (N, 4): (N, 3)."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * _cross(u, np.broadcast_to(v, u.shape))
    return v[None, :] + w * t + _cross(u, t)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of rows (N, 3) x (N, 3), the same products and differences, without its
    axis handling (a tenth of the cost for a trial's few hundred rows)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def wheel_motion(wheel: Wheel, trial: TrialData) -> tuple[np.ndarray, np.ndarray]:
    """Translation (S, 3) m and rotation (S, 4) x, y, z, w of a wheel part in the car frame
    over a trial.

    Steer angle: the knuckle angle (delta_left / delta_right), else the Ackermann split
    (eq. 21) of the bicycle angle delta, else 0. Spin angle: the integrated wheel_speed
    (trapezoid rule), else v_applied / radius integrated, else 0. The part turns by
    R_steer about the pivot and then spins by R_spin about its hub, so a part point p maps
    to pivot + R_steer hub + R_steer R_spin (p - hub), hub = centre - pivot.
    """
    n = len(trial.time)
    ex = trial.extras
    z_axis, y_axis = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    steer = np.zeros(n)
    if wheel.steer_axis is not None:
        left = wheel.name.endswith("l")
        key = "delta_left" if left else "delta_right"
        if key in ex:
            steer = np.asarray(ex[key], float)
        elif "delta" in ex:
            pair = ackermann_angles(ex["delta"], wheel.pivot[0], 2.0 * abs(wheel.pivot[1]))
            steer = np.asarray(pair[0] if left else pair[1], float)
    q_steer = _quat_axis_angle(
        wheel.steer_axis if wheel.steer_axis is not None else z_axis, np.nan_to_num(steer)
    )
    rate = np.zeros(n)
    if wheel.spin_axis is not None:
        idx = WHEELS.index(wheel.name) if wheel.name in WHEELS else -1
        speed = ex.get("wheel_speed")
        if speed is not None and 0 <= idx < np.shape(speed)[1]:
            rate = np.asarray(speed, float)[:, idx]
        elif "applied_input" in ex:
            rate = np.asarray(ex["applied_input"], float)[:, 0] / wheel.radius
    rate = np.nan_to_num(rate)
    phi = np.r_[0.0, np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(trial.time))]
    q_spin = _quat_axis_angle(wheel.spin_axis if wheel.spin_axis is not None else y_axis, phi)
    quat = _quat_mul(q_steer, q_spin)
    hub = wheel.center - wheel.pivot
    translation = wheel.pivot[None, :] + _rotate(q_steer, hub) - _rotate(quat, hub)
    return translation, quat


# ---------------------------------------------------------------------------------------
# A fast path for tensor components (BarChart values/abscissa, Tensor data)

# The SDK's TensorData converter costs ~0.3 ms a call (attrs converters, casts); a run logs
# up to three per trial. This builds the same Arrow array directly (a test checks it equals
# the SDK's); it is logged through Recorder._static.
_TENSOR_TYPE = rr.components.TensorDataBatch._ARROW_DATATYPE
_BUFFER_TYPE = _TENSOR_TYPE.field("buffer").type  # dense union over element types
_EMPTY_CHILDREN = [pa.nulls(0, type=f.type) for f in _BUFFER_TYPE]
_UNION_CODE = {
    np.dtype(np.float32): [f.name for f in _BUFFER_TYPE].index("F32"),
    np.dtype(np.float64): [f.name for f in _BUFFER_TYPE].index("F64"),
}

# constant parts of the array, built once: union type id and offset buffers (one element),
# the dimension-name arrays by names, the struct's field types
_UNION_BUFFERS = {
    code: [None, pa.py_buffer(np.int8([code]).tobytes()), pa.py_buffer(np.int32([0]).tobytes())]
    for code in _UNION_CODE.values()
}
_SHAPE_TYPE = _TENSOR_TYPE.field("shape").type
_NAMES_TYPE = _TENSOR_TYPE.field("names").type
_TENSOR_FIELDS = list(_TENSOR_TYPE)
_DIM_NAMES: dict[tuple[str, ...] | None, pa.Array] = {}


def tensor_arrow(values: np.ndarray, names: Sequence[str] | None = None) -> pa.Array:
    """One TensorData (float32 or float64 array of any shape) as the SDK's Arrow array."""
    flat = np.ascontiguousarray(values).ravel()
    code = _UNION_CODE[flat.dtype]
    child = pa.ListArray.from_arrays(
        pa.array(np.array([0, len(flat)], np.int32)), pa.array(flat), type=_BUFFER_TYPE[code].type
    )
    children = list(_EMPTY_CHILDREN)
    children[code] = child
    buffer = pa.Array.from_buffers(
        type=_BUFFER_TYPE, length=1, buffers=_UNION_BUFFERS[code], children=children
    )
    shape = pa.ListArray.from_arrays(
        pa.array(np.array([0, np.ndim(values)], np.int32)),
        pa.array(np.asarray(np.shape(values), np.uint64)),
        type=_SHAPE_TYPE,
    )
    key = tuple(names) if names is not None else None
    dims = _DIM_NAMES.get(key)
    if dims is None:
        dims = _DIM_NAMES[key] = pa.array(
            [list(key) if key is not None else None], type=_NAMES_TYPE
        )
    return pa.StructArray.from_arrays([shape, dims, buffer], fields=_TENSOR_FIELDS)


# descriptors and constant batches, built once
_SERIES_COLORS = rr.SeriesLines.descriptor_colors()
_BAR_VALUES = rr.BarChart.descriptor_values()
_BAR_ABSCISSA = rr.BarChart.descriptor_abscissa()
_BAR_COLOR = rr.components.ColorBatch([(120, 170, 230)]).described(rr.BarChart.descriptor_color())
_BAR_COLOR_DESC, _BAR_COLOR_ARROW = _BAR_COLOR.component_descriptor(), _BAR_COLOR.as_arrow_array()
_TENSOR_DATA = rr.Tensor.descriptor_data()
_TENSOR_RANGE = rr.Tensor.descriptor_value_range()
_RANGE_TYPE = rr.components.ValueRangeBatch._ARROW_DATATYPE
_SCALARS = rr.Scalars.descriptor_scalars()


# ---------------------------------------------------------------------------------------
# The recorder


def _source(trial: TrialData, key: str) -> np.ndarray | None:
    if key == "error":
        return trial.error
    if key == "input":
        return trial.input
    value = trial.extras.get(key)
    return None if value is None else np.asarray(value, float)


# extras every group above consumes; any other numeric (S,) or (S, C) extra is logged
# under /signals/other so new plant channels are never lost
_KNOWN_EXTRAS = {key for group in SIGNAL_GROUPS.values() for _, key, _ in group} - {
    "error",
    "input",
}


def other_channels(trial: TrialData) -> tuple[Channel, ...]:
    """Channels for the extras no group consumes: `name` for (S,), `name_i` for (S, C)
    (`name_fl`..`name_rr` for C = 4, the wheel order); sorted by name."""
    out: list[Channel] = []
    n = len(trial.time)
    for key in sorted(set(trial.extras) - _KNOWN_EXTRAS):
        shape = np.shape(trial.extras[key])
        if len(shape) == 1 and shape[0] == n:
            out.append((key, key, None))
        elif len(shape) == 2 and shape[0] == n:
            labels = WHEELS if shape[1] == len(WHEELS) else [str(i) for i in range(shape[1])]
            out += [(f"{key}_{lab}", key, i) for i, lab in enumerate(labels)]
    return tuple(out)


def signal_columns(trial: TrialData, channels: Iterable[Channel]) -> tuple[list[str], np.ndarray]:
    """Names and values (S, C) of the channels whose source the trial has (C may be 0)."""
    names, cols = [], []
    for name, key, col in channels:
        arr = _source(trial, key)
        if arr is None:
            continue
        if col is None:
            if arr.ndim != 1:
                continue
            cols.append(arr)
        else:
            if arr.ndim != 2 or col >= arr.shape[1]:
                continue
            cols.append(arr[:, col])
        names.append(name)
    n = len(trial.time)
    return names, (np.column_stack(cols) if cols else np.zeros((n, 0)))


def flatten_properties(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts, dataclasses, lists and arrays -> {"a.b.0": value} with values a rerun
    AnyValues accepts: bool, int, float, str, or flat lists of float / str. Numeric arrays
    of more than one dimension are stored flat with a `<key>.shape` entry; None as "None"."""
    out: dict[str, Any] = {}
    key = prefix or "value"
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten_properties(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(obj, (np.generic,)):
        obj = obj.item()
    if obj is None:
        out[key] = "None"
    elif isinstance(obj, (bool, int, float, str)):
        out[key] = obj
    elif isinstance(obj, Path):
        out[key] = str(obj)
    elif isinstance(obj, (list, tuple, np.ndarray)):
        items = list(obj) if not isinstance(obj, np.ndarray) else None
        if items is not None and items and all(isinstance(v, str) for v in items):
            out[key] = [str(v) for v in items]
            return out
        try:
            arr = np.asarray(obj)
        except ValueError:
            arr = np.asarray([], dtype=object)
        if arr.size == 0 and arr.dtype != object:
            out[key] = "[]"
        elif arr.dtype.kind in "biuf":
            out[key] = [float(v) for v in arr.ravel()]
            if arr.ndim > 1:
                out[f"{key}.shape"] = [float(n) for n in arr.shape]
        else:
            for i, v in enumerate(obj):
                out.update(flatten_properties(v, f"{key}.{i}"))
    else:
        out[key] = str(obj)
    return out


def _surface_columns(n_samples: int) -> np.ndarray:
    """Sample indices (C,) kept in the error surface: all, or SURFACE_MAX_COLUMNS evenly."""
    if n_samples <= SURFACE_MAX_COLUMNS:
        return np.arange(n_samples)
    return np.unique(np.round(np.linspace(0, n_samples - 1, SURFACE_MAX_COLUMNS)).astype(int))


def _log10(x: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.log10(np.maximum(x, LOG10_FLOOR))


class Recorder:
    """Streams a run to `path` (and, with `connect`, live to a viewer at that gRPC URL).

    properties: the resolved scenario, gains, certificate, versions, ... (nested dicts);
    each top-level entry becomes one recording property. reference: the reference sampled
    on the trial grid. Headless: never spawns a viewer.
    """

    def __init__(
        self,
        path: Path,
        run_id: str,
        properties: dict,
        reference: ReferenceSamples,
        n_trials: int,
        world: WorldSpec,
        connect: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.run_id = str(run_id)
        self.reference = reference
        self.n_trials = int(n_trials)
        self.world = world
        self.connect = connect
        self._car = car_geometry(world)
        self._rms: list[float] = []
        self._trials: list[int] = []
        self._surface_idx = _surface_columns(len(reference.time))
        self._surface: list[np.ndarray] = []  # per trial (C,) log10 ||e|| at kept samples
        # the same rows stacked as they come (trial, C), while every row has C columns
        self._surface_buf = np.empty((max(self.n_trials, 1), len(self._surface_idx)), np.float32)
        self._surface_full = True
        self._surface_logged = 0  # rows in the last logged surface
        self._animated: set[int] = set()
        self._last: tuple[int, TrialData] | None = None
        self._series_named: set[str] = set()
        self._other: list[str] = []  # channel names of /metrics/other
        self._series_parts: dict[tuple, list] = {}  # cached SeriesLines name batches
        self._wheel_shapes: list[tuple[str, dict]] | None = None  # cached wheel components
        self._colors: dict[int, tuple[int, int, int]] = {}  # trial -> RGB 0..255
        self._closed = False
        self._warned = False

        self.path.parent.mkdir(parents=True, exist_ok=True)
        # send_properties=False: no wall-clock start time, so identical runs give identical data
        self.rec = rr.RecordingStream(APP_ID, recording_id=self.run_id, send_properties=False)
        self.rec.set_log_time_enabled(False)
        self._native = self.rec.to_native()
        sinks: list[Any] = [rr.FileSink(str(self.path))]
        if connect:
            sinks.append(rr.GrpcSink(connect))
        self._layout = expected_layout(world.plant)
        ref_xy = np.asarray(reference.state[:, :2], float)
        margin = 0.15 * float(np.ptp(ref_xy, axis=0).max()) + 0.1
        lo, hi = ref_xy.min(axis=0) - margin, ref_xy.max(axis=0) + margin
        self._xy_bounds = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
        self.rec.set_sinks(*sinks, default_blueprint=self._blueprint())
        self.rec.send_recording_name(self.run_id)
        self._send_properties(properties)
        self._log_static()
        if connect:
            try:
                self.rec.flush()
            except RuntimeError as exc:
                self.rec.disconnect()
                raise JetracerError(
                    f"recording: cannot reach the rerun viewer at {connect} ({exc}); start "
                    "one with `rerun` (it listens on rerun+http://127.0.0.1:9876/proxy) or "
                    "run without --connect"
                ) from None
        else:
            self.rec.flush()

    def _color(self, k: int) -> tuple[int, int, int]:
        """trial_rgb8(k, n_trials); those of trials 1..n_trials computed at once (the same
        arithmetic, vectorised: one call costs what all of them do)."""
        if not self._colors and 0 < self.n_trials <= 10_000:
            n = self.n_trials
            rgb = np.clip(np.round(grade(trial_grade(np.arange(1, n + 1), n)) * 255.0), 0, 255)
            self._colors = {
                i + 1: (int(r), int(g), int(b)) for i, (r, g, b) in enumerate(rgb.astype(int))
            }
        color = self._colors.get(k)
        if color is None:  # a trial beyond n_trials (or n_trials too many to precompute)
            color = self._colors[k] = trial_rgb8(k, self.n_trials)
        return color

    def _blueprint(self) -> rrb.Blueprint:
        return blueprint(self._layout, self._xy_bounds)

    # -- static content -----------------------------------------------------------------

    def _send_properties(self, properties: dict) -> None:
        loose: dict[str, Any] = {}
        for name, value in (properties or {}).items():
            flat = flatten_properties(value)
            if isinstance(value, dict) or dataclasses.is_dataclass(value):
                if flat:
                    self.rec.send_property(str(name), rr.AnyValues(**flat))
            else:
                loose.update(flatten_properties(value, str(name)))
        loose.update(
            run_id=self.run_id,
            n_trials=self.n_trials,
            plant=self.world.plant,
            world_every=int(self.world.world_every),
        )
        self.rec.send_property("run", rr.AnyValues(**loose))

    def _log_static(self) -> None:
        rec, ref = self.rec, self.reference
        grey = to_rgb8(REFERENCE_RGB)
        xy = np.asarray(ref.state[:, :2], float)
        rec.log(
            "/reference/path",
            rr.LineStrips2D([xy], colors=[grey], radii=[0.01], labels=["reference"]),
            static=True,
        )
        rec.log("/reference/start", rr.Points2D(xy[:1], colors=[grey], radii=[0.04]), static=True)
        # 2D views draw y down; a mirror on the parents shows x-y with y up (values unchanged)
        flip = rr.Transform3D(scale=[1.0, -1.0, 1.0])
        rec.log("/reference", flip, static=True)
        rec.log("/trials", flip, static=True)

        lo, hi = xy.min(axis=0), xy.max(axis=0)
        for p in self.world.patches:
            lo = np.minimum(lo, [p.x_min, p.y_min])
            hi = np.maximum(hi, [p.x_max, p.y_max])
        lo, hi = lo - 1.0, hi + 1.0
        rec.log(
            "/world/floor",
            rr.Boxes3D(
                mins=[[lo[0], lo[1], -0.01]],
                sizes=[[*(hi - lo), 0.01]],
                colors=[(90, 90, 90, 255)],
                fill_mode="solid",
            ),
            static=True,
        )
        for i, p in enumerate(self.world.patches):
            mu = float(p.friction)
            # low friction blue, high friction brown; mu = 1 (dry floor) in between
            shade = np.clip(mu, 0.0, 1.5) / 1.5
            color = to_rgb8((0.25 + 0.5 * shade, 0.45, 0.9 - 0.6 * shade))
            rec.log(
                f"/world/patches/patch_{i}",
                rr.Boxes3D(
                    mins=[[p.x_min, p.y_min, 0.0]],
                    sizes=[[p.x_max - p.x_min, p.y_max - p.y_min, 0.001]],
                    colors=[(*color, 200)],
                    labels=[f"mu = {mu:g}"],
                    fill_mode="solid",
                ),
                static=True,
            )
        rec.log(
            "/world/reference",
            rr.LineStrips3D(
                [np.column_stack([xy, np.full(len(xy), 0.002)])], colors=[grey], radii=[0.006]
            ),
            static=True,
        )

    def _series_style(self, entity: str, names: list[str], k: int, step: bool = False) -> None:
        """Static SeriesLines of one trial's entity: channel names, the trial's colour on
        every channel, step interpolation for piecewise-constant signals. The names batch
        is built once per channel list (the SDK's archetype path costs several times more)."""
        key = (tuple(names), step)
        parts = self._series_parts.get(key)
        if parts is None:
            batches = [rr.components.NameBatch(names).described(rr.SeriesLines.descriptor_names())]
            if step:
                batches.append(
                    rr.components.InterpolationModeBatch("StepAfter").described(
                        rr.SeriesLines.descriptor_interpolation_mode()
                    )
                )
            parts = [(b.component_descriptor(), b.as_arrow_array()) for b in batches]
            self._series_parts[key] = parts
        r, g, b = self._color(k)
        packed = np.full(len(names), (r << 24) | (g << 16) | (b << 8) | 0xFF, np.uint32)
        self._static(entity, {**dict(parts), _SERIES_COLORS: pa.array(packed, pa.uint32())})

    # -- the direct path to the SDK's native calls ----------------------------------------
    # rec.send_columns / rec.log with prebuilt Arrow arrays end in these two native calls;
    # their Python layers (exception context, validation, batch conversion) cost as much as
    # the calls themselves, and a trial makes ~20 of them.

    def _send(self, entity: str, timelines: dict[str, pa.Array], components: dict) -> None:
        """What rec.send_columns(entity, ...) sends: equal-length index and component
        columns (Arrow arrays; components keyed by ComponentDescriptor)."""
        rerun_bindings.send_arrow_chunk(
            entity, timelines=timelines, components=components, recording=self._native
        )

    def _static(self, entity: str, components: dict) -> None:
        """What rec.log(entity, batches, static=True) logs (Arrow arrays by descriptor)."""
        rerun_bindings.log_arrow_msg(
            entity, components=components, static_=True, recording=self._native
        )

    # -- per trial ----------------------------------------------------------------------

    def log_trial(self, k: int, trial: TrialData, metrics: dict) -> None:
        """Send trial k (1-based): its signals, path, metrics, the convergence chart
        (re-logged static), the error surface (re-logged static every SURFACE_EVERY-th
        trial), the car animation when selected; then flush."""
        if self._closed:
            raise RuntimeError("Recorder.log_trial after close()")
        rec = self.rec
        leaf = trial_path(k)
        color = self._color(k)
        t = np.asarray(trial.time, float)
        times = {"time": _time_column(t).as_arrow_array()}

        layout: dict[str, list[str]] = {}
        for group, channels in (*SIGNAL_GROUPS.items(), ("other", other_channels(trial))):
            names, values = signal_columns(trial, channels)
            if not names:
                continue
            layout[group] = names
            entity = f"/signals/{group}/{leaf}"
            self._send(entity, times, {_SCALARS: _scalars_arrow(values)})
            self._series_style(entity, names, k, step=group == "sector")
        if layout != self._layout:
            # the channels differ from what the blueprint expected: re-send it
            self._layout = layout
            rec.send_blueprint(self._blueprint(), make_active=True, make_default=True)

        finite = np.all(np.isfinite(trial.state[:, :2]), axis=1)
        xy = np.asarray(trial.state[finite, :2], float)
        self._static(f"/trials/path/{leaf}", _strip2d_arrow(xy, color, 0.006))
        self._log_metrics(k, metrics)
        self._add_surface_row(trial)
        if k == 1 or k % SURFACE_EVERY == 0 or k >= self.n_trials or trial.failed:
            self._log_surface()
        if self.world.animated(k, self.n_trials) or trial.failed:
            self._animate(k, trial)
        self._last = (k, trial)
        self._flush()

    def _log_metrics(self, k: int, metrics: dict) -> None:
        """The named metrics (METRIC_ORDER) as /metrics/<name>, the others a plant or law
        adds (saturated_fraction, slip peaks, ...) as channels of /metrics/other; one row
        per trial on `trial`. Then the convergence chart, re-logged static."""
        rec = self.rec
        trials = {"trial": pa.array([k], pa.int64())}  # what rr.TimeColumn(sequence=[k]) sends
        numeric = {
            key: float(v)
            for key, v in metrics.items()
            if key != "trial" and isinstance(v, int | float | np.number) and not isinstance(v, bool)
        }
        named = [key for key in METRIC_ORDER if key in numeric]
        # one row [value] per named metric, built at once; each entity gets its row (a slice)
        rows = _scalars_arrow(np.array([[numeric[key]] for key in named]).reshape(-1, 1))
        for i, key in enumerate(named):
            entity = f"/metrics/{key}"
            self._send(entity, trials, {_SCALARS: rows.slice(i, 1)})
            if entity not in self._series_named:
                rec.log(entity, rr.SeriesLines(names=[key]), static=True)
                self._series_named.add(entity)
        # channels of /metrics/other keep their first-seen order; new names are appended
        new = sorted(key for key in numeric if key not in METRIC_ORDER and key not in self._other)
        if new:
            self._other += new
            rec.log("/metrics/other", rr.SeriesLines(names=self._other), static=True)
        if self._other:
            row = np.array([numeric.get(key, math.nan) for key in self._other])
            self._send("/metrics/other", trials, {_SCALARS: _scalars_arrow(row[None])})
        self._trials.append(k)
        self._rms.append(numeric.get("rms_error", math.nan))
        values = _log10(np.array(self._rms))
        self._static(
            "/convergence/log10_rms_error",
            {
                _BAR_VALUES: tensor_arrow(values),
                _BAR_ABSCISSA: tensor_arrow(np.array(self._trials, float)),
                _BAR_COLOR_DESC: _BAR_COLOR_ARROW,
            },
        )

    def _add_surface_row(self, trial: TrialData) -> None:
        """The trial's row of the error surface: log10 ||e|| at the kept samples."""
        idx = self._surface_idx
        err = np.asarray(trial.error, float)
        if len(err) != len(self.reference.time):  # a trial on another grid: resample by index
            idx = np.unique(np.round(np.linspace(0, len(err) - 1, len(idx))).astype(int))
        row = _log10(np.linalg.norm(err[idx], axis=1)).astype(np.float32)
        self._surface.append(row)
        buf, n = self._surface_buf, len(self._surface)
        if len(row) == buf.shape[1] and n <= len(buf) and self._surface_full:
            buf[n - 1] = row  # rows so far are buf[:n]: no re-stacking of earlier trials
        else:  # a row of another width, or more trials than announced
            self._surface_full = False

    def _log_surface(self) -> None:
        """log10 ||e|| of every trial so far, (trial, time) with trial 1 in row 0."""
        n = len(self._surface)
        if self._surface_full:
            values = self._surface_buf[:n]
        else:
            width = min(len(s) for s in self._surface)
            values = np.stack([s[:width] for s in self._surface])  # (trial, time)
        finite = values[np.isfinite(values)]
        # colour range: the 5th percentile up, so the exact zeros at t = 0 (every trial
        # starts on the reference; log10 -> LOG10_FLOOR) do not wash the map out
        lo = float(np.percentile(finite, 5)) if finite.size else 0.0
        hi = float(finite.max()) if finite.size else 1.0
        value_range = pa.FixedSizeListArray.from_arrays(
            pa.array([lo, max(hi, lo + 1e-6)], pa.float64()), type=_RANGE_TYPE
        )  # what rr.components.ValueRangeBatch([(lo, hi)]) holds
        self._static(
            "/error_surface/log10_norm",
            {_TENSOR_DATA: tensor_arrow(values, ("trial", "time")), _TENSOR_RANGE: value_range},
        )
        self._surface_logged = n

    def _animate(self, k: int, trial: TrialData) -> None:
        """The car of trial k driven along its states on `time` (rear-axle pose)."""
        if k in self._animated:
            return
        self._animated.add(k)
        rec, car = self.rec, self._car
        root = f"/world/car/{trial_path(k)}"
        ok = np.all(np.isfinite(trial.state), axis=1)
        if not ok.any():
            return
        t = np.asarray(trial.time, float)[ok]
        x, y, th = np.asarray(trial.state, float)[ok].T
        rec.log(
            f"/world/paths/{trial_path(k)}",
            rr.LineStrips3D(
                [np.column_stack([x, y, np.full_like(x, 0.003)])],
                colors=[self._color(k)],
                radii=[0.004],
            ),
            static=True,
        )
        times = {"time": _time_column(t).as_arrow_array()}
        z = np.zeros_like(th)
        self._send(
            root,
            times,
            _transform_arrow(
                np.column_stack([x, y, np.full_like(x, car.height)]),
                np.column_stack([z, z, np.sin(0.5 * th), np.cos(0.5 * th)]),
            ),
        )
        # the body in the trial's colour (keeping the model's alpha), on the car entity
        tint = self._color(k)
        alpha = car.body[0].rgba[3] if car.body else 255
        if car.body:
            rec.log(root, shape_batches(car.body, (*tint, alpha)), static=True)
        sub = trial if ok.all() else _subset(trial, ok)
        for wheel in car.wheels:
            entity = f"{root}/wheel_{wheel.name}"
            self._send(entity, times, _transform_arrow(*wheel_motion(wheel, sub)))
        if self._wheel_shapes is None:  # the same for every animated trial: built once
            self._wheel_shapes = [
                (
                    f"wheel_{wheel.name}",
                    {
                        b.component_descriptor(): b.as_arrow_array()
                        for b in shape_batches(wheel.shapes)
                    },
                )
                for wheel in car.wheels
            ]
        for sub_path, components in self._wheel_shapes:
            self._static(f"{root}/{sub_path}", components)

    def _flush(self) -> None:
        try:
            self.rec.flush()
        except RuntimeError as exc:  # the live viewer went away; the file sink still works
            if not self._warned:
                warnings.warn(
                    f"recording: live stream to {self.connect} failed: {exc}", stacklevel=3
                )
                self._warned = True

    def close(self) -> None:
        """Animate the last trial and complete the error surface if they were not (a run
        that stopped early), flush and disconnect. Safe to call twice."""
        if self._closed:
            return
        if self._last is not None:
            self._animate(*self._last)
        if self._surface_logged < len(self._surface):  # a run that stopped early
            self._log_surface()
        self._flush()
        self.rec.disconnect()
        self._closed = True

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _subset(trial: TrialData, rows: np.ndarray) -> TrialData:
    """The trial restricted to some samples (rows (S,) bool), extras included."""
    extras = {k: np.asarray(v)[rows] for k, v in trial.extras.items() if np.ndim(v) >= 1}
    return TrialData(
        trial.time[rows],
        trial.state[rows],
        trial.input[rows],
        trial.error[rows],
        extras,
        trial.failed,
    )


_SCALARS_TYPE = pa.list_(pa.float64())


def _scalars_arrow(values: np.ndarray) -> pa.Array:
    """Scalars (rows, channels) as the Arrow column rr.Scalars.columns(scalars=values)
    sends (a list of `channels` float64 per row), built directly."""
    values = np.asarray(values, float)
    rows, channels = values.shape
    offsets = pa.array(np.arange(0, rows * channels + 1, channels, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, pa.array(values.ravel()), type=_SCALARS_TYPE)


_TRANSFORM_COLUMNS = list(
    rr.Transform3D.columns(translation=np.zeros((1, 3)), quaternion=[_IDENTITY_Q])
)
_TRANSLATION, _QUATERNION = (c.component_descriptor() for c in _TRANSFORM_COLUMNS)
_TRANSLATION_TYPE, _QUATERNION_TYPE = (c.as_arrow_array().type for c in _TRANSFORM_COLUMNS)


def _transform_arrow(translation: np.ndarray, quaternion: np.ndarray) -> dict:
    """Transform3D columns, one row per sample, of translations (S, 3) and quaternions
    (S, 4) x, y, z, w: what rr.Transform3D.columns(translation=, quaternion=) sends."""
    out = {}
    for desc, kind, values in (
        (_TRANSLATION, _TRANSLATION_TYPE, translation),
        (_QUATERNION, _QUATERNION_TYPE, quaternion),
    ):
        values = np.asarray(values, np.float32)
        inner = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), type=kind.value_type)
        offsets = pa.array(np.arange(len(values) + 1, dtype=np.int32))
        out[desc] = pa.ListArray.from_arrays(offsets, inner, type=kind)
    return out


_STRIP2D = {
    b.component_descriptor(): b.as_arrow_array().type
    for b in rr.LineStrips2D(
        [np.zeros((2, 2))], colors=[(0, 0, 0)], radii=[1.0]
    ).as_component_batches()
}
_STRIPS2D, _STRIP2D_RADII, _STRIP2D_COLORS = (
    rr.LineStrips2D.descriptor_strips(),
    rr.LineStrips2D.descriptor_radii(),
    rr.LineStrips2D.descriptor_colors(),
)
_STRIPS2D_TYPE = rr.components.LineStrip2DBatch._ARROW_DATATYPE


def _strip2d_arrow(xy: np.ndarray, rgb: tuple[int, int, int], radius: float) -> dict:
    """One LineStrips2D strip through the points xy (N, 2), opaque colour rgb, radius:
    what rr.LineStrips2D([xy], colors=[rgb], radii=[radius]) logs."""
    kind = _STRIPS2D_TYPE
    flat = pa.array(np.asarray(xy, np.float32).ravel())
    points = pa.FixedSizeListArray.from_arrays(flat, type=kind.value_type)
    strips = pa.ListArray.from_arrays(pa.array(np.array([0, len(xy)], np.int32)), points, type=kind)
    r, g, b = rgb
    return {
        _STRIPS2D: strips,
        _STRIP2D_RADII: pa.array([radius], pa.float32()),
        _STRIP2D_COLORS: pa.array([(r << 24) | (g << 16) | (b << 8) | 0xFF], pa.uint32()),
    }


def _time_column(t: np.ndarray) -> rr.TimeColumn:
    """The `time` index (duration) for times t (S,) s, rounded to whole ns (the SDK
    truncates, so 0.29 s would become 289999999 ns)."""
    return rr.TimeColumn("time", duration=np.round(np.asarray(t) * 1e9).astype("timedelta64[ns]"))


def shape_batches(shapes: Sequence[Shape], rgba: Sequence[int] | None = None) -> list:
    """Component batches drawing primitives in their part's frame, one archetype per kind
    with one instance per shape (so a part is one log call). rgba overrides the shapes'
    own colours (0..255). Meshes are merged into one Mesh3D with vertex colours."""

    def colors(group: list[Shape]) -> list[tuple[int, ...]]:
        return [tuple(int(c) for c in (rgba if rgba is not None else s.rgba)) for s in group]

    by_kind: dict[str, list[Shape]] = {}
    for shape in shapes:
        by_kind.setdefault(shape.kind, []).append(shape)
    archetypes: list[Any] = []
    for kind, group in by_kind.items():
        centers = [s.center for s in group]
        quats = [s.quat for s in group]
        if kind in ("box", "ellipsoid"):
            cls = rr.Boxes3D if kind == "box" else rr.Ellipsoids3D
            archetypes.append(
                cls(
                    half_sizes=[s.size for s in group],
                    centers=centers,
                    quaternions=quats,
                    colors=colors(group),
                    fill_mode="solid",
                )
            )
        elif kind == "cylinder":
            archetypes.append(
                rr.Cylinders3D(
                    lengths=[2.0 * s.size[1] for s in group],
                    radii=[s.size[0] for s in group],
                    centers=centers,
                    quaternions=quats,
                    colors=colors(group),
                    fill_mode="solid",
                )
            )
        elif kind == "capsule":
            # rerun capsules run from their translation along +z; MuJoCo's are centred
            starts = [
                s.center - Rotation.from_quat(s.quat).apply([0.0, 0.0, s.size[1]]) for s in group
            ]
            archetypes.append(
                rr.Capsules3D(
                    lengths=[2.0 * s.size[1] for s in group],
                    radii=[s.size[0] for s in group],
                    translations=starts,
                    quaternions=quats,
                    colors=colors(group),
                    fill_mode="solid",
                )
            )
        elif kind == "mesh":
            meshes = [s for s in group if s.vertices is not None and s.faces is not None]
            if not meshes:
                continue
            offsets = np.cumsum([0] + [len(s.vertices) for s in meshes[:-1]])
            archetypes.append(
                rr.Mesh3D(
                    vertex_positions=np.concatenate([s.vertices for s in meshes]),
                    triangle_indices=np.concatenate(
                        [s.faces + off for s, off in zip(meshes, offsets, strict=True)]
                    ),
                    vertex_colors=np.concatenate(
                        [
                            np.tile(c, (len(s.vertices), 1))
                            for s, c in zip(meshes, colors(meshes), strict=True)
                        ]
                    ).astype(np.uint8),
                )
            )
    return [b for arch in archetypes for b in arch.as_component_batches()]


# ---------------------------------------------------------------------------------------
# The default blueprint


# Per-channel views: (view title, signal group, channels shown). A view shows the chosen
# channels of every trial (the others hidden by a view default), so each trial keeps its one
# colour and the title says what is drawn. Views whose channels a run lacks are left out.
CHANNEL_VIEWS: dict[str, tuple[tuple[str, str, tuple[str, ...]], ...]] = {
    "error": (
        ("e_x (m)", "error", ("e_x",)),
        ("e_y (m)", "error", ("e_y",)),
        ("e_theta (rad)", "error", ("e_theta",)),
    ),
    "input": (
        ("v (m/s): learned, applied", "input", ("v", "v_applied")),
        ("omega (rad/s): learned, applied", "input", ("omega", "omega_applied")),
        ("steering (rad): delta, knuckles", "input", ("delta", "delta_left", "delta_right")),
        ("servo targets (rad)", "input", ("delta_cmd_left", "delta_cmd_right")),
        ("wheel speed (rad/s)", "input", tuple(f"wheel_speed_{w}" for w in WHEELS)),
        ("input saturated (1 = clipped)", "input", ("saturated",)),
    ),
    "slip": (
        ("sideslip at CoG (rad): measured, kinematic", "slip", ("sideslip", "sideslip_kinematic")),
        ("slip angle (rad)", "slip", tuple(f"slip_angle_{w}" for w in WHEELS)),
        ("slip ratio", "slip", tuple(f"slip_ratio_{w}" for w in WHEELS)),
        ("normal force (N)", "slip", tuple(f"normal_force_{w}" for w in WHEELS)),
    ),
}

# Channel names a plant kind is expected to report, for the blueprint written before the
# first trial (re-sent if the first trial shows otherwise).
_KINEMATIC_LAYOUT = {
    "error": [c[0] for c in ERROR_CHANNELS],
    "input": ["v", "omega", "v_applied", "omega_applied", "delta", "saturated"],
    "sector": ["sector"],
}
_MUJOCO_LAYOUT = {
    "error": [c[0] for c in ERROR_CHANNELS],
    "input": [c[0] for c in INPUT_CHANNELS],
    "sector": ["sector"],
    "slip": [c[0] for c in SLIP_CHANNELS],
}


def expected_layout(plant: str) -> dict[str, list[str]]:
    """Signal groups -> channel names the plant kind reports (see the module docstring)."""
    return {
        k: list(v) for k, v in (_MUJOCO_LAYOUT if plant == "mujoco" else _KINEMATIC_LAYOUT).items()
    }


def _channel_views(group: str, layout: dict[str, list[str]]) -> list[rrb.TimeSeriesView]:
    names = layout.get(group, [])
    views = []
    for title, grp, shown in CHANNEL_VIEWS[group]:
        mask = [n in shown for n in names]
        if not any(mask):
            continue
        views.append(
            rrb.TimeSeriesView(
                origin=f"/signals/{grp}",
                name=title,
                defaults=[rr.SeriesLines.from_fields(visible_series=mask)],
                plot_legend=rrb.PlotLegend(visible=False),
            )
        )
    return views


# tensor dims (trial, time): time across, trials down (trial 1 at the top)
_TRIAL_BY_TIME = rrb.TensorSliceSelection(
    width=rr.encodings.TensorDimensionSelection(1),
    height=rr.encodings.TensorDimensionSelection(0),
)


def blueprint(
    layout: dict[str, list[str]], xy_bounds: tuple[float, float, float, float] | None = None
) -> rrb.Blueprint:
    """The layout the file opens with: 3D world and x-y paths; the error channels, inputs,
    sector and slip over time; the convergence chart and the error surface.

    layout: signal group -> channel names as logged; xy_bounds: (x_min, x_max, y_min,
    y_max) m of the x-y view.
    """
    world = rrb.Spatial3DView(
        origin="/world",
        name="World (car of selected trials)",
        eye_controls=rrb.EyeControls3D(
            position=[0.0, -3.5, 3.0], look_target=[0.0, 0.0, 0.0], eye_up=[0.0, 0.0, 1.0]
        ),
    )
    bounds = None
    if xy_bounds is not None:
        x0, x1, y0, y1 = xy_bounds
        # the x-y parents are mirrored in y (see Recorder), so the view range is too
        bounds = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])
    paths = rrb.Spatial2DView(
        origin="/",
        contents=["/reference/**", "/trials/**"],
        name="x-y paths, m (Figs. 4, 8)",
        visual_bounds=bounds,
    )
    signals = rrb.Vertical(
        *_channel_views("error", layout),
        rrb.Tabs(*_channel_views("input", layout)),
        row_shares=[1, 1, 1, 1.3],
    )
    sector = rrb.TimeSeriesView(
        origin="/signals/sector",
        name="Active sector (Figs. 5, 9)",
        plot_legend=rrb.PlotLegend(visible=False),
    )
    more: list[rrb.View] = list(_channel_views("slip", layout))
    other = [
        rrb.TimeSeriesView(
            origin="/signals/other",
            name="other plant channels",
            plot_legend=rrb.PlotLegend("RightTop"),
        )
    ]
    if not layout.get("other"):
        other = []
    elif more:  # with tyre views: a tab beside them; else a tab beside the chart (below)
        more += other
        other = []
    convergence = rrb.Tabs(
        rrb.BarChartView(
            origin="/convergence/log10_rms_error", name="log10 rms error per trial (Figs. 7, 11)"
        ),
        rrb.TimeSeriesView(
            origin="/metrics",
            name="metrics (select the trial timeline)",
            plot_legend=rrb.PlotLegend("RightTop"),
        ),
        *other,
    )
    surface = rrb.TensorView(
        origin="/error_surface/log10_norm",
        name="log10 ||e||, trial x time (Figs. 6, 10)",
        slice_selection=_TRIAL_BY_TIME,
        scalar_mapping=rrb.TensorScalarMapping(colormap="Viridis"),
        view_fit="Fill",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(world, paths),
            signals,
            rrb.Vertical(sector, *([rrb.Tabs(*more)] if more else []), convergence, surface),
            column_shares=[4, 4, 3],
        ),
        rrb.TimePanel(timeline="time", state="collapsed"),
        collapse_panels=True,
    )
