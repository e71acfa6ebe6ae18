"""The lab in simulation: the MuJoCo JetRacer with an ArUco marker on its roof, reference
markers on the floor and an overhead pinhole camera, rendered headless.

The model is sim/models/jetracer.xml edited with mujoco.MjSpec (the file is not changed):
thin textured plates (visual only: contype = conaffinity = 0, so the physics is the car's)
and one camera. Plates add no joint, so the MuJoCo plant's qpos renders as is: the plant
drives the car, its qpos at each frame is copied into this model and drawn.

Rendering needs an OpenGL context: MUJOCO_GL=egl (libEGL and a GPU or Mesa's software
EGL) or MUJOCO_GL=osmesa (libosmesa6). `gl_available()` says whether one works.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from carlab.aruco_logger import Camera, CarMarker, Marker, Rig, cv2_module

DICTIONARY = "DICT_4X4_50"
CAR_MARKER_ID = 0
#: the marker is 4 x 4 bits plus a black border bit each side: 6 cells; the plate carries a
#: white quiet zone of one cell around it: 8 cells
CELLS, PLATE_CELLS = 6, 8
#: roof of the shell: its box top at z = 0.04 + 0.03 m in the chassis frame (jetracer.xml)
ROOF_Z = 0.07
PLATE_HALF_THICKNESS = 1e-4  # m: thin plates, their top 0.1 mm above what they lie on


def default_references() -> tuple[Marker, ...]:
    """Four 0.2 m floor markers (ids 1-4) outside the ellipse_robot path (|x| <= 1.86,
    |y| <= 1.24 m, plus the car's half length), inside the camera's view."""
    return tuple(
        Marker(i + 1, x, y, 0.0, 0.2)
        for i, (x, y) in enumerate([(-1.95, 1.45), (1.95, 1.45), (1.95, -1.45), (-1.95, -1.45)])
    )


@dataclass(frozen=True)
class LabCamera:
    """An overhead camera at (0, 0, height) m looking straight down, image x along the
    floor's x axis; width x height px; fovy deg, by default the smallest that sees the
    floor rectangle |x| <= half_x, |y| <= half_y (m)."""

    height: float = 2.0
    width: int = 640
    height_px: int = 480
    half_x: float = 2.15
    half_y: float = 1.65
    marker_size: float = 0.08  # m, the black square on the car's roof
    references: tuple[Marker, ...] = field(default_factory=default_references)

    @property
    def fovy(self) -> float:
        half = max(self.half_y, self.half_x * self.height_px / self.width)
        return 2.0 * math.degrees(math.atan(half / self.height))

    def K(self) -> np.ndarray:
        """Pinhole intrinsics of MuJoCo's camera in OpenCV's pixel convention (pixel i's
        centre at i: the principal point at (w - 1) / 2, (h - 1) / 2)."""
        f = 0.5 * self.height_px / math.tan(math.radians(self.fovy) / 2)
        return np.array(
            [[f, 0, (self.width - 1) / 2], [0, f, (self.height_px - 1) / 2], [0, 0, 1.0]]
        )


def marker_image(marker_id: int, cell_px: int = 32) -> np.ndarray:
    """The marker with its white quiet zone, uint8 (8 cells)^2, from OpenCV's dictionary."""
    cv2 = cv2_module()
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARY))
    img = cv2.aruco.generateImageMarker(d, marker_id, CELLS * cell_px)
    return cv2.copyMakeBorder(
        img, cell_px, cell_px, cell_px, cell_px, cv2.BORDER_CONSTANT, value=255
    )


