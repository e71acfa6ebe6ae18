"""The kinematic plant: the paper's own simulation (eq. 23), as a unicycle or with the
JetRacer's limits.

Parameters: sim.robots.params.PlantParams (kind "kinematic"). Two integrators:
- "rk45": scipy solve_ivp RK45 with the control law evaluated inside the right-hand side
  (current-trial feedback, as the paper's ode45 run). Tolerances PlantParams.rtol, atol, max_step.
- "fixed": the input held over each control period (the robot's loop); integrated exactly
  (constant v, omega trace a circular arc), so no integration error at all.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.integrate import solve_ivp

from ilc.errors import JetracerError
from ilc.update import TrialController
from sim.robots import robot
from sim.robots.params import PlantParams
from sim.robots.plant import StartMotion, StepResult, World
from sim.robots.vehicle import VehicleParams, apply_limits, steering_from_omega

if TYPE_CHECKING:
    from sim.scenario.config import Scenario


def arc_step(pose: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """Exact solution of eq. (23) over dt for constant (v, omega)."""
    x, y, th = pose
    th1 = th + omega * dt
    if abs(omega * dt) > 1e-9:
        r = v / omega
        return np.array(
            [x + r * (np.sin(th1) - np.sin(th)), y - r * (np.cos(th1) - np.cos(th)), th1]
        )
    # Straight-line limit, second-order in omega*dt.
    thm = th + 0.5 * omega * dt
    return np.array([x + v * dt * np.cos(thm), y + v * dt * np.sin(thm), th1])


def arc_steps(pose: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """arc_step for many poses (n, 3) and inputs (n,) at once: the same floating-point
    operations element for element (both branches evaluated, the one arc_step takes
    kept), so the same bits, without a Python loop."""
    x, y, th = pose[:, 0], pose[:, 1], pose[:, 2]
    th1 = th + omega * dt
    arc = np.abs(omega * dt) > 1e-9
    # the arc branch's overflow (v / omega with omega ~ 0) is discarded by np.where below
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r = v / omega
        xa = x + r * (np.sin(th1) - np.sin(th))
        ya = y - r * (np.cos(th1) - np.cos(th))
    thm = th + 0.5 * omega * dt
    xs = x + v * dt * np.cos(thm)
    ys = y + v * dt * np.sin(thm)
    return np.column_stack([np.where(arc, xa, xs), np.where(arc, ya, ys), th1])


ROBOT = robot("kinematic")  # its entry in the registry (sim/robots)


def make(scenario: Scenario, params: PlantParams) -> KinematicPlant:
    """The registry's factory (sim.robots.Robot.factory): the plant of a scenario."""
    return KinematicPlant(scenario.vehicle, params)


class KinematicPlant:
    """Eq. (23) with u = [v, omega]; optional vehicle limits (steering, speed)."""

    name = ROBOT.kind
    channels = ROBOT.channels  # sim/robots/channels.py

    def __init__(self, vehicle: VehicleParams | None = None, params: PlantParams | None = None):
        self.vehicle = vehicle or VehicleParams()
        self.params = params or PlantParams()
        if robot(self.params.kind) is not ROBOT:
            raise JetracerError(
                f"KinematicPlant takes plant.kind = '{self.name}' parameters, "
                f"got '{self.params.kind}'"
            )
        self.control_period = self.params.control_period
        # sim.robots.plant.TrialIntegrator: RK45 integrates the trial with the law inside the solver
        self.integrates_trial = self.params.integrator == "rk45"
        self._pose = np.zeros(3)

    def _limit(self, u: np.ndarray) -> tuple[float, float, bool]:
        v, w = float(u[0]), float(u[1])
        if not self.params.limits:
            return v, w, False
        return apply_limits(v, w, self.vehicle)

    def _result(self, applied: tuple[float, float], saturated: bool) -> StepResult:
        v, w = applied
        failed = None if np.all(np.isfinite(self._pose)) else "non-finite state"
        return StepResult(
            pose=self._pose.copy(),
            applied=np.array([v, w]),
            saturated=saturated,
            extras={"delta": np.float64(steering_from_omega(v, w, self.vehicle.wheelbase))},
            failed=failed,
        )

    def world(self) -> World:
        return World(self.name, self.vehicle.wheelbase, self.vehicle.track)

    def reset(self, pose0: np.ndarray, trial: int, motion: StartMotion | None = None) -> StepResult:
        del motion  # the pose is the whole state: rolling and rest start alike
        pose0 = np.asarray(pose0, float)
        if pose0.shape != (3,) or not np.all(np.isfinite(pose0)):
            raise JetracerError(f"start pose must be 3 finite numbers [x, y, theta], got {pose0}")
        if int(trial) != trial or trial < 1:
            raise ValueError(f"trial must be an integer >= 1, got {trial}")
        self._pose = pose0.copy()
        return self._result((0.0, 0.0), False)

    def step(self, u: np.ndarray) -> StepResult:
        if np.shape(u) != (2,):
            raise ValueError(f"input u must have shape (2,) [v, omega], got {np.shape(u)}")
        v, w, sat = self._limit(u)
        self._pose = arc_step(self._pose, v, w, self.control_period)
        return self._result((v, w), sat)

    def simulate(
        self, controller: TrialController, time: np.ndarray, pose0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Integrate one trial with RK45, evaluating controller(t, x) inside the RHS.

        Returns (state (S, 3), commanded input (S, 2), applied input (S, 2), saturated (S,))
        at the grid `time`.
        """

        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            v, w, _ = self._limit(controller(t, x))
            return np.array([v * np.cos(x[2]), v * np.sin(x[2]), w])

        sol = solve_ivp(
            rhs,
            (float(time[0]), float(time[-1])),
            np.asarray(pose0, float),
            method="RK45",
            t_eval=time,
            rtol=self.params.rtol,
            atol=self.params.atol,
            max_step=self.params.max_step,
        )
        if not sol.success or sol.y.shape[1] != len(time):
            state = np.full((len(time), 3), np.nan)
            state[: sol.y.shape[1]] = sol.y.T
        else:
            state = sol.y.T
        cmd = np.array([controller(float(t), x) for t, x in zip(time, state, strict=True)])
        lim = [self._limit(u) for u in cmd]
        applied = np.array([[v, w] for v, w, _ in lim])
        saturated = np.array([s for *_, s in lim])
        return state, cmd, applied, saturated
