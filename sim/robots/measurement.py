"""The pose as the robot measures it: an overhead camera and an ArUco marker (Sec. 6).

`MeasuredPlant` wraps any Plant and replaces the pose it reports by a camera measurement:

- frames are captured at c_m = m P (m integer, P = `period`); frame m shows the true pose
  at c_m, linearly interpolated between the control samples around it (theta on the
  unwrapped heading the wrapped plant reports); before t = 0 the car stands at pose0;
- frame m carries noise n_m ~ N(0, diag(s_xy^2, s_xy^2, s_theta^2)), drawn in frame order
  from numpy's PCG64 seeded by SeedSequence((seed, trial, STREAM)): the same run gives the
  same noise, every trial gets its own;
- frame m is lost with probability `drop_rate`, drawn in frame order from its own stream
  SeedSequence((seed, trial, DROP_STREAM)), so the noise of the frames that arrive does not
  depend on the drop rate;
- the tracker reports theta wrapped into (-pi, pi] (`theta = "wrapped"`, a lab tracker's
  atan2) or as it is (`"continuous"`);
- frame m arrives at c_m + tau (tau = `latency`); at control time t_j = j dt the controller
  sees the newest frame that has arrived, m_j = floor((t_j - tau) / P) (1e-9 slack for the
  float grid), held until the next one arrives (zero-order hold of frames), so the age of
  what it sees is t_j - c_{m_j}, in [tau, tau + P) with no frame lost. A lost frame leaves
  the previous one held (the rig's pose is the newest frame it received; before any, the
  start pose it placed the car at).

With `kind = "rendered"` (or any `FrameSource` given) a frame's reading is not the true pose
plus noise but what a frame source reports for the capture instant c_m, in frame order:
carlab.sim_camera.RenderedFrames draws the car with its roof marker from the overhead
camera there and reads it with the ArUco logger (a frame in which it finds no car is lost,
as a dropped one); the noise above, if any, is added to that reading (what a real camera
adds to ideal frames), and the frame may still be dropped.

The rig unwraps theta itself, frame by frame as they arrive: a reading w becomes the
2 pi branch nearest the heading the rig last had, w + 2 pi round((theta_last - w) / 2 pi)
(the car turns far less than pi between two frames), starting from the start pose.

StepResult.pose is that rig pose, what the controller of the running trial sees; extras
keep the wrapped plant's channels and add "true_pose" (3,), the pose the plant actually
reached at t_j, "seen_pose" (3,), the rig pose again (kept when the experiment replaces
the trial's state by the camera log), and the tracker's log: "camera_frame" 1 where a frame
captured in (t_j - dt, t_j] arrived (0 where it was lost or none was captured) and
"camera_pose" (3,) that frame as the tracker reports it (theta wrapped), the previous one
held where there is none (the channels a plant reports stay finite, sim.validation.check).

`logged_trial` turns a trial into the lab's view after the trial: state = the camera log
on the trial grid (theta unwrapped from the start pose on, lost frames linearly
interpolated between the frames around them, the ends held), time-aligned to the capture
instants (no latency: a lab's tracker stamps each frame with its capture time), exact at
the frames when P is a multiple of dt, at most dt off otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from ilc.errors import JetracerError
from ilc.trial import TrialData, tracking_error
from sim.robots.params import MeasurementParams
from sim.robots.plant import Plant, StartMotion, StepResult, World

STREAM = 0x6D656173  # "meas": keeps these draws apart from other users of the run seed
DROP_STREAM = 0x64726F70  # "drop": the lost frames, apart from the noise
TWO_PI = 2.0 * math.pi


def check_frame_period(period: float, control_period: float) -> None:
    """The camera's frame period (s) no shorter than the control period (s): frames faster
    than the loop would never be seen (frames at instants between control samples are fine,
    the true pose is interpolated there). The one home of the rule: `MeasuredPlant` and the
    scenario check (sim.scenario.config.resolve) call it."""
    if not period >= control_period - 1e-9:
        raise JetracerError(
            f"measurement.period must be >= plant.control_period ({control_period} s), got {period}"
        )


def wrap_angle(theta: float) -> float:
    """theta wrapped into (-pi, pi], as a tracker's atan2 reports it."""
    w = math.remainder(theta, TWO_PI)
    return math.pi if w == -math.pi else w


def unwrap_near(theta: float, last: float) -> float:
    """The 2 pi branch of theta nearest `last` (rad); theta itself when it is on it."""
    return theta + TWO_PI * round((last - theta) / TWO_PI)


