"""The overhead camera's trial log: an ArUco marker on the car's roof -> t, x, y, theta.

    carlab-aruco calibrate-camera BOARD_IMAGES/ --board 9x6 --square 0.025 --out camera.json
    carlab-aruco log FRAMES/ --rig rig.json --fps 30 --t0 2.4 --out log1.csv
    carlab-aruco log trial1.mp4 --rig rig.json --t0 2.4 --out log1.csv
    carlab-aruco live --camera 0 --rig rig.json --sync played1.csv --out log1.csv

Per frame (`measure`): OpenCV's ArUco detector finds the markers; their corners are
undistorted with the camera's intrinsics (pinhole or fish-eye, from `calibrate-camera`) to
normalized image coordinates; the floor is the plane of the reference markers, whose
corners lie at known floor coordinates: the homography from floor to image, refined to the
camera's pose (R, t) by solvePnP, gives the camera's centre and axes in the floor frame
(`Floor`, estimated once from the first frames). Each corner of the car's marker is the
point where its viewing ray meets the plane z = car_marker.height (the marker is on the
roof, not on the floor). The marker's centre is the mean of its four corners, its heading
the mean direction of its four edges; the car's pose is the rear axle's: heading + yaw,
centre + R(theta) axle_offset.

The log is the CSV `jetracer-ilc learn --trial` reads (sim/lab/robot_loop.py load_log):
header t,x,y,theta (s, m, m, rad in (-pi, pi]), one row per frame in which the car's marker
was found (lost frames left out), t = frame time - t0, t0 being the schedule's start in the
frames' time base.

The rig file (JSON, `Rig`): the camera's intrinsics, the ArUco dictionary, the car's
marker (id, size, height above the floor, offset to the rear axle, yaw) and the reference
markers on the floor (id, centre x, y, yaw, size). Needs numpy and OpenCV
(`pip install jetracer-ilc[camera]`, opencv-python-headless).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ilc.errors import JetracerError

RIG_FORMAT = 1
LOG_COLUMNS = ("t", "x", "y", "theta")  # sim.lab.robot_loop.LOG_COLUMNS, the format learn reads
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def cv2_module():
    """OpenCV, or a JetracerError saying how to install it."""
    try:
        import cv2
    except ImportError:
        raise JetracerError(
            "the camera logger needs OpenCV: pip install 'jetracer-ilc[camera]' "
            "(opencv-python-headless)"
        ) from None
    return cv2


# ---------------------------------------------------------------------------------------
# The rig file


@dataclass(frozen=True)
class Camera:
    """Intrinsics: model "pinhole" (OpenCV's k1 k2 p1 p2 [k3 ...]) or "fisheye" (k1..k4 of
    cv2.fisheye); K (3, 3) in pixels; image size (width, height) px."""

    model: str
    K: np.ndarray
    D: np.ndarray
    width: int
    height: int

    def normalized(self, px: np.ndarray) -> np.ndarray:
        """Pixel points (N, 2) -> undistorted normalized image coordinates (N, 2)."""
        cv2 = cv2_module()
        pts = np.asarray(px, float).reshape(-1, 1, 2)
        if self.model == "fisheye":
            out = cv2.fisheye.undistortPoints(pts, self.K, self.D)
        else:
            out = cv2.undistortPoints(pts, self.K, self.D)
        return out.reshape(-1, 2)

    def to_dict(self) -> dict:
        return {"model": self.model, "width": self.width, "height": self.height,
                "K": self.K.tolist(), "D": self.D.ravel().tolist()}  # fmt: skip


@dataclass(frozen=True)
class Marker:
    """A reference marker on the floor: id, centre (x, y) m, yaw rad (direction of its top
    edge from its top-left to its top-right corner, from the floor's x axis), size m (the
    black square's side)."""

    id: int
    x: float
    y: float
    yaw: float
    size: float

    def corners(self) -> np.ndarray:
        """(4, 3) floor points of the corners in ArUco's order (top-left, top-right,
        bottom-right, bottom-left of the printed marker lying face up), z = 0."""
        h = self.size / 2
        local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        xy = local @ np.array([[c, s], [-s, c]]) + [self.x, self.y]
        return np.column_stack([xy, np.zeros(4)])


@dataclass(frozen=True)
class CarMarker:
    """The marker on the car: id; size m (black square's side); height m of its surface
    above the floor; axle_offset (2,) m, the rear axle's position from the marker's centre
    in the car's frame (x forward, y left); yaw rad, the car's heading minus the marker's
    (its top-left -> top-right edge)."""

    id: int
    size: float
    height: float
    axle_offset: tuple[float, float]
    yaw: float


@dataclass(frozen=True)
class Rig:
    """What the logger needs to know of the lab (module docstring); `load` reads it from
    JSON with unknown keys rejected."""

    camera: Camera
    dictionary: str
    car: CarMarker
    references: tuple[Marker, ...]
    floor_frames: int = 10  # frames averaged for the floor's pose

    @staticmethod
    def from_dict(d: dict, source: str = "rig") -> Rig:
        def need(obj: dict, keys: set[str], where: str, optional: set[str] = frozenset()) -> None:
            if not isinstance(obj, dict):
                raise JetracerError(f"{source}: {where} must be an object")
            missing, extra = keys - set(obj), set(obj) - keys - optional
            if missing or extra:
                raise JetracerError(
                    f"{source}: {where} needs keys {', '.join(sorted(keys))}"
                    + (f"; missing {', '.join(sorted(missing))}" if missing else "")
                    + (f"; unknown {', '.join(sorted(extra))}" if extra else "")
                )

        top = {"format", "camera", "dictionary", "car_marker", "reference_markers"}
        need(d, top, "the file", {"floor_frames"})
        if d["format"] != RIG_FORMAT:
            raise JetracerError(f"{source}: format must be {RIG_FORMAT}")
        try:
            cam = d["camera"]
            need(cam, {"model", "width", "height", "K", "D"}, "camera", {"rms"})
            if cam["model"] not in ("pinhole", "fisheye"):
                raise JetracerError(f"{source}: camera.model must be pinhole or fisheye")
            K = np.array(cam["K"], float)
            D = np.array(cam["D"], float)
            if K.shape != (3, 3) or not np.all(np.isfinite(K)) or not np.all(np.isfinite(D)):
                raise JetracerError(f"{source}: camera.K must be 3 x 3 numbers, D numbers")
            if cam["model"] == "fisheye" and D.size != 4:
                raise JetracerError(f"{source}: a fisheye camera.D has 4 numbers (k1..k4)")
            camera = Camera(cam["model"], K, D, int(cam["width"]), int(cam["height"]))
            cm = d["car_marker"]
            need(cm, {"id", "size", "height", "axle_offset", "yaw"}, "car_marker")
            car = CarMarker(int(cm["id"]), float(cm["size"]), float(cm["height"]),
                            (float(cm["axle_offset"][0]), float(cm["axle_offset"][1])),
                            float(cm["yaw"]))  # fmt: skip
            refs = []
            for i, r in enumerate(d["reference_markers"]):
                need(r, {"id", "x", "y", "yaw", "size"}, f"reference_markers[{i}]")
                refs.append(Marker(int(r["id"]), *(float(r[k]) for k in ("x", "y", "yaw", "size"))))
        except (TypeError, ValueError, IndexError):
            raise JetracerError(f"{source}: a value is not a number where one belongs") from None
        if len(refs) < 2:
            raise JetracerError(f"{source}: needs at least 2 reference_markers (the floor)")
        ids = [r.id for r in refs] + [car.id]
        if len(set(ids)) != len(ids):
            raise JetracerError(f"{source}: marker ids must differ, got {ids}")
        if not (car.size > 0 and all(r.size > 0 for r in refs)):
            raise JetracerError(f"{source}: marker sizes must be > 0 m")
        frames = int(d.get("floor_frames", 10))
        if frames < 1:
            raise JetracerError(f"{source}: floor_frames must be >= 1")
        return Rig(camera, str(d["dictionary"]), car, tuple(refs), frames)

    @staticmethod
    def load(path: Path) -> Rig:
        path = Path(path)
        if not path.is_file():
            raise JetracerError(f"rig file {path} not found")
        try:
            d = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError) as exc:
            raise JetracerError(f"rig file {path} is not JSON ({exc})") from None
        return Rig.from_dict(d, str(path))

    def to_dict(self) -> dict:
        c = self.car
        return {
            "format": RIG_FORMAT,
            "camera": self.camera.to_dict(),
            "dictionary": self.dictionary,
            "car_marker": {
                "id": c.id,
                "size": c.size,
                "height": c.height,
                "axle_offset": list(c.axle_offset),
                "yaw": c.yaw,
            },  # fmt: skip
            "reference_markers": [
                {"id": r.id, "x": r.x, "y": r.y, "yaw": r.yaw, "size": r.size}
                for r in self.references
            ],
            "floor_frames": self.floor_frames,
        }


