"""Starts of a trial: plant.start = rest | rolling, reference.run_up (docs/learning_at_speed.md)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scenario

from ilc.errors import JetracerError
from sim.robots.vehicle import G, VehicleParams
from sim.scenario import config
from sim.scenario.feasibility import check_reference
from sim.scenario.references import ellipse, time_grid, with_run_up

T = 2 * np.pi  # s, the paper's ellipse period


def test_run_up_leaves_at_rest_and_joins_the_path_tangentially_at_its_speed():
    # The ellipse (Sec. 5.1) starts at s = 0 with speed v0 = (2 pi / T) b = 1 m/s and
    # curvature a / b^2 = 2 1/m (the tip of the major axis); the run-up leaves at rest and
    # meets that point, heading, speed and curvature at t = run_up (RunUpReference).
    h = 1.0
    base, ref = ellipse(), with_run_up(ellipse(), h)
    assert ref.duration == pytest.approx(T + h)
    t = np.r_[0.0, 0.5 * h, h - 1e-9, h, h + 0.3, h + 2.0]
    s = ref.sample(t)
    b = base.sample(np.array([0.0, 0.3, 2.0]))
    assert s.speed[0] == 0.0 and s.tangential_accel[0] == 0.0
    np.testing.assert_allclose(s.speed[2:4], 1.0, atol=1e-8)
    np.testing.assert_allclose(s.curvature[:4], 2.0, atol=1e-9)
    np.testing.assert_allclose(s.state[2], s.state[3], atol=1e-8)  # continuous at the join
    np.testing.assert_allclose(s.state[3:], b.state, atol=1e-12)  # the path, shifted by h
    # half-way the Hermite speed is v0 (3/4 - 2/8) = v0 / 2 (a0 = 0 on the ellipse's tip)
    assert s.speed[1] == pytest.approx(0.5)


def test_run_up_pose_agrees_with_its_own_speed_and_yaw_rate():
    # positions integrate the sampled speed along the sampled heading (trapezoid on a 1 ms
    # grid, error ~1e-7 m), so the run-up's pose, speed and heading are one motion
    ref = with_run_up(ellipse(), 1.0)
    t = np.linspace(0.0, 1.0, 1001)
    s = ref.sample(t)
    vel = s.speed[:, None] * np.column_stack([np.cos(s.state[:, 2]), np.sin(s.state[:, 2])])
    pos = s.state[0, :2] + np.r_[[[0.0, 0.0]], np.cumsum(0.5 * (vel[1:] + vel[:-1]), 0) * 1e-3]
    np.testing.assert_allclose(pos, s.state[:, :2], atol=1e-6)
    th = s.state[0, 2] + np.r_[0.0, np.cumsum(0.5 * (s.omega[1:] + s.omega[:-1])) * 1e-3]
    np.testing.assert_allclose(th, s.state[:, 2], atol=1e-6)


def test_feasibility_checks_the_run_up_on_the_friction_circle():
    # Over the run-up the total acceleration peaks at the join, where a_t = 0 and
    # a_lat = v0^2 kappa0 = 2 m/s^2; a 0.1 s run-up needs a_t up to 1.5 v0 / h = 15 m/s^2
    # > mu g, which the check must flag (hand computation from the Hermite profile).
    vehicle = VehicleParams()
    for h, ok in ((1.0, True), (0.1, False)):
        ref = with_run_up(ellipse(), h)
        s = ref.sample(np.linspace(0.0, ref.duration, 20001))
        f = check_reference(s, vehicle, 1.0, ("run_up_accel",), run_up=h)
        assert f.run_up_accel is not None and f.run_up_accel.ok is ok
        assert f.feasible is ok
        if ok:
            assert f.run_up_accel.value == pytest.approx(2.0, abs=1e-3)
        else:
            assert f.run_up_accel.value == pytest.approx(15.0, rel=1e-3) and 15.0 > G


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("plant.start", "moving", "plant.start"),
        ("reference.run_up", -1.0, "reference.run_up"),
    ],
)
def test_bad_start_keys_are_user_errors(key, value, match):
    with pytest.raises(JetracerError, match=match):
        config.load("ellipse", {key: value})


def test_rolling_start_on_the_replay_protocol_is_refused():
    with pytest.raises(JetracerError, match="rolling"):
        config.load(
            "ellipse",
            {"plant.kind": "mujoco", "plant.start": "rolling", "protocol.kind": "replay"},
        )


def test_rolling_start_sets_the_car_in_motion():
    # A rolling reset on the ellipse's start: every wheel spins at its hub's speed over r
    # (no slip), so the rear wheels at v -+ omega D/2 with v = 1 m/s, omega = 2 rad/s,
    # D = 0.16 m (the hub track): 0.84 / 0.033 and 1.16 / 0.033 rad/s (hand computation).
    from sim.robots.jetracer.plant import MujocoPlant
    from sim.robots.params import PlantParams
    from sim.robots.plant import StartMotion

    plant = MujocoPlant(VehicleParams(), PlantParams(kind="mujoco", control_period=0.06))
    res = plant.reset(np.zeros(3), 1, StartMotion(v=1.0, omega=2.0, delta=np.arctan(0.3)))
    np.testing.assert_allclose(res.pose, 0.0, atol=1e-6)
    r = plant.wheel_radius
    np.testing.assert_allclose(res.extras["wheel_speed"][2:], [0.84 / r, 1.16 / r], rtol=1e-6)
    # one period later the chassis has moved ~ v dt along the arc (the car was rolling)
    step = plant.step(np.array([1.0, 2.0]))
    assert np.hypot(*step.pose[:2]) == pytest.approx(0.06, rel=0.05)


def test_start_dominates_the_replay_of_the_ideal_input():
    # Issue 12's measurement beside the rig: replaying the kinematically ideal (v, delta) of
    # the paper's ellipse (T = 2 pi s) on the MuJoCo car costs 88 cm RMS from rest, 15 cm
    # with a rolling start. Tolerance +-3 cm: the two figures were given to the centimetre.
    rms = {}
    for start in ("rest", "rolling"):
        prep, res = run_scenario(
            "ellipse",
            {
                "plant.kind": "mujoco",
                "ilc.law": "dlrp",  # only trial 1 runs: the initial input's replay
                "plant.start": start,
                "initial_input.from_reference": True,
                "ilc.trials": 1,
            },
        )
        rms[start] = res.metrics[0]["rms_position_error"]
        assert res.metrics[0]["rms_position_error_path"] == rms[start]  # no run-up: the same
    assert rms["rest"] == pytest.approx(0.88, abs=0.03)
    assert rms["rolling"] == pytest.approx(0.15, abs=0.03)


def test_run_up_path_error_excludes_the_run_up():
    # With a run-up the path error is taken over t >= run_up only: recomputed here from the
    # trial's own samples.
    prep, res = run_scenario(
        "ellipse",
        {"plant.kind": "kinematic", "reference.run_up": 1.0, "ilc.trials": 1},
    )
    tr = res.trials[0]
    on = tr.time >= 1.0
    pos = np.linalg.norm(tr.error[on, :2], axis=1)
    assert res.metrics[0]["rms_position_error_path"] == pytest.approx(np.sqrt(np.mean(pos**2)))
    assert len(time_grid(prep.reference.duration, 0.02)) == len(tr.time)