def linear_at(
    rows: Sequence[np.ndarray], dt: float, t: float, fix: Callable | None = None
) -> np.ndarray:
    """The samples `rows` (taken every dt from 0) at time t: linear between two samples, the
    sample itself on one (to 1e-9 of dt) or past the last, the first before 0. fix: applied
    in place to an interpolated sample only (a quaternion made unit again)."""
    if t <= 0.0:
        return rows[0]
    f = t / dt
    i = math.floor(f + 1e-9)
    frac = f - i
    if abs(frac) < 1e-9 or i + 1 >= len(rows):
        return rows[min(i, len(rows) - 1)]
    out = rows[i] * (1.0 - frac) + rows[i + 1] * frac
    if fix is not None:
        fix(out)
    return out


class FrameSource(Protocol):
    """A camera that sees the car itself (measurement.kind = "rendered"). `reset(plant,
    pose)` after the wrapped plant's reset and `record(plant, pose)` after each of its
    steps (pose (3,): the true pose it reported) keep what a frame is drawn from;
    `read(t)`, called for increasing capture times t up to the last sample recorded
    (t <= 0: the car as reset), returns the pose [x, y, theta] (theta in (-pi, pi]) the
    tracker reports for the frame captured at t, or None where it finds no car in it."""

    def reset(self, plant: Plant, pose: np.ndarray) -> None: ...

    def record(self, plant: Plant, pose: np.ndarray) -> None: ...

    def read(self, t: float) -> np.ndarray | None: ...


class MeasuredPlant:
    """Any Plant seen through the camera of MeasurementParams (module docstring); `frames`
    the source of kind = "rendered" (sim.run.build.plant makes carlab.sim_camera's)."""

    def __init__(
        self,
        plant: Plant,
        params: MeasurementParams | None = None,
        seed: int = 0,
        frames: FrameSource | None = None,
    ) -> None:
        if isinstance(seed, bool) or not (isinstance(seed, int) and seed >= 0):
            raise JetracerError(f"seed must be an integer >= 0 for the camera noise, got {seed}")
        self.plant = plant
        self.measurement = params or MeasurementParams()
        self.seed = seed
        if self.measurement.kind == "rendered" and frames is None:
            raise JetracerError(
                "measurement.kind = 'rendered' needs its frame source "
                "(carlab.sim_camera.RenderedFrames; sim.run.build.plant makes it)"
            )
        if frames is not None and self.measurement.theta != "wrapped":
            raise JetracerError(
                "a camera that reads frames reports theta as its tracker does, wrapped: "
                "measurement.theta must be 'wrapped'"
            )
        self.frames = frames
        self._read: list[np.ndarray | None] = []  # the source's readings, frame order
        self.name = f"{plant.name}+camera"
        self.control_period = plant.control_period
        self.channels = (*plant.channels, "true_pose", "seen_pose", "camera_pose", "camera_frame")
        check_frame_period(self.measurement.period, self.control_period)
        self._std = np.array(
            [self.measurement.noise_xy, self.measurement.noise_xy, self.measurement.noise_theta]
        )
        self._wrap = self.measurement.theta == "wrapped"
        self._true: list[np.ndarray] = []
        self._rng = np.random.default_rng()
        self._drop_rng = np.random.default_rng()
        self._noise: list[np.ndarray] = []
        self._lost: list[bool] = []
        self._first_frame = 0
        self._last_frame = 0
        self._seen = np.zeros(3)
        self._logged = np.zeros(3)

    def __getattr__(self, name: str):
        # Descriptive attributes of the wrapped plant (model_path, vehicle, ...) stay visible.
        # `simulate` and `play` do not: the RK45 path and a played schedule would bypass
        # the camera.
        if name in ("simulate", "play", "plays_trials", "plant") or name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.plant, name)

    def world(self) -> World:
        return self.plant.world()

    def reset(self, pose0: np.ndarray, trial: int, motion: StartMotion | None = None) -> StepResult:
        res = self.plant.reset(pose0, trial, motion)
        self._true = [np.asarray(res.pose, float).copy()]
        self._rng = np.random.default_rng([self.seed, int(trial), STREAM])
        self._drop_rng = np.random.default_rng([self.seed, int(trial), DROP_STREAM])
        self._noise = []
        self._lost = []
        self._read = []
        if self.frames is not None:
            self.frames.reset(self.plant, self._true[0])
        self._first_frame = self._frame_at(0)
        # the rig's pose before its first frame: where it placed the car
        self._seen = self._true[0].copy()
        self._logged = self._true[0].copy()
        self._last_frame = self._first_frame - 1
        return self._measured(res)

    def step(self, u: np.ndarray) -> StepResult:
        res = self.plant.step(u)
        self._true.append(np.asarray(res.pose, float).copy())
        if self.frames is not None:
            self.frames.record(self.plant, self._true[-1])
        return self._measured(res)

    def _frame_at(self, j: int) -> int:
        """Index m of the newest frame arrived at t_j = j dt."""
        p = self.measurement
        return math.floor((j * self.control_period - p.latency) / p.period + 1e-9)

    def _true_at(self, t: float) -> np.ndarray:
        """True pose at time t <= t_j, linear between control samples; pose0 before 0."""
        return linear_at(self._true, self.control_period, t)

    def _frame_noise(self, m: int) -> np.ndarray:
        """n_m, drawn in frame order from the trial's first frame on."""
        k = m - self._first_frame
        while len(self._noise) <= k:
            self._noise.append(self._rng.standard_normal(3) * self._std)
        return self._noise[k]

    def _frame_lost(self, m: int) -> bool:
        """Whether frame m is lost, drawn in frame order from the trial's first frame on."""
        rate = self.measurement.drop_rate
        if rate == 0.0:
            return False
        k = m - self._first_frame
        while len(self._lost) <= k:
            self._lost.append(bool(self._drop_rng.random() < rate))
        return self._lost[k]

    def _source_reading(self, m: int) -> np.ndarray | None:
        """The frame source's reading of frame m, read in frame order from the first on."""
        k = m - self._first_frame
        while len(self._read) <= k:
            i = self._first_frame + len(self._read)
            self._read.append(self.frames.read(i * self.measurement.period))
        return self._read[k]

    def _reading(self, m: int) -> np.ndarray | None:
        """Frame m as the tracker reports it (theta wrapped when the tracker wraps); None
        where the frame source found no car in it."""
        if self.frames is None:
            pose = self._true_at(m * self.measurement.period) + self._frame_noise(m)
        else:
            seen = self._source_reading(m)
            if seen is None:
                return None
            pose = np.asarray(seen, float) + self._frame_noise(m)
        if self._wrap:
            pose = np.array([pose[0], pose[1], wrap_angle(float(pose[2]))])
        return pose

    def _measured(self, res: StepResult) -> StepResult:
        j = len(self._true) - 1
        m = self._frame_at(j)
        for i in range(self._last_frame + 1, m + 1):  # the frames arrived since the last step
            r = None if self._frame_lost(i) else self._reading(i)
            if r is None:
                continue
            theta = unwrap_near(float(r[2]), float(self._seen[2])) if self._wrap else r[2]
            self._seen = np.array([r[0], r[1], theta])
        self._last_frame = max(self._last_frame, m)
        # the tracker's log at t_j: the frame captured in (t_j - dt, t_j]
        p, dt = self.measurement.period, self.control_period
        t = j * dt
        c = math.floor(t / p + 1e-9)
        frame = c >= 0 and t - c * p < dt - 1e-9 and not self._frame_lost(c)
        r = self._reading(c) if frame else None
        frame = r is not None
        if frame:
            self._logged = np.array(r, float)
        extras = {
            **res.extras,
            "true_pose": self._true[j].copy(),
            "seen_pose": self._seen.copy(),
            "camera_pose": self._logged.copy(),
            "camera_frame": 1.0 if frame else 0.0,
        }
        return StepResult(
            pose=self._seen.copy(),
            applied=res.applied,
            saturated=res.saturated,
            extras=extras,
            failed=res.failed,
        )