# ---------------------------------------------------------------------------------------
# Detection and geometry


class Detector:
    """OpenCV's ArUco detector for the rig's dictionary, tuned for small markers."""

    def __init__(self, dictionary: str) -> None:
        cv2 = cv2_module()
        code = getattr(cv2.aruco, dictionary, None)
        if not isinstance(code, int) or not dictionary.startswith("DICT_"):
            raise JetracerError(f"unknown ArUco dictionary {dictionary!r} (e.g. DICT_4X4_50)")
        params = cv2.aruco.DetectorParameters()
        # A marker seen from 2 m is about 12 px wide (2 px a cell): candidates down to 1 % of
        # the image's side, 8 px a cell sampled when reading the bits, a wider margin of
        # each cell ignored (its edges blur into the next), a looser polygon fit. The
        # corners only start the pose: `refine_pose` fits the whole marker.
        params.minMarkerPerimeterRate = 0.01
        params.perspectiveRemovePixelPerCell = 8
        params.perspectiveRemoveIgnoredMarginPerCell = 0.3
        params.adaptiveThreshWinSizeMin = 3
        params.adaptiveThreshWinSizeStep = 4
        params.polygonalApproxAccuracyRate = 0.05
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        self._det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(code), params)
        self._cv2 = cv2

    def __call__(self, image: np.ndarray) -> dict[int, np.ndarray]:
        """{marker id: (4, 2) corner pixels} of the markers found in `image` (gray or BGR)."""
        gray = image if image.ndim == 2 else self._cv2.cvtColor(image, self._cv2.COLOR_BGR2GRAY)
        corners, ids, _ = self._det.detectMarkers(gray)
        if ids is None:
            return {}
        return {
            int(i): c.reshape(4, 2).astype(float) for i, c in zip(ids.ravel(), corners, strict=True)
        }


