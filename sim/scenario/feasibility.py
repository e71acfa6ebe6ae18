"""Reference feasibility: can this car drive this path at this speed?

Checked before every experiment: peak curvature against the tightest turn the steering
allows (radius L / tan(delta_max), so the bicycle angle needed is arctan(kappa L)), peak
speed against the speed limit, peak lateral acceleration v^2 kappa against mu g and, over
a run-up from rest (reference.run_up), the whole acceleration sqrt(a_t^2 + a_lat^2)
against mu g (the friction circle: the launch must not spin the driven wheels).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sim.robots.vehicle import G, VehicleParams
from sim.scenario.references import ReferenceSamples


@dataclass(frozen=True)
class Check:
    """One limit: the worst value on the path, the limit, where it happens."""

    name: str
    value: float
    limit: float
    unit: str
    ok: bool
    t: float  # s, time of the worst point
    x: float  # m
    y: float  # m
    fraction_over: float  # fraction of samples beyond the limit


@dataclass(frozen=True)
class Feasibility:
    """The three checks and whether the plant in use enforces each limit."""

    steering: Check
    speed: Check
    lateral_accel: Check
    enforced: tuple[str, ...]  # names of checks whose limit the plant applies
    run_up_accel: Check | None = None  # only with a run-up
    patch_lateral_accel: Check | None = None  # only with friction patches the path crosses

    @property
    def feasible(self) -> bool:
        """True when no limit the plant enforces is exceeded."""
        return all(c.ok for c in self.checks if c.name in self.enforced)

    @property
    def checks(self) -> tuple[Check, ...]:
        extra = tuple(c for c in (self.run_up_accel, self.patch_lateral_accel) if c is not None)
        return (self.steering, self.speed, self.lateral_accel, *extra)

    def problems(self, only_enforced: bool = False) -> list[str]:
        """Plain sentences for every exceeded limit."""
        out = []
        for c in self.checks:
            if c.ok or (only_enforced and c.name not in self.enforced):
                continue
            out.append(
                f"{c.name} {c.value:.3g} {c.unit} exceeds the limit {c.limit:.3g} {c.unit} "
                f"at t = {c.t:.2f} s (x = {c.x:.2f} m, y = {c.y:.2f} m; "
                f"{100 * c.fraction_over:.1f}% of the trial)"
            )
        return out

    def to_dict(self) -> dict:
        return {
            "feasible": self.feasible,
            "enforced": list(self.enforced),
            "checks": {c.name: asdict(c) for c in self.checks},
            "problems": self.problems(),
        }


def _check(name, values, limit, unit, ref: ReferenceSamples) -> Check:
    j = int(np.argmax(values))
    return Check(
        name=name,
        value=float(values[j]),
        limit=float(limit),
        unit=unit,
        ok=bool(values[j] <= limit * (1 + 1e-9)),
        t=float(ref.time[j]),
        x=float(ref.state[j, 0]),
        y=float(ref.state[j, 1]),
        fraction_over=float(np.mean(values > limit * (1 + 1e-9))),
    )


def check_reference(
    ref: ReferenceSamples,
    vehicle: VehicleParams,
    friction: float,
    enforced: tuple[str, ...],
    run_up: float = 0.0,
    patches: tuple = (),
) -> Feasibility:
    """Check `ref` against the vehicle's steering and speed limits and friction `friction`.

    `enforced` names the limits the plant in use applies ("steering", "speed",
    "lateral_accel", "run_up_accel"); the others are reported as what the real car would
    face. run_up (s): the samples before it are a run-up, checked on the friction circle.
    patches: floor rectangles with their own friction (x_min, x_max, y_min, y_max, friction);
    where the path crosses one, its lateral acceleration is checked against that mu g
    ("patch_lateral_accel", reported as the fraction of grip used, limit 1).
    """
    run_check = None
    if run_up > 0:
        lead = ref.time < run_up
        total = np.hypot(ref.tangential_accel, ref.lateral_accel)
        run_check = _check("run_up_accel", np.where(lead, total, 0.0), friction * G, "m/s^2", ref)
    patch_check = None
    if patches:
        use = np.zeros(len(ref.time))
        x, y = ref.state[:, 0], ref.state[:, 1]
        for p in patches:
            inside = (p.x_min <= x) & (x <= p.x_max) & (p.y_min <= y) & (y <= p.y_max)
            use = np.where(
                inside, np.maximum(use, np.abs(ref.lateral_accel) / (p.friction * G)), use
            )
        if np.any(use > 0):
            patch_check = _check("patch_lateral_accel", use, 1.0, "of mu g", ref)
    steer = np.rad2deg(np.arctan(np.abs(ref.curvature) * vehicle.wheelbase))
    return Feasibility(
        steering=_check("steering", steer, np.rad2deg(vehicle.delta_max), "deg", ref),
        speed=_check("speed", ref.speed, vehicle.v_max, "m/s", ref),
        lateral_accel=_check(
            "lateral_accel", np.abs(ref.lateral_accel), friction * G, "m/s^2", ref
        ),
        enforced=tuple(enforced),
        run_up_accel=run_check,
        patch_lateral_accel=patch_check,
    )
