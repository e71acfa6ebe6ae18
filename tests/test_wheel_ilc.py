"""The differential-drive analogue of noilc_box (ilc.wheel_ilc): its wheel-lag model against
hand formulas (the unicycle's arc, eq. 23; a first-order lag's step), the exact inverse of
its lags, and its lifted G against finite differences of its own simulation."""

from __future__ import annotations

import math

import numpy as np

from ilc.wheel_ilc import WheelLag, lifted, path_commands, simulate, step

B, R = 0.12, 0.03  # the diffdrive's track and wheel radius (docs/diffdrive.md)


def test_wheel_map_is_the_unicycle_of_two_wheels():
    # w_left, w_right = (v -+ omega b / 2) / r (docs/diffdrive.md): v = 0.3, omega = 1
    m = WheelLag(track=B, radius=R)
    c = m.to_wheels(np.array([[0.3, 1.0]]))
    assert np.allclose(c, [[(0.3 - 0.06) / R, (0.3 + 0.06) / R]], rtol=0, atol=1e-12)
    assert np.allclose(m.to_inputs(c), [[0.3, 1.0]], rtol=0, atol=1e-12)


def test_step_without_lag_is_the_unicycle_arc():
    # eq. 23 with v, omega held: x = v / omega sin(omega t), y = v / omega (1 - cos(omega t))
    m = WheelLag(track=B, radius=R)
    v, w, dt = 0.5, 1.8, 0.06
    z = step(np.zeros(5), m.to_wheels(np.array([[v, w]])), dt, m)[0]
    hand = [v / w * math.sin(w * dt), v / w * (1 - math.cos(w * dt)), w * dt, v, w]
    # Simpson on 8 sub-intervals: error ~ (w dt)^5 / 8^4 / 180 * v dt ~ 1e-12 m
    assert np.allclose(z, hand, rtol=0, atol=1e-10)


def test_lags_are_first_order():
    # a speed step 0 -> 0.5 m/s through tau_v = 0.115 s: v(dt) = 0.5 (1 - exp(-dt / tau_v));
    # the yaw rate likewise with its gain g
    m = WheelLag(tau_v=0.115, tau_omega=0.15, yaw_gain=0.98, track=B, radius=R)
    z = step(np.zeros(5), m.to_wheels(np.array([[0.5, 1.0]])), 0.06, m)[0]
    assert math.isclose(z[3], 0.5 * (1 - math.exp(-0.06 / 0.115)), rel_tol=1e-12)
    assert math.isclose(z[4], 0.98 * (1 - math.exp(-0.06 / 0.15)), rel_tol=1e-12)
    # theta = integral of omega: g (t - tau (1 - exp(-t / tau)))
    assert math.isclose(z[2], 0.98 * (0.06 - 0.15 * (1 - math.exp(-0.4))), rel_tol=1e-12)


def _path(n=60, dt=0.06):
    t = np.arange(n) * dt
    return t, 0.4 + 0.1 * np.sin(t), 1.2 * np.cos(0.7 * t)


def test_path_commands_drive_the_model_through_the_path():
    # the exact inverse of the lags' discrete step: the model's (v, omega) at the samples
    m = WheelLag(tau_v=0.115, tau_omega=0.15, yaw_gain=0.98, track=B, radius=R)
    t, v, w = _path()
    c = path_commands(m, v, w, 0.06)
    z = simulate(m, c[:-1], 0.06, np.r_[0.0, 0.0, 0.0, v[0], w[0]])
    assert np.allclose(z[:, 3], v, rtol=0, atol=1e-12)
    assert np.allclose(z[:, 4], w, rtol=0, atol=1e-12)


def test_lifted_model_predicts_a_small_command_change():
    # G along the path is the first-order change of the simulated pose: for a change dc of
    # 1e-3 rad/s the second-order remainder is ~1e-6 of the change, far below 1e-3 of it
    m = WheelLag(tau_v=0.115, tau_omega=0.15, yaw_gain=0.98, track=B, radius=R)
    t, v, w = _path()
    c = path_commands(m, v, w, 0.06)
    z0 = np.r_[0.0, 0.0, 0.0, v[0], w[0]]
    base = simulate(m, c[:-1], 0.06, z0)
    G = lifted(m, base[:, :3], v, w, 0.06)
    dc = 1e-3 * np.random.default_rng(0).standard_normal((len(t) - 1, 2))
    moved = simulate(m, c[:-1] + dc, 0.06, z0)
    de = (moved - base)[1:, :3].ravel()
    assert np.linalg.norm(G @ dc.ravel() - de) < 1e-3 * np.linalg.norm(de)