def lab_model(cam: LabCamera, model_path=None, car=None):
    """The car (the MJCF at model_path, default sim/models/jetracer.xml, with the
    plant.car edits `car` if any), its roof marker, the floor markers and the camera
    "overhead" (MjModel)."""
    import mujoco

    from sim.robots.jetracer.plant import apply_car
    from sim.robots.params import DEFAULT_MODEL_PATH

    spec = mujoco.MjSpec.from_file(str(model_path or DEFAULT_MODEL_PATH))
    if car is not None and car.given:
        apply_car(spec, car)

    def plate(body, name: str, marker_id: int, pos, size: float, yaw: float = 0.0) -> None:
        img = marker_image(marker_id)
        tex = spec.add_texture()
        tex.name, tex.type = name, mujoco.mjtTexture.mjTEXTURE_2D
        tex.width, tex.height, tex.nchannel = img.shape[1], img.shape[0], 3
        tex.data = np.repeat(img[:, :, None], 3, axis=2).tobytes()
        mat = spec.add_material()
        mat.name = name
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
        mat.specular, mat.shininess, mat.reflectance = 0.0, 0.0, 0.0
        g = body.add_geom()
        g.name, g.type, g.material = name, mujoco.mjtGeom.mjGEOM_BOX, name
        half = size * PLATE_CELLS / CELLS / 2
        g.size = [half, half, PLATE_HALF_THICKNESS]
        g.pos = pos
        g.quat = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        g.contype, g.conaffinity, g.group = 0, 0, 1
        g.mass = 0.0
        g.density = 0.0

    # the texture's top edge lies along the plate's +y: the marker's x axis (top-left ->
    # top-right) along the chassis' x, the car's heading (car_marker.yaw = 0)
    plate(spec.body("chassis"), "car_marker", CAR_MARKER_ID,
          [0.0, 0.0, ROOF_Z + PLATE_HALF_THICKNESS], cam.marker_size)  # fmt: skip
    for r in cam.references:
        plate(spec.worldbody, f"ref_{r.id}", r.id, [r.x, r.y, PLATE_HALF_THICKNESS], r.size, r.yaw)
    c = spec.worldbody.add_camera()
    c.name, c.pos, c.fovy = "overhead", [0.0, 0.0, cam.height], cam.fovy
    spec.visual.global_.offwidth = max(cam.width, 640)
    spec.visual.global_.offheight = max(cam.height_px, 480)
    return spec.compile()


def lab_rig(
    cam: LabCamera, marker_height: float, axle_offset: tuple[float, float] = (-0.075, 0.0)
) -> Rig:
    """The rig file of the simulated lab: the camera's exact intrinsics (no distortion),
    the car's marker at marker_height m above the floor, the rear axle at axle_offset m from
    it in the car's frame (jetracer.xml: the marker on the chassis origin, mid-wheelbase,
    the site rear_axle 0.075 m behind)."""
    return Rig(
        Camera("pinhole", cam.K(), np.zeros(5), cam.width, cam.height_px),
        DICTIONARY,
        CarMarker(CAR_MARKER_ID, cam.marker_size, marker_height, axle_offset, 0.0),
        cam.references,
    )


class Renderer:
    """Gray frames of the overhead camera for given qpos (the lab model's layout: the
    plant's model plus plates and camera, which add no joint)."""

    def __init__(self, cam: LabCamera, model_path=None, car=None) -> None:
        import mujoco

        self._mj = mujoco
        self.model = lab_model(cam, model_path, car)
        self.data = mujoco.MjData(self.model)
        self._r = mujoco.Renderer(self.model, cam.height_px, cam.width)
        self._plate = self.model.geom("car_marker").id

    def frame(self, qpos: np.ndarray) -> np.ndarray:
        self.data.qpos[:] = qpos
        self._mj.mj_forward(self.model, self.data)
        self._r.update_scene(self.data, camera="overhead")
        # no shadows or reflections: 2.6x faster under software GL; the marker lies on the
        # roof, in no shadow but the light's
        self._r.scene.flags[self._mj.mjtRndFlag.mjRND_SHADOW] = False
        self._r.scene.flags[self._mj.mjtRndFlag.mjRND_REFLECTION] = False
        rgb = self._r.render()
        return (rgb @ np.array([0.299, 0.587, 0.114])).round().astype(np.uint8)

    def marker_height(self, qpos: np.ndarray) -> float:
        """Height (m) of the roof marker's surface over the floor at qpos."""
        self.data.qpos[:] = qpos
        self._mj.mj_kinematics(self.model, self.data)
        return float(self.data.geom_xpos[self._plate][2] + PLATE_HALF_THICKNESS)

    def close(self) -> None:
        self._r.close()


