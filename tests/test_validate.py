"""The MuJoCo JetRacer against the kinematic bicycle (sim/validation/validate.py, issue #4
targets)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import mujoco_plant

from sim.robots.jetracer.plant import MujocoPlant
from sim.robots.params import PlantParams
from sim.robots.vehicle import VehicleParams
from sim.validation import validate
from sim.validation.validate import (
    ValidationGrid,
    check_targets,
    fit_circle,
    run_circle,
    run_speed_step,
)

VEH = VehicleParams()
GRID = ValidationGrid()


@pytest.fixture(scope="module")
def dry() -> MujocoPlant:
    return mujoco_plant(VEH, friction=1.0)


@pytest.fixture(scope="module")
def icy() -> MujocoPlant:
    return mujoco_plant(VEH, friction=0.3)


def test_fit_circle_is_exact_on_an_arc():
    # Kasa's algebraic fit solves a linear system that points on a circle satisfy exactly.
    phi = np.linspace(0.3, 1.8, 40)
    xy = np.c_[1.5 + 0.7 * np.cos(phi), -2.0 + 0.7 * np.sin(phi)]
    cx, cy, r = fit_circle(xy)
    assert (cx, cy, r) == pytest.approx((1.5, -2.0, 0.7), abs=1e-9)


RESULTS_DOC = (Path(__file__).resolve().parent.parent / "docs" / "results.md").read_text()


def _doc_number(pattern: str) -> list[str]:
    """The numbers docs/results.md's validate-model section prints at `pattern`."""
    found = re.search(pattern, RESULTS_DOC)
    assert found, pattern
    return list(found.groups())


# (v, delta): radius / (L / tan(delta)) - 1 measured on mu = 1 with ValidationGrid's settle
# and fit times. Pinned to 1e-5 absolute (0.001 percentage points, 3 % of the smallest):
# the run is deterministic on one build, the circle is fitted to hundreds of samples, and
# what moves these digits is a change of the contact model or the solver (the creep of
# docs/theory.md §9), which the pin is there to report.
LOW_SPEED_RADIUS_ERROR = {
    (0.2, 0.1): 3.7294e-4,
    (0.2, 0.25): 6.6756e-4,
    (0.2, 0.4): 1.25512e-3,
    (0.3, 0.1): 3.9295e-4,
    (0.3, 0.25): 8.3611e-4,
    (0.3, 0.4): 1.71564e-3,
}


@pytest.mark.parametrize("v, delta", list(LOW_SPEED_RADIUS_ERROR))
def test_low_speed_radius_is_kinematic(dry, v, delta):
    # The paper's no-slip regime (Sec. 3, eq. 24): at v <= 0.3 m/s on mu = 1 the rear axle
    # turns on R = L / tan(delta); issue #4's target is 3 percent, measured at most 0.17 %.
    c = run_circle(dry, v, delta, GRID)
    assert c.failed is None
    assert c.radius_kinematic == VEH.wheelbase / math.tan(delta)
    assert c.radius_error == pytest.approx(LOW_SPEED_RADIUS_ERROR[(v, delta)], abs=1e-5)
    assert c.fit_rms < 1e-3 * c.radius  # a circle, not a spiral (measured below 1e-9)
    # docs/theory.md §9: the soft contacts creep sideways at a_c solref[0] / 2, so the CoG
    # moves at an extra angle -a_c solref[0] / (2 v) = -r solref[0] / 2 (r: the measured
    # yaw rate) from the kinematic sideslip atan(l_r tan(delta) / L). Measured 3.2 to 4.1 %
    # below that hand value over these six circles (-0.073 to -0.440 deg): 5 %.
    solref = {float(dry.model.geom_solref[g, 0]) for g in range(dry.model.ngeom)}
    (tc,) = solref  # one time constant on every contact (MuJoCo's default 0.02 s)
    creep_deg = -math.degrees(c.yaw_rate * tc / 2.0)
    assert c.sideslip_deg - c.sideslip_kinematic_deg == pytest.approx(creep_deg, rel=0.05)
    if (v, delta) == (0.3, 0.4):
        # the largest of the grid's low-speed circles is the one docs/results.md prints
        (doc,) = _doc_number(r"turning radius within\s+\+([0-9.]+) % of L / tan\(delta\)")
        assert f"{100 * c.radius_error:.2f}" == doc