@dataclass(frozen=True)
class Floor:
    """The camera's pose over the floor: R (3, 3) and t (3,) map floor points to camera
    coordinates (X_c = R X + t); centre (3,) the camera's position in the floor frame."""

    R: np.ndarray
    t: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.t

    def on_plane(self, normalized: np.ndarray, z: float) -> np.ndarray:
        """Floor-frame points (N, 3) where the rays through the normalized image points
        (N, 2) meet the plane at height z (m)."""
        rays = np.column_stack([normalized, np.ones(len(normalized))]) @ self.R  # R^T r
        c = self.centre
        s = (z - c[2]) / rays[:, 2]
        return c + s[:, None] * rays


def floor_from_points(floor_xyz: np.ndarray, normalized: np.ndarray) -> Floor:
    """The camera's pose from reference corners: floor points (N, 3) with z = 0 and their
    normalized image points (N, 2). The floor-to-image homography H ~ [r1 r2 t] starts it;
    solvePnP (Levenberg-Marquardt on the reprojection error) refines it."""
    cv2 = cv2_module()
    H, _ = cv2.findHomography(floor_xyz[:, :2], normalized, 0)
    if H is None:
        raise JetracerError("the reference markers' corners give no floor homography")
    lam = 2.0 / (np.linalg.norm(H[:, 0]) + np.linalg.norm(H[:, 1]))
    if H[2, 2] < 0:  # the floor lies in front of the camera: t_z > 0
        lam = -lam
    r1, r2, t = lam * H[:, 0], lam * H[:, 1], lam * H[:, 2]
    u, _, vt = np.linalg.svd(np.column_stack([r1, r2, np.cross(r1, r2)]))
    R = u @ vt
    rvec, _ = cv2.Rodrigues(R)
    ok, rvec, tvec = cv2.solvePnP(
        floor_xyz.astype(float), normalized.reshape(-1, 1, 2).astype(float), np.eye(3), None,
        rvec, t.reshape(3, 1), True, cv2.SOLVEPNP_ITERATIVE,
    )  # fmt: skip
    if not ok:
        raise JetracerError("solvePnP found no camera pose from the reference markers")
    return Floor(cv2.Rodrigues(rvec)[0], tvec.ravel())


