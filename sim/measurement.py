"""The pose as the robot measures it: an overhead camera and an ArUco marker (Sec. 6).

`MeasuredPlant` wraps any Plant and replaces the pose it reports by a camera measurement:

- frames are captured at c_m = m P (m integer, P = `period`); frame m shows the true pose
  at c_m, linearly interpolated between the control samples around it (theta on the
  unwrapped heading the wrapped plant reports); before t = 0 the car stands at pose0;
- frame m arrives at c_m + tau (tau = `latency`); at control time t_j = j dt the controller
  sees the newest frame that has arrived, m_j = floor((t_j - tau) / P) (1e-9 slack for the
  float grid), held until the next one arrives (zero-order hold of frames), so the age of
  what it sees is t_j - c_{m_j}, in [tau, tau + P);
- frame m carries noise n_m ~ N(0, diag(s_xy^2, s_xy^2, s_theta^2)), drawn in frame order
  from numpy's PCG64 seeded by SeedSequence((seed, trial, STREAM)): the same run gives the
  same noise, every trial gets its own.

StepResult.pose is the measured pose, what the learner stores and the error e_k is made of
(what the robot's learner sees); extras keep the wrapped plant's channels and add
"true_pose" (3,), the pose the plant actually reached at t_j.
"""

from __future__ import annotations

import math

import numpy as np

from ilc.errors import JetracerError
from sim.params import MeasurementParams
from sim.plant import Plant, StartMotion, StepResult, World

STREAM = 0x6D656173  # "meas": keeps these draws apart from other users of the run seed


class MeasuredPlant:
    """Any Plant seen through the camera of MeasurementParams (module docstring)."""

    def __init__(
        self, plant: Plant, params: MeasurementParams | None = None, seed: int = 0
    ) -> None:
        if isinstance(seed, bool) or not (isinstance(seed, int) and seed >= 0):
            raise JetracerError(f"seed must be an integer >= 0 for the camera noise, got {seed}")
        self.plant = plant
        self.measurement = params or MeasurementParams()
        self.seed = seed
        self.name = f"{plant.name}+camera"
        self.control_period = plant.control_period
        self.channels = (*plant.channels, "true_pose")
        if self.measurement.period < self.control_period - 1e-9:
            raise JetracerError(
                f"measurement.period {self.measurement.period} s is shorter than the control "
                f"period {self.control_period} s: frames in between would never be seen"
            )
        self._std = np.array(
            [self.measurement.noise_xy, self.measurement.noise_xy, self.measurement.noise_theta]
        )
        self._true: list[np.ndarray] = []
        self._rng = np.random.default_rng()
        self._noise: list[np.ndarray] = []
        self._first_frame = 0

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
        self._noise = []
        self._first_frame = self._frame_at(0)
        return self._measured(res)

    def step(self, u: np.ndarray) -> StepResult:
        res = self.plant.step(u)
        self._true.append(np.asarray(res.pose, float).copy())
        return self._measured(res)

    def _frame_at(self, j: int) -> int:
        """Index m of the newest frame arrived at t_j = j dt."""
        p = self.measurement
        return math.floor((j * self.control_period - p.latency) / p.period + 1e-9)

    def _true_at(self, t: float) -> np.ndarray:
        """True pose at time t <= t_j, linear between control samples; pose0 before 0."""
        if t <= 0.0:
            return self._true[0]
        f = t / self.control_period
        i = math.floor(f + 1e-9)
        frac = f - i
        if abs(frac) < 1e-9 or i + 1 >= len(self._true):
            return self._true[min(i, len(self._true) - 1)]
        return self._true[i] * (1.0 - frac) + self._true[i + 1] * frac

    def _frame_noise(self, m: int) -> np.ndarray:
        """n_m, drawn in frame order from the trial's first frame on."""
        k = m - self._first_frame
        while len(self._noise) <= k:
            self._noise.append(self._rng.standard_normal(3) * self._std)
        return self._noise[k]

    def _measured(self, res: StepResult) -> StepResult:
        j = len(self._true) - 1
        m = self._frame_at(j)
        pose = self._true_at(m * self.measurement.period) + self._frame_noise(m)
        extras = {**res.extras, "true_pose": self._true[j].copy()}
        return StepResult(
            pose=np.array(pose, float),
            applied=res.applied,
            saturated=res.saturated,
            extras=extras,
            failed=res.failed,
        )