class RenderedFrames:
    """The simulated lab's camera as the rig's measurement (sim.robots.measurement.FrameSource,
    measurement.kind = "rendered"): the car at each capture instant rendered by `Renderer`
    and read by carlab.aruco_logger's Logger with the lab's rig (`lab_rig`), every frame in
    order within a trial (the Logger tracks the marker from frame to frame; a new one each
    trial). The floor is measured once, from a frame of the lab with the car out of view
    (the camera does not move); the marker's height is read off the car at the first reset.

    What is drawn: a MuJoCo plant's own qpos (its model's joints copied by name; roll,
    pitch and steering as simulated), linear between control samples with quaternions
    renormalised; any other plant's pose (the car level at the model's rest height, its
    rear axle at (x, y), heading theta)."""

    def __init__(self, cam: LabCamera, plant) -> None:
        import mujoco

        from carlab.aruco_logger import Detector, estimate_floor
        from ilc.errors import JetracerError

        self._mj = mujoco
        self.cam = cam
        self.dt = float(plant.control_period)
        pm = getattr(plant, "model", None)
        if not isinstance(pm, mujoco.MjModel):
            pm = None
        car = getattr(getattr(plant, "params", None), "car", None) if pm is not None else None
        model_path = getattr(plant, "model_path", None) if pm is not None else None
        self.renderer = r = Renderer(cam, model_path, car)
        m = r.model
        self._qpos0 = m.qpos0.copy()
        self._root = int(m.joint("root").qposadr[0])
        self._axle = np.array(m.site("rear_axle").pos[:2], float)  # in the chassis frame
        self._map = _joint_map(m, pm) if pm is not None else None
        # the floor, once: the car parked far outside the view
        away = self._qpos0.copy()
        away[self._root : self._root + 3] = [1e3, 1e3, self._qpos0[self._root + 2]]
        detect = Detector(DICTIONARY)
        self.floor = estimate_floor(lab_rig(cam, 0.0), [detect(r.frame(away))])
        if CAR_MARKER_ID not in detect(r.frame(self._qpos0)):
            raise JetracerError(
                f"the rendered camera ({cam.width} x {cam.height_px} px from {cam.height:g} m) "
                f"does not find the car's {cam.marker_size:g} m marker at the floor's centre: "
                "raise measurement.marker_size or the image size, or lower camera_height"
            )
        self.rig: Rig | None = None
        self._q: list[np.ndarray] = []
        self._logger = None

    def _qpos(self, plant, pose: np.ndarray) -> np.ndarray:
        q = self._qpos0.copy()
        if self._map is not None:
            q[self._map[0]] = plant.data.qpos[self._map[1]]
            return q
        x, y, th = (float(v) for v in pose)
        c, s = math.cos(th), math.sin(th)
        ax, ay = self._axle
        a = self._root
        q[a : a + 2] = [x - (c * ax - s * ay), y - (s * ax + c * ay)]
        q[a + 3 : a + 7] = [math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)]
        return q

    def reset(self, plant, pose: np.ndarray) -> None:
        from carlab.aruco_logger import Logger

        self._q = [self._qpos(plant, pose)]
        if self.rig is None:  # the lab measures the marker's height once, the car at rest
            height = self.renderer.marker_height(self._q[0])
            self.rig = lab_rig(self.cam, height, (float(self._axle[0]), float(self._axle[1])))
        self._logger = Logger(self.rig)
        self._logger.use_floor(self.floor)

    def record(self, plant, pose: np.ndarray) -> None:
        self._q.append(self._qpos(plant, pose))

    def read(self, t: float) -> np.ndarray | None:
        q = self._state_at(t)
        rows = self._logger.feed(t, self.renderer.frame(q))
        return rows[-1][1] if rows else None

    def _state_at(self, t: float) -> np.ndarray:
        from sim.robots.measurement import linear_at

        model = self.renderer.model  # between two states the quaternions made unit again
        return linear_at(self._q, self.dt, t, lambda q: self._mj.mj_normalizeQuat(model, q))


def _joint_map(lab, plant_model) -> tuple[np.ndarray, np.ndarray]:
    """qpos indices (lab model's, plant model's) of the joints both have, by name."""
    size = {0: 7, 1: 4}  # free, ball; slide and hinge: 1
    mine, theirs = [], []
    for j in range(lab.njnt):
        name = lab.joint(j).name
        try:
            pj = plant_model.joint(name)
        except KeyError:
            continue
        n = size.get(int(lab.jnt_type[j]), 1)
        a, b = int(lab.jnt_qposadr[j]), int(pj.qposadr[0])
        mine += range(a, a + n)
        theirs += range(b, b + n)
    return np.array(mine, int), np.array(theirs, int)