def estimate_floor(rig: Rig, detections: Iterable[dict[int, np.ndarray]]) -> Floor:
    """The floor from the reference markers seen in some frames: each marker's corners
    averaged over the frames that saw it (the camera and the floor do not move)."""
    sums: dict[int, list[np.ndarray]] = {}
    for det in detections:
        for ref in rig.references:
            if ref.id in det:
                sums.setdefault(ref.id, []).append(det[ref.id])
    if not sums:
        raise JetracerError(
            f"no reference marker (ids {[r.id for r in rig.references]}) in the first "
            f"{rig.floor_frames} frames: the floor cannot be found"
        )
    xyz = np.concatenate([r.corners() for r in rig.references if r.id in sums])
    px = np.concatenate([np.mean(sums[r.id], axis=0) for r in rig.references if r.id in sums])
    return floor_from_points(xyz, rig.camera.normalized(px))


def marker_from_corners(rig: Rig, floor: Floor, corners_px: np.ndarray) -> tuple[np.ndarray, float]:
    """The car marker's centre (2,) m and heading rad (its top-left -> top-right edge) from
    its corner pixels (4, 2) in ArUco's order: each corner's ray met with the plane
    z = car_marker.height, the centre their mean, the heading the mean of the four edges."""
    p = floor.on_plane(rig.camera.normalized(corners_px), rig.car.height)[:, :2]
    ex = (p[1] - p[0]) + (p[2] - p[3])
    ey = (p[0] - p[3]) + (p[1] - p[2])  # the side edges, turned by -90 deg below
    d = ex + np.array([ey[1], -ey[0]])
    return p.mean(axis=0), math.atan2(d[1], d[0])


#: the refinement's top view of the marker: PX_PER_CELL px a cell (the marker is 6 cells),
#: the view 12 cells wide around the first estimate (the plate is 8)
PX_PER_CELL, VIEW_CELLS = 6, 12
#: A frame where the detector misses the marker is fitted from the last two poses if the
#: last is at most TRACK_GAP s old, and kept if the fit's correlation is at least
#: TRACK_MIN_CORRELATION (documented choices: the fits of detected markers on the rendered
#: frames correlate at 0.98-0.996, docs/lab_programs.md)
TRACK_GAP, TRACK_MIN_CORRELATION = 0.2, 0.9
#: ECC's Gaussian smoothing of both images, top-view px (odd)
GAUSS_FILTER = 5


class Refiner:
    """The marker's pose fitted to the whole image of it, not only its corners: the
    image around the first estimate is resampled as a top view of the plane
    z = car_marker.height (through the camera's own projection, distortion included), where
    the marker is a rotated and shifted copy of its known pattern with its one-cell white
    margin; OpenCV's ECC alignment (findTransformECC, MOTION_EUCLIDEAN) finds that shift and
    rotation to a fraction of a pixel."""

    def __init__(self, rig: Rig, floor: Floor) -> None:
        cv2 = cv2_module()
        self.cv2, self.rig, self.floor = cv2, rig, floor
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, rig.dictionary))
        k = PX_PER_CELL
        img = cv2.aruco.generateImageMarker(d, rig.car.id, 6 * k)
        self.template = cv2.copyMakeBorder(img, k, k, k, k, cv2.BORDER_CONSTANT, value=255)
        self.template = self.template.astype(np.float32)
        self.res = rig.car.size / 6 / k  # m per top-view pixel
        self.rvec = cv2.Rodrigues(floor.R)[0]
        n = VIEW_CELLS * k
        self.n = n
        self.grid = (np.mgrid[0:n, 0:n][::-1].reshape(2, -1).T - (n - 1) / 2) * self.res

    def __call__(self, image: np.ndarray, centre: np.ndarray, psi: float):
        """(centre (2,), heading, correlation of the fit in [-1, 1]) refined, or None where
        ECC does not converge."""
        cv2, cam = self.cv2, self.rig.camera
        n, r = self.n, self.res
        # top-view pixel (j, i) -> plane point (x0 + j r, y0 - i r): rows run towards -y
        x0, y0 = centre[0] - (n - 1) / 2 * r, centre[1] + (n - 1) / 2 * r
        pts = np.column_stack([self.grid[:, 0] + centre[0], -self.grid[:, 1] + centre[1],
                               np.full(len(self.grid), self.rig.car.height)])  # fmt: skip
        pts = pts.reshape(-1, 1, 3)
        if cam.model == "fisheye":
            px, _ = cv2.fisheye.projectPoints(pts, self.rvec, self.floor.t, cam.K, cam.D)
        else:
            px, _ = cv2.projectPoints(pts, self.rvec, self.floor.t, cam.K, cam.D)
        px = px.reshape(n, n, 2).astype(np.float32)
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        view = cv2.remap(gray.astype(np.float32), px[..., 0], px[..., 1], cv2.INTER_CUBIC)
        # OpenCV's Euclidean ECC reads the angle back from the warp by arcsin, so it holds
        # only within +-90 deg: the template is turned by quarter turns (exact, np.rot90 is
        # counter-clockwise in the top view) to leave ECC less than 45 deg.
        k = round(psi / (math.pi / 2))
        template = np.ascontiguousarray(np.rot90(self.template, k))
        rest = psi - k * math.pi / 2
        m = template.shape[0]
        uc = (m - 1) / 2
        c, s = math.cos(rest), math.sin(rest)
        tj = (centre[0] - x0) / r - c * uc - s * uc
        ti = (y0 - centre[1]) / r + s * uc - c * uc
        warp = np.array([[c, s, tj], [-s, c, ti]], np.float32)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-6)
        try:
            rho, warp = cv2.findTransformECC(
                template, view, warp, cv2.MOTION_EUCLIDEAN, crit, None, GAUSS_FILTER
            )
        except cv2.error:
            return None
        j, i = warp @ np.array([uc, uc, 1.0])
        psi = math.atan2(-warp[1, 0], warp[0, 0]) + k * math.pi / 2
        return np.array([x0 + j * r, y0 - i * r]), psi, float(rho)