def camera_log_pose(
    camera_pose: np.ndarray, camera_frame: np.ndarray, pose0: np.ndarray
) -> np.ndarray:
    """The tracker's log (S, 3) on the trial grid as the rig uses it, the rows with
    camera_frame (S,) = 1 (NaN where a failed trial ended counts as none): theta unwrapped
    frame by frame from the start pose pose0 (3,) on, the rows without a frame linearly
    interpolated between the frames around them, held before the first and after the last
    (pose0 throughout if no frame came)."""
    log = np.asarray(camera_pose, float)
    have = np.flatnonzero((np.asarray(camera_frame) == 1.0) & np.all(np.isfinite(log), axis=1))
    if have.size == 0:
        return np.tile(np.asarray(pose0, float), (len(log), 1))
    got = log[have].copy()
    last = float(pose0[2])
    for i in range(len(got)):  # the tracker's theta, unwrapped against the previous frame
        last = got[i, 2] = unwrap_near(float(got[i, 2]), last)
    if have.size == len(log):
        return got
    idx = np.arange(len(log))
    return np.column_stack([np.interp(idx, have, got[:, c]) for c in range(3)])


def logged_trial(trial: TrialData, reference: np.ndarray) -> TrialData:
    """A trial through the camera as the lab has it after the trial (module docstring):
    state = the camera log on the grid, error against the reference from it; the pose the
    controller saw stays in extras["seen_pose"]. A trial without a camera log as it is.
    Past a failure the state stays NaN, as the plant left it."""
    log, frames = trial.extras.get("camera_pose"), trial.extras.get("camera_frame")
    if log is None or frames is None:
        return trial
    state = camera_log_pose(log, frames, reference[0])
    if trial.failed:
        state[~np.all(np.isfinite(trial.state), axis=1)] = np.nan
    return dataclasses.replace(trial, state=state, error=tracking_error(reference, state))