def rendering_problem() -> str | None:
    """None if frames can be rendered and read here, else why not (one line): OpenCV (the
    camera extra) and an OpenGL context for MuJoCo. Where MUJOCO_GL is unset and MuJoCo not
    yet imported (it picks its GL back end once, at its first import), asks for EGL."""
    import sys

    try:
        cv2_module()
    except Exception as exc:  # noqa: BLE001 - JetracerError with the install line
        return str(exc)
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")
    why = gl_available()
    if why is None:
        return None
    return (
        " ".join(why.split()) + " (MUJOCO_GL=egl needs libEGL and a driver, Debian's libegl1 "
        "libegl-mesa0 libgl1-mesa-dri; MUJOCO_GL=osmesa needs libosmesa6)"
    )


def gl_available() -> str | None:
    """None if MuJoCo can render offscreen here, else why not (one line)."""
    try:
        import mujoco

        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
        r = mujoco.Renderer(m, 8, 8)
        r.render()
        r.close()
    except Exception as exc:  # noqa: BLE001 - any GL failure means: no rendering here
        return f"no OpenGL for MuJoCo (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}"
    return None


def simulated_trial(scenario, first_input: np.ndarray | None = None):
    """One trial of the scenario's MuJoCo car playing an input open loop (default: the
    scenario's trial-1 input): (time (S,) s, qpos (S, nq), true pose (S, 3) of the rear
    axle as the plant reports it)."""
    from sim.run import build
    from sim.scenario.references import build_reference, time_grid
    from sim.scenario.references import first_input as u1_of

    ref = build_reference(scenario.reference)
    samples = ref.sample(time_grid(ref.duration, scenario.plant.control_period))
    u = u1_of(scenario.initial_input, samples) if first_input is None else first_input
    plant = build.true_plant(scenario)
    res = plant.reset(samples.state[0], trial=1)
    qpos, pose = [plant.data.qpos.copy()], [res.pose]
    for j in range(len(samples.time) - 1):
        res = plant.step(u[j])
        qpos.append(plant.data.qpos.copy())
        pose.append(res.pose)
    return samples.time, np.array(qpos), np.array(pose)


def write_frames(
    out, scenario: str = "ellipse_robot", cam: LabCamera | None = None, every: int = 1
):
    """The simulated lab's files in folder `out`: frames/ (PNG, frames.csv: file, t), the
    rig file rig.json and the true pose truth.csv (t, x, y, theta: a trial log)."""
    import csv
    import json
    from pathlib import Path

    from sim.lab.robot_loop import write_log
    from sim.scenario import config

    cv2 = cv2_module()
    out = Path(out)
    cam = cam or LabCamera()
    time, qpos, truth = simulated_trial(config.load(scenario, {}))
    r = Renderer(cam)
    rig = lab_rig(cam, r.marker_height(qpos[0]))
    (out / "frames").mkdir(parents=True)
    with (out / "frames" / "frames.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "t"])
        for j in range(0, len(time), every):
            name = f"f{j:04d}.png"
            cv2.imwrite(str(out / "frames" / name), r.frame(qpos[j]))
            w.writerow([name, repr(float(time[j]))])
    r.close()
    (out / "rig.json").write_text(json.dumps(rig.to_dict(), indent=2) + "\n")
    write_log(out / "truth.csv", time, truth)
    return out


def main(argv: list[str] | None = None) -> int:
    """python -m carlab.sim_camera --out DIR: the simulated lab's frames, rig and truth.
    Exit code 3 (and why, on stderr) where MuJoCo cannot render here."""
    import argparse
    import sys
    from pathlib import Path

    from ilc.errors import JetracerError

    ap = argparse.ArgumentParser(prog="python -m carlab.sim_camera", description=main.__doc__)
    ap.add_argument("--out", type=Path, required=True, help="new folder")
    ap.add_argument("--scenario", default="ellipse_robot")
    ap.add_argument("--height", type=float, default=2.0, help="camera height, m")
    ap.add_argument("--size", default="640x480", help="image WIDTHxHEIGHT px")
    ap.add_argument("--marker", type=float, default=0.08, help="roof marker side, m")
    ap.add_argument("--every", type=int, default=1, help="a frame every n-th control period")
    args = ap.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        if args.out.exists():
            raise JetracerError(f"--out {args.out} exists; give a new folder")
        w, h = (int(x) for x in args.size.lower().split("x"))
        why = gl_available()
        if why:
            print(why, file=sys.stderr)
            return 3
        cam = LabCamera(height=args.height, width=w, height_px=h, marker_size=args.marker)
        write_frames(args.out, args.scenario, cam, args.every)
    except (JetracerError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"frames, rig.json and truth.csv -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
