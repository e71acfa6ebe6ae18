"""Slip and mismatch metrics (issue 6 item 2) on cases with known answers."""

import numpy as np

from ilc.trial import TrialData
from ilc.update import FeedforwardController
from sim.robots.kinematic import KinematicPlant
from sim.robots.params import PlantParams
from sim.run.experiment import run_trial
from sim.run.metrics import kinematic_residual, mismatch_metrics


def _circle_trial(plant, v=0.5, omega=0.5, n=101, dt=0.06):
    t = np.arange(n) * dt
    ref = np.zeros((n, 3))
    return run_trial(plant, FeedforwardController(t, np.tile([v, omega], (n, 1))), t, ref)


def test_kinematic_residual_is_zero_on_the_kinematic_plant():
    # The fixed-step plant integrates eq. (23) exactly under a held input, which is what
    # the residual compares against: 0 to rounding.
    trial = _circle_trial(
        KinematicPlant(params=PlantParams(integrator="fixed", control_period=0.06))
    )
    assert np.max(kinematic_residual(trial)) < 1e-12
    m = mismatch_metrics(trial)
    # Lateral acceleration of a circle at v = 0.5 m/s, omega = 0.5 rad/s: v omega = 0.25.
    np.testing.assert_allclose(m["lateral_accel_peak"], 0.25, rtol=1e-3)
    assert "sideslip_rms" not in m  # the kinematic plant reports no sideslip


def test_residual_sees_a_plant_that_turns_less_than_commanded():
    # A trial whose state turns at half the applied omega: the residual per period is
    # ||x_{j+1} - arc(x_j, u_j, dt)|| / dt, ~ the missing yaw rate 0.25 rad/s plus a
    # smaller position part.
    t = np.arange(51) * 0.06
    theta = 0.25 * t
    state = np.column_stack([2 * np.sin(theta), 2 - 2 * np.cos(theta), theta])
    u = np.tile([0.5, 0.5], (51, 1))
    trial = TrialData(t, state, u, np.zeros_like(state), {"applied_input": u})
    res = kinematic_residual(trial)
    assert np.all((res > 0.25) & (res < 0.27))


def test_sideslip_excess_subtracts_the_kinematic_sideslip():
    n = 10
    ex = {"sideslip": np.full(n, 0.12), "sideslip_kinematic": np.full(n, 0.10)}
    trial = TrialData(np.arange(n) * 0.1, np.zeros((n, 3)), np.zeros((n, 2)), np.zeros((n, 3)), ex)
    m = mismatch_metrics(trial)
    np.testing.assert_allclose([m["sideslip_peak"], m["sideslip_excess_peak"]], [0.12, 0.02])


def test_time_derivative_is_numpy_gradient_bit_for_bit():
    """sim.run.metrics.time_derivative keeps numpy.gradient's formulas (second-order central
    differences inside, first order at the ends, its uniform-spacing test) with the grid's
    weights cached: the same bits as numpy.gradient(f, t, axis=0), the reference, on the
    rig's control grid (not exactly uniform in floating point), an exactly uniform one and
    a random one, for channels (n, 3) and (n,), twice each (the second from the cache)."""
    from sim.run.metrics import time_derivative

    rng = np.random.default_rng(6)
    grids = (np.arange(105) * 0.06, np.linspace(0.0, 6.0, 7), np.cumsum(rng.uniform(0.01, 0.1, 50)))
    for t in grids:
        for f in (rng.normal(size=(len(t), 3)), rng.normal(size=len(t))):
            want = np.gradient(f, t, axis=0)
            for _ in range(2):
                np.testing.assert_array_equal(time_derivative(f, t), want)
