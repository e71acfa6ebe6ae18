"""What a scenario may set on the differential-drive robot: the subset of the car's
PlantParams (sim/robots/params.py) that applies to it. No mujoco import here (the CLI reads
scenarios without loading MuJoCo)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ilc.errors import JetracerError
from ilc.fields import Bound, check_ranges, param

# the robot ships inside the package (package data), found through importlib.resources
DEFAULT_MODEL_PATH = Path(str(resources.files("sim.robots.diffdrive") / "diffdrive.xml"))
_MU = Bound(1e-3, 10.0, "sliding friction: ice is about 0.05, rubber on grip tape about 1.5")


@dataclass(frozen=True)
class DiffDriveParams:
    """The differential-drive robot's plant: loop period, floor and start. Its geometry
    (track, wheel radius) and wheel-speed limit are the model file's (diffdrive.xml)."""

    kind: str = param("diffdrive", "", "diffdrive", choices=("diffdrive",))
    control_period: float = param(
        0.06,
        "s",
        "sample and hold period (0.06: the robot's loop, as the car's; a multiple of the "
        "model's 2 ms timestep)",
        gt=0.0,
        bound=Bound(1e-4, 1.0, "s: the robot's loop is 60 ms"),
    )
    friction: float = param(1.0, "", "floor sliding friction mu under the tyres", gt=0.0, bound=_MU)
    friction_per_trial: tuple[float, ...] | None = param(
        None, "", "mu of trial k = entry k (the last repeats)", bound=_MU
    )
    model: str | None = param(None, "", "MJCF file (default sim/robots/diffdrive/diffdrive.xml)")
    start: str = param(
        "rest",
        "",
        "rest (every trial starts standing, as the real robot) | rolling (on the "
        "reference's start pose with its speed, yaw rate and wheel spins; simulator only)",
        choices=("rest", "rolling"),
    )

    def __post_init__(self) -> None:
        check_ranges(self, "plant")
        fpt = self.friction_per_trial
        if fpt is not None:
            if isinstance(fpt, str) or not isinstance(fpt, Sequence) or not fpt:
                raise JetracerError("plant.friction_per_trial must be a non-empty list of numbers")
            for i, mu in enumerate(fpt):
                if isinstance(mu, bool) or not isinstance(mu, int | float) or not mu > 0:
                    raise JetracerError(f"plant.friction_per_trial[{i}] must be > 0, got {mu!r}")
                if not math.isfinite(mu):
                    raise JetracerError(f"plant.friction_per_trial[{i}] must be finite, got {mu!r}")
            object.__setattr__(self, "friction_per_trial", tuple(float(mu) for mu in fpt))

    @property
    def model_path(self) -> Path:
        """The MJCF file (`model`, or the packaged diffdrive.xml)."""
        return DEFAULT_MODEL_PATH if self.model is None else Path(self.model)

    def friction_for_trial(self, trial: int) -> float:
        """Floor mu of trial `trial` (1-based): friction_per_trial[trial-1], the last repeats."""
        if self.friction_per_trial is None:
            return float(self.friction)
        return self.friction_per_trial[min(trial, len(self.friction_per_trial)) - 1]
