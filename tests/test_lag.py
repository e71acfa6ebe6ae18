"""The lag model (ilc/lag.py): its limits, its exact discretisation and its linearisations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilc.errors import JetracerError
from ilc.lag import (
    LagModel,
    discrete_model,
    lag_rhs,
    linearize,
    simulate,
    trajectory_from_path,
)
from sim.robots.kinematic import arc_step

DT = 0.06  # s, the robot's control period
L = 0.15  # m


def _commands(n: int = 40) -> np.ndarray:
    t = np.arange(n) * DT
    return np.column_stack([0.8 + 0.4 * np.sin(1.3 * t), 0.25 * np.sin(0.9 * t + 0.3)])


def test_kinematic_lag_model_is_the_exact_arc_of_eq_23():
    # With no lag and g = 1 the car is the bicycle: omega = v tan(delta)/L (eq. 24) held
    # over each period, whose exact solution is the arc of sim.robots.kinematic.arc_step.
    # Tolerance: RK4 with 4 substeps per 60 ms at omega <= 2.1 rad/s errs ~1e-10 m.
    u = _commands()
    xs = simulate(LagModel(), u, DT, np.zeros(5))
    pose = np.zeros(3)
    for j, (v, d) in enumerate(u):
        pose = arc_step(pose, v, v * math.tan(d) / L, DT)
        np.testing.assert_allclose(xs[j + 1, :3], pose, atol=1e-8)


def test_speed_lag_step_response_is_first_order_with_the_delay():
    # A unit speed step at t = 0 through tau = 0.2 s and a delay of 0.09 s (1.5 periods):
    # v(t) = 1 - exp(-(t - d)/tau) for t > d, 0 before (the analytic response).
    p = LagModel(tau_v=0.2, delay_v=0.09, wheelbase=L)
    u = np.column_stack([np.ones(20), np.zeros(20)])
    xs = simulate(p, u, DT, np.zeros(5))
    t = np.arange(21) * DT
    expect = np.where(t > 0.09, 1.0 - np.exp(-(t - 0.09) / 0.2), 0.0)
    np.testing.assert_allclose(xs[:, 3], expect, atol=1e-12)


def test_discrete_model_is_the_jacobian_of_simulate():
    # The lifted model of ilc.lifted built from discrete_model is the Jacobian of simulate's
    # pose at t_1..t_N. Taylor: a forward change of size h leaves a remainder c h^2 (c: the
    # second derivative along du), i.e. c h relative to |dy|, which must shrink 10x when h
    # does (measured: 9.66e-4 at h = 1e-3, 9.66e-5 at 1e-4; ratio 10.00); a central
    # difference cancels it, leaving O(h^2): measured 9.5e-9 relative at h = 1e-4
    # (bound 2e-8). A wrong entry of G leaves a remainder that does not shrink with h.
    p = LagModel(tau_v=0.21, delay_v=0.085, tau_delta=0.02, yaw_gain=0.97, wheelbase=L)
    u = _commands()
    x0 = np.array([0.0, 0.0, 0.3, 0.8, 0.0])
    xs = simulate(p, u, DT, x0)
    model = discrete_model(p, xs[:-1], u, DT)
    G = model.lifted()
    direction = np.random.default_rng(0).standard_normal(u.shape)

    def dy(h):
        return (simulate(p, u + h * direction, DT, x0, v_before=x0[3])[1:, :3] - xs[1:, :3]).ravel()

    def rel_remainder(change, h):
        return np.linalg.norm(G @ (h * direction).ravel() - change) / np.linalg.norm(change)

    forward = [rel_remainder(dy(h), h) for h in (1e-3, 1e-4)]
    assert forward[0] / forward[1] == pytest.approx(10.0, rel=1e-2)
    assert forward[1] < 1.5e-4
    h = 1e-4
    assert rel_remainder((dy(h) - dy(-h)) / 2, h) < 2e-8


def test_linearize_matches_the_numerical_jacobian_of_lag_rhs():
    # A(t), B(t) of `linearize` against central differences of f(t, x, u) (no delay, so
    # the continuous state is the full [x, y, theta, v, delta]); differences err ~1e-9.
    p = LagModel(tau_v=0.2, tau_delta=0.02, yaw_gain=0.98, wheelbase=L)
    x = np.array([0.3, -0.2, 0.7, 0.9, 0.15])
    u = np.array([1.1, 0.2])
    lin = linearize(p, x[None], u[None])
    assert lin.states == ("x", "y", "theta", "v", "delta")
    h = 1e-6
    A = np.column_stack(
        [(lag_rhs(0, x + h * e, u, p) - lag_rhs(0, x - h * e, u, p)) / (2 * h) for e in np.eye(5)]
    )
    B = np.column_stack(
        [(lag_rhs(0, x, u + h * e, p) - lag_rhs(0, x, u - h * e, p)) / (2 * h) for e in np.eye(2)]
    )
    np.testing.assert_allclose(lin.A[0], A, atol=1e-8)
    np.testing.assert_allclose(lin.B[0], B, atol=1e-8)


def test_linearize_without_lag_is_the_bicycle_and_pade_has_the_delays_dc_gain():
    lin = linearize(LagModel(wheelbase=L), np.zeros((1, 5)), np.array([[1.0, 0.0]]))
    assert lin.states == ("x", "y", "theta")
    # bicycle at theta = 0, delta = 0: d(theta)/d(delta) = v / L (eq. 24 differentiated)
    np.testing.assert_allclose(lin.B[0, 2, 1], 1.0 / L)
    lin = linearize(LagModel(tau_v=0.2, delay_v=0.03), np.zeros((1, 5)), np.array([[1.0, 0.0]]))
    assert lin.states[-1] == "pade"
    # the Pade delay has unit DC gain: at steady state v = v_cmd, i.e. -A^-1 B of the (v,
    # pade) block maps v_cmd to v = 1
    blk = np.ix_([3, 4], [3, 4])
    gain = -np.linalg.solve(lin.A[0][blk], lin.B[0][[3, 4], 0])
    np.testing.assert_allclose(gain, [1.0, 1.0], atol=1e-12)


def test_trajectory_from_path_commands_drive_the_model_onto_the_path():
    # The inverted lag's commands make the lag model reproduce the path's speed: the
    # midpoint hold and the finite-difference derivative err O(dt^2 v''') ~ 1e-3 m/s here
    # (measured 8e-4).
    p = LagModel(tau_v=0.2, delay_v=0.06, tau_delta=0.02, wheelbase=L)
    t = np.arange(100) * DT
    v = 1.0 + 0.3 * np.sin(0.8 * t)
    w = 0.5 * np.cos(0.5 * t)
    lags, cmd = trajectory_from_path(p, t, v, w)
    x0 = np.array([0.0, 0.0, 0.0, v[0], lags[0, 1]])
    xs = simulate(p, cmd[:-1], DT, x0, v_before=cmd[0, 0])
    assert np.max(np.abs(xs[5:-5, 3] - v[5:-5])) < 2e-3


@pytest.mark.parametrize("field", ["tau_v", "delay_v", "tau_delta"])
def test_negative_lag_is_a_user_error(field):
    with pytest.raises(JetracerError, match=field):
        LagModel(**{field: -0.1})


def test_trim_and_drive_steady_state_by_hand():
    # A constant command held long after the lags: the speed settles to D(v_cmd) =
    # k (v_cmd - c0) and the yaw rate to g v tan(delta_cmd + b) / L (the module docstring's
    # equations at rest, by hand): k 0.9 (1.0 - 0.05) = 0.855 m/s, 0.97 x 0.855 x
    # tan(0.1 + 0.02) / 0.15.
    p = LagModel(0.2, 0.0, 0.02, 0.97, L, steering_offset=0.02, speed_gain=0.9, dead_band=0.05)
    xs = simulate(p, np.tile([1.0, 0.1], (400, 1)), DT, np.zeros(5))
    assert xs[-1, 3] == pytest.approx(0.9 * 0.95, rel=1e-9)
    assert xs[-1, 4] == pytest.approx(0.12, rel=1e-9)
    rate = (xs[-1, 2] - xs[-2, 2]) / DT
    assert rate == pytest.approx(0.97 * 0.855 * math.tan(0.12) / L, rel=1e-9)
    # inside the dead band the car does not move; the defaults are the identity, bit for bit
    still = simulate(p, np.tile([0.04, 0.1], (20, 1)), DT, np.zeros(5))
    assert np.all(still[:, :2] == 0.0)
    plain = LagModel(0.2, 0.03, 0.02, 0.97, L)
    u = _commands()
    same = LagModel(0.2, 0.03, 0.02, 0.97, L, steering_offset=0.0, speed_gain=1.0, dead_band=0.0)
    assert np.array_equal(simulate(plain, u, DT, np.zeros(5)), simulate(same, u, DT, np.zeros(5)))


def test_linearize_and_discrete_model_with_trim_and_drive():
    # The offsets enter the Jacobians as lag_rhs and simulate have them (central
    # differences as in the two tests above; outside the dead band D is linear).
    p = LagModel(0.2, 0.0, 0.02, 0.98, L, steering_offset=-0.03, speed_gain=1.1, dead_band=0.05)
    x = np.array([0.3, -0.2, 0.7, 0.9, 0.15])
    u = np.array([1.1, 0.2])
    lin = linearize(p, x[None], u[None])
    h = 1e-6
    B = np.column_stack(
        [(lag_rhs(0, x, u + h * e, p) - lag_rhs(0, x, u - h * e, p)) / (2 * h) for e in np.eye(2)]
    )
    np.testing.assert_allclose(lin.B[0], B, atol=1e-8)
    u = _commands()
    x0 = np.array([0.0, 0.0, 0.3, 0.8, 0.0])
    xs = simulate(p, u, DT, x0)
    G = discrete_model(p, xs[:-1], u, DT).lifted()
    du = 1e-4 * np.random.default_rng(1).standard_normal(u.shape)
    dy = (simulate(p, u + du, DT, x0, v_before=x0[3])[1:, :3] - xs[1:, :3]).ravel()
    assert np.linalg.norm(G @ du.ravel() - dy) <= 1e-3 * np.linalg.norm(dy)


def test_trajectory_from_path_inverts_the_trim_and_the_drive():
    # The commands of the inverted model drive the model with offsets onto the path's speed
    # and steering angle (the same O(dt^2) error as without them: measured 8e-4 m/s).
    p = LagModel(0.2, 0.0, 0.02, 1.0, L, steering_offset=0.02, speed_gain=0.9, dead_band=0.05)
    t = np.arange(100) * DT
    v = 1.0 + 0.3 * np.sin(0.8 * t)
    w = 0.5 * np.cos(0.5 * t)
    lags, cmd = trajectory_from_path(p, t, v, w)
    x0 = np.array([0.0, 0.0, 0.0, v[0], lags[0, 1]])
    xs = simulate(p, cmd[:-1], DT, x0, v_before=cmd[0, 0])
    assert np.max(np.abs(xs[5:-5, 3] - v[5:-5])) < 2e-3
    assert np.max(np.abs(xs[5:-5, 4] - lags[5:-5, 1])) < 2e-3
