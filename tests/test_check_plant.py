"""check_plant (sim/validation/check.py) over every plant and plant option, built from scenarios as
a
user writes them (sim.run.build): the Plant protocol's promises hold for each, and the check
itself catches a plant that breaks one."""

import dataclasses

import numpy as np
import pytest

from sim.robots.kinematic import KinematicPlant
from sim.robots.params import PlantParams
from sim.robots.plant import PlayedTrial, StepResult
from sim.run import build
from sim.scenario import config
from sim.validation.check import PlantCheckError, check_plant

_CAMERA = {"enabled": True, "latency": 0.06, "noise_xy": 0.002, "noise_theta": 0.01}
_PATCH = {"x_min": 0.4, "x_max": 2.0, "y_min": -1.0, "y_max": 1.0, "friction": 0.3}

PLANTS = {
    "kinematic_fixed": {"plant": {"integrator": "fixed"}},
    "kinematic_fixed_limits": {"plant": {"integrator": "fixed", "limits": True}},
    "kinematic_rk45": {"plant": {"integrator": "rk45"}},
    "mujoco_native": {"plant": {"kind": "mujoco"}},
    "mujoco_patch_per_trial_mu": {
        "plant": {"kind": "mujoco", "patches": [_PATCH], "friction_per_trial": [1.0, 0.6]}
    },
    "mujoco_dugoff": {"plant": {"kind": "mujoco"}, "tyre": {"model": "dugoff"}},
    "mujoco_payload": {
        "plant": {"kind": "mujoco"},
        "payload": {"mass": 0.5, "size_x": 0.1, "size_y": 0.08, "size_z": 0.05},
    },
    "camera_kinematic": {"plant": {"integrator": "fixed"}, "measurement": _CAMERA},
    "camera_mujoco": {"plant": {"kind": "mujoco"}, "measurement": _CAMERA},
    "diffdrive": {"plant": {"kind": "diffdrive"}},
    "diffdrive_per_trial_mu": {"plant": {"kind": "diffdrive", "friction_per_trial": [1.0, 0.3]}},
    "camera_diffdrive": {"plant": {"kind": "diffdrive"}, "measurement": _CAMERA},
}


@pytest.mark.parametrize("name", PLANTS)
def test_every_plant_keeps_the_protocol(name):
    plant = build.plant(config.parse({**PLANTS[name], "reference": {"kind": "u_shape"}}))
    check_plant(plant)


class _Wrapped:
    """A kinematic plant with one thing broken (the `fault`), to see the check catch it."""

    def __init__(self, fault: str) -> None:
        self.inner = KinematicPlant(params=PlantParams(integrator="fixed"))
        self.fault = fault
        self.name, self.control_period = "kinematic", self.inner.control_period
        self.channels = ("delta",) if fault != "unregistered" else ("delta", "wobble")
        self._rng = np.random.default_rng(0)
        self.plays_trials = fault == "play"

    def play(self, controller, time, pose0, trial, motion=None):
        """The stepped trial stacked, the last heading off by 1e-12 rad: a play that is
        not the stepped trial."""
        rows, given = [self.reset(pose0, trial, motion)], []
        for j, t in enumerate(time.tolist()):
            given.append(np.asarray(controller(t, rows[-1].pose), float))
            if j < len(time) - 1:
                rows.append(self.step(given[-1]))
        pose = np.array([r.pose for r in rows])
        pose[-1, 2] += 1e-12
        return PlayedTrial(
            pose,
            np.array([r.applied for r in rows]),
            np.array([float(r.saturated) for r in rows]),
            {k: np.array([r.extras[k] for r in rows]) for k in self.channels},
            np.array(given),
        )

    def world(self):
        return self.inner.world()

    def reset(self, pose0, trial, motion=None):
        return self._spoil(self.inner.reset(pose0, trial, motion))

    def step(self, u):
        return self._spoil(self.inner.step(u))

    def _spoil(self, res: StepResult) -> StepResult:
        if self.fault == "undeclared":
            return dataclasses.replace(res, extras={**res.extras, "sideslip": 0.0})
        if self.fault == "noisy":  # not replayable
            return dataclasses.replace(res, pose=res.pose + self._rng.normal(size=3) * 1e-12)
        if self.fault == "shape":
            return dataclasses.replace(res, extras={"delta": np.zeros(2)})
        return res


@pytest.mark.parametrize(
    "fault, message",
    [
        ("undeclared", r"not the declared channels \(undeclared \['sideslip'\]"),
        ("noisy", "not replayable"),
        ("shape", "extra 'delta' has shape \\(2,\\), registered \\(\\)"),
        ("unregistered", r"channels \['wobble'\] are not registered"),
        ("play", "play open loop from rest: pose differs from the stepped trial"),
    ],
)
def test_the_check_names_what_a_plant_breaks(fault, message):
    with pytest.raises(PlantCheckError, match=message):
        check_plant(_Wrapped(fault))