def axle_pose(rig: Rig, centre: np.ndarray, psi: float) -> np.ndarray:
    """[x, y, theta] (m, m, rad in (-pi, pi]) of the rear axle from the marker's centre and
    heading: theta = psi + car_marker.yaw, axle = centre + R(theta) axle_offset."""
    theta = psi + rig.car.yaw
    c, s = math.cos(theta), math.sin(theta)
    dx, dy = rig.car.axle_offset
    x, y = centre + [c * dx - s * dy, s * dx + c * dy]
    return np.array([x, y, math.atan2(math.sin(theta), math.cos(theta))])


class Logger:
    """Frames in, poses out: the floor from the first rig.floor_frames frames (held back
    until then), then the car's pose in every frame where its marker is found; with
    `refine` (default) the marker's pose is fitted by `Refiner`, else taken from its
    corners. With `refine`, a frame where the detector misses the marker is fitted from
    the pose the last two frames predict (TRACK_GAP, TRACK_MIN_CORRELATION). A frame
    without a converged fit is left out, as a lost frame."""

    def __init__(self, rig: Rig, refine: bool = True) -> None:
        self.rig, self.refine = rig, refine
        self.detect = Detector(rig.dictionary)
        self.floor: Floor | None = None
        self._refiner: Refiner | None = None
        self._held: list[tuple[float, np.ndarray, dict[int, np.ndarray]]] = []
        self.lost = 0  # frames without the car's pose
        self.tracked = 0  # frames with a pose where the detector missed the marker
        self._last: list[tuple[float, np.ndarray, float]] = []  # last two (t, centre, psi)

    def use_floor(self, floor: Floor) -> None:
        """Take the camera's pose over the floor as known (measured once for a camera that
        does not move) instead of estimating it from the first frames: every frame fed from
        now on gives its row at once."""
        if self._held:
            raise RuntimeError("use_floor before the first frame")  # a bug, not user input
        self.floor = floor
        self._refiner = Refiner(self.rig, floor)

    def _check_size(self, image: np.ndarray) -> None:
        h, w = image.shape[:2]
        if (w, h) != (self.rig.camera.width, self.rig.camera.height):
            raise JetracerError(
                f"frame is {w} x {h} px, the camera calibration {self.rig.camera.width} x "
                f"{self.rig.camera.height}: calibrate at the logging resolution"
            )

    def feed(self, t: float, image: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """The (t, pose) rows this frame releases (none while the floor is being found)."""
        self._check_size(image)
        det = self.detect(image)
        if self.floor is None:
            self._held.append((t, image, det))
            if len(self._held) < self.rig.floor_frames:
                return []
            return self._release()
        return self._rows([(t, image, det)])

    def finish(self) -> list[tuple[float, np.ndarray]]:
        """Rows of frames still held (fewer frames than floor_frames in all)."""
        return self._release() if self.floor is None and self._held else []

    def _release(self) -> list[tuple[float, np.ndarray]]:
        self.floor = estimate_floor(self.rig, (d for _, _, d in self._held))
        self._refiner = Refiner(self.rig, self.floor)
        held, self._held = self._held, []
        return self._rows(held)

    def _rows(self, frames) -> list[tuple[float, np.ndarray]]:
        cid, out = self.rig.car.id, []
        for t, image, det in frames:
            fit = None
            if cid in det:
                centre, psi = marker_from_corners(self.rig, self.floor, det[cid])
                fit = self._refiner(image, centre, psi) if self.refine else (centre, psi, 1.0)
            elif self.refine and self._last and t - self._last[-1][0] <= TRACK_GAP:
                # not detected: fitted from where the last frames put it (constant velocity)
                fit = self._refiner(image, *self._predict(t))
                if fit is not None and fit[2] < TRACK_MIN_CORRELATION:
                    fit = None
                self.tracked += fit is not None
            if fit is None:
                self.lost += 1
                continue
            self._last = [*self._last[-1:], (t, fit[0], fit[1])]
            out.append((t, axle_pose(self.rig, fit[0], fit[1])))
        return out

    def _predict(self, t: float) -> tuple[np.ndarray, float]:
        (t1, c1, p1) = self._last[-1]
        if len(self._last) < 2:
            return c1, p1
        (t0, c0, p0) = self._last[0]
        a = (t - t1) / (t1 - t0)
        dp = math.atan2(math.sin(p1 - p0), math.cos(p1 - p0))
        return c1 + a * (c1 - c0), p1 + a * dp


def write_log(path: Path, rows: list[tuple[float, np.ndarray]]) -> Path:
    """The trial log (LOG_COLUMNS) to 17 digits, written atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(LOG_COLUMNS)
        for t, pose in rows:
            w.writerow([f"{x:.17g}" for x in (t, *pose)])
    tmp.replace(path)
    return path


def log_frames(
    rig: Rig, frames: Iterable[tuple[float, np.ndarray]], t0: float, refine: bool = True
) -> list:
    """Rows (t - t0, pose) for every frame (t s, image) in which the car was found, in
    time order (lost frames left out)."""
    logger = Logger(rig, refine)
    rows = []
    last = -math.inf
    for t, image in frames:
        if not t > last:
            raise JetracerError(f"frame times must increase (t = {t} after {last})")
        last = t
        rows += logger.feed(t, image)
    rows += logger.finish()
    return [(t - t0, pose) for t, pose in rows]


# ---------------------------------------------------------------------------------------
# Sources of frames


def folder_frames(folder: Path, fps: float | None) -> Iterator[tuple[float, np.ndarray]]:
    """Images of a folder in name order; times from a frames.csv (columns file, t) in the
    folder, else frame index / fps."""
    cv2 = cv2_module()
    index = folder / "frames.csv"
    if index.is_file():
        with index.open(newline="") as fh:
            try:
                items = [(folder / r["file"], float(r["t"])) for r in csv.DictReader(fh)]
            except (KeyError, TypeError, ValueError):
                raise JetracerError(f"{index} needs columns file, t (t a number, s)") from None
    else:
        if not fps or not fps > 0:
            raise JetracerError(f"{folder} has no frames.csv (file, t): give --fps")
        files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        items = [(p, i / fps) for i, p in enumerate(files)]
    if not items:
        raise JetracerError(f"no frames in {folder}")
    for path, t in items:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise JetracerError(f"{path} is not an image OpenCV can read")
        yield t, image


def video_frames(path: Path, fps: float | None) -> Iterator[tuple[float, np.ndarray]]:
    """Frames of a video file; times from the container (or frame index / fps)."""
    cv2 = cv2_module()
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise JetracerError(f"{path} is not a video OpenCV can open")
    i = 0
    try:
        while True:
            ok, image = cap.read()
            if not ok:
                break
            t = i / fps if fps else cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            i += 1
            yield t, image
    finally:
        cap.release()
    if i == 0:
        raise JetracerError(f"{path}: no frames")


def t0_of_record(path: Path) -> float:
    """The wall-clock start (time.time(), s) that carlab.player wrote into its record."""
    path = Path(path)
    if not path.is_file():
        raise JetracerError(f"player record {path} not found")
    for line in path.read_text().splitlines():
        if line.startswith("# t0_unix = "):
            return float(line.split("=", 1)[1])
    raise JetracerError(f"{path} has no '# t0_unix = ' line: not a carlab-player record")


# ---------------------------------------------------------------------------------------
# Camera calibration from board images


def calibrate_camera(
    folder: Path, board: tuple[int, int], square: float, model: str
) -> tuple[Camera, float, int]:
    """Intrinsics from chessboard images in `folder`: board = inner corners (columns,
    rows), square = side of a square (m; sets no intrinsic, only the board's scale).
    Returns the camera, the RMS reprojection error (px) and the number of images used."""
    cv2 = cv2_module()
    files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    cols, rows = board
    obj = np.zeros((cols * rows, 1, 3))
    obj[:, 0, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    objs, imgs, size = [], [], None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    for p in files:
        gray = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            continue
        if size is not None and gray.shape[::-1] != size:
            raise JetracerError(f"{p} is {gray.shape[::-1]} px, the others {size}")
        size = gray.shape[::-1]
        found, corners = cv2.findChessboardCorners(gray, (cols, rows))
        if not found:
            continue
        corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit)
        objs.append(obj)
        imgs.append(corners.reshape(-1, 1, 2).astype(float))
    if len(imgs) < 4:
        raise JetracerError(
            f"the {cols} x {rows} board was found in {len(imgs)} of {len(files)} images of "
            f"{folder}; need at least 4 (check --board: inner corners, columns x rows)"
        )
    if model == "fisheye":
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        rms, K, D, _, _ = cv2.fisheye.calibrate(
            objs, imgs, size, np.eye(3), np.zeros(4), flags=flags, criteria=crit
        )
    else:
        rms, K, D, _, _ = cv2.calibrateCamera(
            [o.reshape(-1, 3).astype(np.float32) for o in objs],
            [i.astype(np.float32) for i in imgs], size, None, None,
        )  # fmt: skip
    return Camera(model, K, np.asarray(D).ravel(), size[0], size[1]), float(rms), len(imgs)


# ---------------------------------------------------------------------------------------
# Command line


def _cmd_calibrate(args) -> int:
    try:
        cols, rows = (int(x) for x in args.board.lower().split("x"))
    except ValueError:
        raise JetracerError(
            f"--board must be COLSxROWS inner corners, e.g. 9x6; got {args.board}"
        ) from None
    if args.out.exists():
        raise JetracerError(f"--out {args.out} exists; give a new file name")
    if not args.folder.is_dir():
        raise JetracerError(f"{args.folder} is not a folder of board images")
    cam, rms, n = calibrate_camera(args.folder, (cols, rows), args.square, args.model)
    args.out.write_text(json.dumps({**cam.to_dict(), "rms": rms}, indent=2) + "\n")
    print(f"{args.model} camera from {n} images, RMS reprojection error {rms:.3f} px -> {args.out}")
    return 0


def _check_out(out: Path) -> None:
    if out.exists():
        raise JetracerError(f"--out {out} exists; give a new file name")
    if not out.parent.is_dir():
        raise JetracerError(f"--out {out}: folder {out.parent} does not exist")


def _cmd_log(args) -> int:
    _check_out(args.out)
    rig = Rig.load(args.rig)
    src = Path(args.source)
    if src.is_dir():
        frames = folder_frames(src, args.fps)
    elif src.is_file():
        frames = video_frames(src, args.fps)
    else:
        raise JetracerError(f"{src} is neither a folder of frames nor a video file")
    rows = log_frames(rig, frames, args.t0)
    if len(rows) < 2:
        raise JetracerError(f"the car's marker (id {rig.car.id}) was found in {len(rows)} frames")
    write_log(args.out, rows)
    print(f"{len(rows)} frames with the car -> {args.out}")
    return 0


def _cmd_live(args) -> int:
    """Frames from a camera index or stream URL until Ctrl-C or --duration; times are the
    wall clock at capture, t0 from the player's record (--sync) once it exists."""
    cv2 = cv2_module()
    _check_out(args.out)
    rig = Rig.load(args.rig)
    cap = cv2.VideoCapture(int(args.camera) if args.camera.isdigit() else args.camera)
    if not cap.isOpened():
        raise JetracerError(f"camera {args.camera} does not open")
    cap.set(cv2.CAP_PROP_FRAME_WIDTH, rig.camera.width)
    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, rig.camera.height)

    def frames() -> Iterator[tuple[float, np.ndarray]]:
        end = time.time() + args.duration if args.duration else math.inf
        last = time.time()
        try:
            while time.time() < end:
                ok, image = cap.read()
                now = time.time()
                if ok:
                    last = now
                    yield now, image
                elif now - last > args.lost_after:
                    print(f"no frame from camera {args.camera} for {args.lost_after:g} s: "
                          "logging ends", file=sys.stderr)  # fmt: skip
                    return
                else:
                    time.sleep(0.005)  # a camera between frames, or gone: no busy loop
        except KeyboardInterrupt:
            return

    print("logging; Ctrl-C ends", file=sys.stderr)
    rows = log_frames(rig, frames(), 0.0)
    cap.release()
    try:
        t0 = t0_of_record(args.sync)
    except JetracerError as exc:
        # the frames are the lab's data: kept on the wall clock, synced later
        raw, n = args.out.with_name(args.out.stem + ".unsynced.csv"), 1
        while raw.exists():  # never over an earlier run's frames
            n += 1
            raw = args.out.with_name(f"{args.out.stem}.unsynced-{n}.csv")
        write_log(raw, rows)
        raise JetracerError(
            f"{exc}; the {len(rows)} frames are kept in {raw} (t on the wall clock): "
            f"carlab-aruco sync {raw} --sync RECORD --out {args.out}"
        ) from None
    write_log(args.out, [(t - t0, pose) for t, pose in rows])
    print(f"{len(rows)} frames with the car -> {args.out}")
    return 0


def _cmd_sync(args) -> int:
    """A log on the wall clock (live's .unsynced.csv) put on the schedule's clock."""
    _check_out(args.out)
    rows = read_log_rows(args.log)
    t0 = t0_of_record(args.sync)
    write_log(args.out, [(t - t0, pose) for t, pose in rows])
    print(f"{len(rows)} frames, t0 {t0!r} -> {args.out}")
    return 0


def read_log_rows(path: Path) -> list[tuple[float, np.ndarray]]:
    """The rows (t, [x, y, theta]) of a log write_log wrote."""
    path = Path(path)
    if not path.is_file():
        raise JetracerError(f"log {path} not found")
    rows = []
    with path.open(newline="") as fh:
        for n, rec in enumerate(csv.reader(line for line in fh if not line.startswith("#"))):
            if n == 0:
                if [c.strip() for c in rec] != list(LOG_COLUMNS):
                    raise JetracerError(f"{path}: not a camera log (header t, x, y, theta)")
                continue
            try:
                t, *pose = (float(c) for c in rec)
            except ValueError:
                raise JetracerError(f"{path}: line {n + 1} is not four numbers") from None
            if len(pose) != 3:
                raise JetracerError(f"{path}: line {n + 1} is not four numbers")
            rows.append((t, np.array(pose)))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="carlab-aruco", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("calibrate-camera", help="intrinsics from chessboard images")
    c.add_argument("folder", type=Path)
    c.add_argument("--board", required=True, help="inner corners COLSxROWS, e.g. 9x6")
    c.add_argument("--square", type=float, default=1.0, help="square side, m")
    c.add_argument("--model", choices=("fisheye", "pinhole"), default="fisheye")
    c.add_argument("--out", type=Path, required=True, help="camera JSON (the rig's camera)")
    c.set_defaults(func=_cmd_calibrate)
    lg = sub.add_parser("log", help="a folder of frames or a video -> trial log")
    lg.add_argument("source", help="folder of frames (frames.csv: file, t; or --fps) or video")
    lg.add_argument("--rig", type=Path, required=True)
    lg.add_argument("--fps", type=float, default=None, help="frame rate, if no frame times")
    lg.add_argument("--t0", type=float, default=0.0, help="the schedule's start in frame time, s")
    lg.add_argument("--out", type=Path, required=True)
    lg.set_defaults(func=_cmd_log)
    lv = sub.add_parser("live", help="a camera (index or stream URL) -> trial log")
    lv.add_argument("--camera", default="0")
    lv.add_argument("--rig", type=Path, required=True)
    lv.add_argument("--sync", type=Path, required=True, help="the player's record (t0_unix)")
    lv.add_argument("--duration", type=float, default=None, help="s (default: until Ctrl-C)")
    lv.add_argument("--lost-after", type=float, default=2.0,
                    help="s without a frame after which logging ends (a camera gone)")  # fmt: skip
    lv.add_argument("--out", type=Path, required=True)
    lv.set_defaults(func=_cmd_live)
    sy = sub.add_parser("sync", help="a log on the wall clock -> the schedule's clock")
    sy.add_argument("log", type=Path, help="live's OUT.unsynced.csv")
    sy.add_argument("--sync", type=Path, required=True, help="the player's record (t0_unix)")
    sy.add_argument("--out", type=Path, required=True)
    sy.set_defaults(func=_cmd_sync)
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except JetracerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