def test_friction_limit_understeers(icy):
    # Issue #4: v = 2 m/s, mu = 0.3, delta = 0.3 rad demands a_c = v^2 tan(delta) / L
    # = 8.25 m/s^2, 2.803 times mu g (by hand): the front tyres saturate and the car
    # understeers. The friction cone bounds the circle's centripetal acceleration by mu g;
    # measured 0.734 mu g at 1.918 m/s on a 1.703 m circle (3.51 times L / tan(delta)),
    # yaw rate 0.2731 of v tan(delta) / L. Pinned to the digits docs/results.md prints
    # (yaw rate 3, radius 3, the kinematic radius 3): the run is deterministic, and a
    # change of the friction model moves the saturated circle by far more.
    c = run_circle(icy, 2.0, 0.3, GRID)
    assert c.failed is None
    assert c.grip_use == pytest.approx(2.0**2 * math.tan(0.3) / (VEH.wheelbase * 0.3 * 9.81))
    assert c.grip_use == pytest.approx(2.803, abs=5e-4)
    assert c.speed**2 / c.radius <= 0.3 * 9.81
    assert c.speed**2 / c.radius / (0.3 * 9.81) == pytest.approx(0.734, abs=1e-3)
    assert c.yaw_rate_ratio == pytest.approx(0.2731, abs=1e-4)
    assert c.radius / c.radius_kinematic == pytest.approx(3.512, abs=1e-3)
    ratio, radius, kinematic = _doc_number(
        r"yaw rate ([0-9.]+) of\s+kinematic, radius ([0-9.]+) m against ([0-9.]+) m"
    )
    assert (f"{c.yaw_rate_ratio:.3f}", f"{c.radius:.2f}", f"{c.radius_kinematic:.3f}") == (
        ratio,
        radius,
        kinematic,
    )


def test_same_speed_below_the_limit_is_kinematic(dry):
    # Control for the case above: the same v = 2 m/s with delta = 0.1 on mu = 1 uses a
    # quarter of the grip and stays within the 3 percent no-slip band, so the understeer
    # comes from friction, not from speed.
    c = run_circle(dry, 2.0, 0.1, GRID)
    assert c.grip_use < 0.3
    assert abs(c.radius_error) <= 0.03


def test_speed_step():
    # Model: rear DC motors with speed time constant m r^2 / (2 kv) = 0.22 s, so a 10-90
    # percent rise of 2.2 tau = 0.48 s for a first-order lag (0.35..0.7 s leaves room for
    # the wheel inertia and the motors' torque limit); the steady speed droops by the
    # rolling drag only (within 2 percent of the command), with no overshoot beyond 1 percent.
    s = run_speed_step(VEH, PlantParams(kind="mujoco"), GRID)
    assert 0.35 < s.rise_time < 0.7
    assert s.steady_speed == pytest.approx(GRID.step_speed, rel=2e-2)
    assert s.overshoot < 0.01


def test_targets_are_checked(dry, icy):
    circles = (
        run_circle(dry, 0.3, 0.4, GRID),
        run_circle(icy, 2.0, 0.3, GRID),
    )
    targets = check_targets(circles)
    assert [t.passed for t in targets] == [True, True]
    # and a target can fail: a circle with the friction-limit inputs on dry floor grips
    gripping = dataclasses.replace(run_circle(dry, 2.0, 0.3, GRID), mu=0.3)
    fake = (circles[0], gripping)
    assert [t.passed for t in check_targets(fake)] == [True, False]


def test_validate_model_command_json(monkeypatch, capsys, tmp_path):
    # The CLI's JSON: one object with "circles" (the keys) and "speed_step";
    # run on a two-circle grid to keep the test short, with the figure written.
    from scenarios import cmd_validate

    small = ValidationGrid(speeds=(0.3, 2.0), deltas=(0.3,), frictions=(0.3,), step_time=1.5)
    monkeypatch.setattr(validate, "ValidationGrid", lambda: small)
    parser = argparse.ArgumentParser()
    cmd_validate.register(parser.add_subparsers())
    args = parser.parse_args(["validate-model", "--json", "--out", str(tmp_path)])
    rc = args.func(args)
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert len(doc["circles"]) == 2
    keys = {"v", "delta", "mu", "radius", "radius_kinematic", "yaw_rate_ratio", "sideslip_deg"}
    assert keys <= set(doc["circles"][0])
    assert {"rise_time", "steady_speed", "v_cmd"} <= set(doc["speed_step"])
    fast = next(c for c in doc["circles"] if c["v"] == 2.0)
    assert fast["yaw_rate_ratio"] < 0.8
    assert math.isclose(fast["radius_kinematic"], 0.15 / math.tan(0.3))
    assert (tmp_path / "validate_model.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "validate_model.json").read_text()) == doc
