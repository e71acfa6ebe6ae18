"""Step responses of the MuJoCo JetRacer fitted by the lag model (ilc/lag.py), the source of
the design's lag box sim.scenario.config.MUJOCO_LAG (docs/design_objective.md, section 3).

Speed: from rest, a constant v command on a straight line, sampled every 10 ms through
MujocoPlant.step; the distance travelled is fitted by s(t) = g v (t' - tau (1 - e^{-t'/tau})),
t' = max(t - d, 0) (first-order lag tau after a delay d, speed gain g). Steering: at a steady
speed, a step of the yaw-rate command to v tan(delta) / L; the heading is fitted by
theta(t) = g w (t - tau_d (1 - e^{-t/tau_d})) (steering lag tau_d, yaw gain g).
Run: python bench/identify_lag.py (about 10 s).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from sim.robots.jetracer.plant import MujocoPlant
from sim.robots.params import PlantParams
from sim.robots.vehicle import VehicleParams

DT = 0.01  # s, finer than the 60 ms loop so that the delay is resolved


def speed_step(v_cmd: float) -> tuple[float, float, float, float]:
    """(tau_v, delay_v, speed gain, rms residual m) of a speed step from rest."""
    plant = MujocoPlant(VehicleParams(), PlantParams(kind="mujoco", control_period=DT))
    plant.reset(np.zeros(3), trial=1)
    poses = [np.zeros(3)] + [plant.step(np.array([v_cmd, 0.0])).pose for _ in range(300)]
    p = np.array(poses)
    t = DT * np.arange(len(p))
    s = np.hypot(p[:, 0], p[:, 1])

    def model(x):
        tau, d, g = x
        tt = np.maximum(t - d, 0.0)
        return g * v_cmd * (tt - tau * (1.0 - np.exp(-tt / tau)))

    r = least_squares(
        lambda x: model(x) - s, [0.2, 0.02, 1.0], bounds=([1e-3, 0, 0.5], [1, 0.2, 1.5])
    )
    return (*r.x, float(np.sqrt(np.mean(r.fun**2))))


def steering_step(v: float, delta: float) -> tuple[float, float, float]:
    """(tau_delta, yaw gain, rms residual rad) of a yaw-rate step at steady speed v."""
    veh = VehicleParams()
    plant = MujocoPlant(veh, PlantParams(kind="mujoco", control_period=DT))
    plant.reset(np.zeros(3), trial=1)
    for _ in range(300):
        plant.step(np.array([v, 0.0]))
    th0 = plant.step(np.array([v, 0.0])).pose[2]
    w = v * np.tan(delta) / veh.wheelbase
    th = np.unwrap([0.0] + [plant.step(np.array([v, w])).pose[2] - th0 for _ in range(150)])
    t = DT * np.arange(len(th))

    def model(x):
        tau, g = x
        return g * w * (t - tau * (1.0 - np.exp(-t / tau)))

    r = least_squares(lambda x: model(x) - th, [0.02, 1.0], bounds=([1e-4, 0.5], [0.5, 1.5]))
    return (*r.x, float(np.sqrt(np.mean(r.fun**2))))


def main() -> None:
    print("| step | tau (s) | delay (s) | gain | rms residual |")
    print("|---|---|---|---|---|")
    for v in (0.22, 0.45, 1.0):
        tau, d, g, res = speed_step(v)
        print(f"| speed {v} m/s from rest | {tau:.4f} | {d:.4f} | {g:.4f} | {res:.2e} m |")
    for v, delta in ((0.22, 0.2), (0.45, 0.2), (0.45, 0.35), (1.0, 0.2)):
        tau, g, res = steering_step(v, delta)
        print(
            f"| yaw rate at {v} m/s, delta {delta} rad | {tau:.4f} | - | {g:.4f} | {res:.2e} rad |"
        )


if __name__ == "__main__":
    main()
