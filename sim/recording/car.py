"""The car drawn in the 3D world view: its parts as primitive shapes, and their motion.

A car is a chassis (shapes in the car frame: origin the rear-axle midpoint, x forward,
z up) and four wheel parts, each with its steer and spin axes. `box_car` builds the
kinematic plant's simple car; `mjcf_car` reads the geoms of an MJCF model (the MuJoCo
plant's car). `wheel_motion` turns a trial's steering and wheel-speed channels into each
wheel's transform; `shape_batches` turns shapes into rerun component batches.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ilc.errors import JetracerError
from ilc.trial import TrialData
from sim.robots import ROBOTS
from sim.robots.channels import WHEELS
from sim.robots.plant import World
from sim.robots.vehicle import ackermann_angles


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
    from scipy.spatial.transform import Rotation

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


def mjcf_car(model_path: Path, model: Any = None) -> CarGeometry:
    """The car of an MJCF model from its geoms at qpos0, in the frame of site "rear_axle"
    (or, without it, the car's root body).

    The car is the subtree of the body with the free joint. Each child body of the root
    (a knuckle or a wheel) is one wheel part: its hinge joints with a (near-)vertical axis
    steer it, those with a (near-)lateral axis spin it. Invisible geoms (alpha 0: collision
    tyres, collision boxes) and planes are skipped. model: the file's compiled MjModel when
    the caller has it (the plant's), read instead of compiling the file again.
    """
    import mujoco
    from scipy.spatial.transform import Rotation

    path = Path(model_path)
    if model is not None:
        m = model
    elif not path.is_file():
        raise JetracerError(f"recording: car model {path} not found; set the plant's model path")
    else:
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


def car_geometry(world: World) -> CarGeometry:
    """The car of a plant's world: from the MJCF when it has one, else the box car."""
    if ROBOTS[world.kind].world == "mjcf" and world.model_path is not None:
        return mjcf_car(world.model_path, world.model)
    return box_car(world.wheelbase, world.track)


def _quat_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions x, y, z, w (N, 4) for rotations by angle (N,) rad about a unit axis (3,)
    or one axis per row (N, 3)."""
    half = 0.5 * np.asarray(angle, float)
    s = np.sin(half)[:, None]
    axis = np.asarray(axis, float)
    return np.concatenate([s * np.atleast_2d(axis), np.cos(half)[:, None]], axis=1)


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
    """Rotate vector v (3,), or one vector per row (N, 3), by each quaternion of q (N, 4):
    (N, 3)."""
    u, w = q[:, :3], q[:, 3:4]
    v = np.atleast_2d(v)
    t = 2.0 * _cross(u, np.broadcast_to(v, u.shape))
    return v + w * t + _cross(u, t)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """np.cross of rows (N, 3) x (N, 3), the same products and differences, without its
    axis handling (a tenth of the cost for a trial's few hundred rows)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def wheel_motion(wheel: Wheel, trial: TrialData) -> tuple[np.ndarray, np.ndarray]:
    """Translation (S, 3) m and rotation (S, 4) x, y, z, w of a wheel part in the car frame
    over a trial (wheels_motion of this one wheel)."""
    return wheels_motion((wheel,), trial)[0]


def left_of(wheel: Wheel) -> bool:
    """Whether the wheel sits left of the centre line (car frame y > 0)."""
    return bool(wheel.center[1] > 0)


def wheels_motion(wheels: Sequence[Wheel], trial: TrialData) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per wheel, translation (S, 3) m and rotation (S, 4) x, y, z, w of the wheel part in
    the car frame over a trial; the quaternion arithmetic of all wheels in one pass.

    Steer angle: the knuckle angle (delta_left / delta_right), else the Ackermann split
    (eq. 21) of the bicycle angle delta, else 0. Spin angle: the integrated wheel_speed
    (trapezoid rule), else a two-wheel robot's drive_speed (left, right), else
    v_applied / radius integrated, else 0. The part turns by
    R_steer about the pivot and then spins by R_spin about its hub, so a part point p maps
    to pivot + R_steer hub + R_steer R_spin (p - hub), hub = centre - pivot.
    """
    n, w = len(trial.time), len(wheels)
    ex = trial.extras
    z_axis, y_axis = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    steer, rate = np.zeros((w, n)), np.zeros((w, n))
    steer_axes, spin_axes = np.empty((w, 3)), np.empty((w, 3))
    for i, wheel in enumerate(wheels):
        steer_axes[i] = wheel.steer_axis if wheel.steer_axis is not None else z_axis
        spin_axes[i] = wheel.spin_axis if wheel.spin_axis is not None else y_axis
        if wheel.steer_axis is not None:
            left = wheel.name.endswith("l")
            key = "delta_left" if left else "delta_right"
            if key in ex:
                steer[i] = np.asarray(ex[key], float)
            elif "delta" in ex:
                pair = ackermann_angles(ex["delta"], wheel.pivot[0], 2.0 * abs(wheel.pivot[1]))
                steer[i] = np.asarray(pair[0] if left else pair[1], float)
        if wheel.spin_axis is not None:
            idx = WHEELS.index(wheel.name) if wheel.name in WHEELS else -1
            speed = ex.get("wheel_speed")
            if speed is not None and 0 <= idx < np.shape(speed)[1]:
                rate[i] = np.asarray(speed, float)[:, idx]
            elif "drive_speed" in ex and len(wheels) == 2:  # a two-wheel robot: left, right
                rate[i] = np.asarray(ex["drive_speed"], float)[:, 0 if left_of(wheel) else 1]
            elif "applied_input" in ex:
                rate[i] = np.asarray(ex["applied_input"], float)[:, 0] / wheel.radius
    rate = np.nan_to_num(rate)
    phi = np.zeros((w, n))
    phi[:, 1:] = np.cumsum(0.5 * (rate[:, 1:] + rate[:, :-1]) * np.diff(trial.time), axis=1)
    # every wheel's samples as rows: (w * n, ...)
    q_steer = _quat_axis_angle(np.repeat(steer_axes, n, axis=0), np.nan_to_num(steer).ravel())
    q_spin = _quat_axis_angle(np.repeat(spin_axes, n, axis=0), phi.ravel())
    quat = _quat_mul(q_steer, q_spin)
    pivot = np.repeat(np.array([wh.pivot for wh in wheels], float).reshape(w, 3), n, axis=0)
    hub = np.repeat(
        np.array([wh.center - wh.pivot for wh in wheels], float).reshape(w, 3), n, axis=0
    )
    translation = pivot + _rotate(q_steer, hub) - _rotate(quat, hub)
    return [(translation[i * n : (i + 1) * n], quat[i * n : (i + 1) * n]) for i in range(w)]


def shape_batches(shapes: Sequence[Shape], rgba: Sequence[int] | None = None) -> list:
    """Component batches drawing primitives in their part's frame, one archetype per kind
    with one instance per shape (so a part is one log call). rgba overrides the shapes'
    own colours (0..255). Meshes are merged into one Mesh3D with vertex colours."""
    import rerun as rr  # here: the run draws the car's geometry without importing rerun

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
            # (the quaternion arithmetic of _rotate, on the unit quaternion: no scipy in
            # the writer process)
            starts = [
                s.center
                - _rotate(
                    (np.asarray(s.quat, float) / np.linalg.norm(s.quat))[None],
                    [0.0, 0.0, s.size[1]],
                )[0]
                for s in group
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
