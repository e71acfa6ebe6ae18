"""Bicycle steering (eq. 24-25), Ackermann (eq. 21) and the input limits of
sim/robots/vehicle.py."""

from __future__ import annotations

import numpy as np
import pytest

from ilc.errors import JetracerError
from sim.robots.vehicle import (
    VehicleParams,
    ackermann_angles,
    apply_limits,
    omega_from_steering,
    steering_from_omega,
)

L, D = 0.15, 0.16  # m, the paper's wheelbase and the vehicle default track
DELTAS = np.linspace(-np.deg2rad(30), np.deg2rad(30), 121)  # rad, the JetRacer's range


def test_ackermann_zero_is_straight():
    # eq. 21 at delta = 0: both wheels straight, exactly (the arctan2 form has no 0/0).
    assert ackermann_angles(0.0, L, D) == (0.0, 0.0)
    left, right = ackermann_angles(np.zeros(3), L, D)
    assert np.all(left == 0) and np.all(right == 0)


def test_ackermann_inner_wheel_turns_more():
    # docs/theory.md §2: for delta > 0 (left turn) the left wheel is the inner one.
    d = DELTAS[DELTAS > 0]
    left, right = ackermann_angles(d, L, D)
    assert np.all(left > d) and np.all(d > right) and np.all(right > 0)
    left, right = ackermann_angles(-d, L, D)
    assert np.all(right < -d) and np.all(-d < left) and np.all(left < 0)


def test_ackermann_mirror_symmetry():
    # Mirroring the car left-right swaps the wheels and flips the signs; tan and arctan2
    # are odd in the sense used here, so the equality is exact.
    left, right = ackermann_angles(DELTAS, L, D)
    left_m, right_m = ackermann_angles(-DELTAS, L, D)
    np.testing.assert_array_equal(left_m, -right)
    np.testing.assert_array_equal(right_m, -left)


def test_ackermann_equals_eq21_arctan_form():
    # eq. 21 as written in docs/theory.md §2: delta_in/out = arctan(L tan d / (L -+ (D/2) tan d));
    # delta = 0 is left out (the ratio form is 0/0-free there anyway). 1e-12: two
    # evaluations of the same closed form in double precision.
    d = DELTAS[DELTAS != 0]
    t = np.tan(d)
    inner_ref = np.arctan(L * t / (L - 0.5 * D * t))
    outer_ref = np.arctan(L * t / (L + 0.5 * D * t))
    left, right = ackermann_angles(d, L, D)
    np.testing.assert_allclose(left, inner_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(right, outer_ref, rtol=0, atol=1e-12)


def test_ackermann_geometry_common_centre():
    # The Ackermann condition itself: both front wheels normal to lines through one centre
    # on the rear-axle line, cot(outer) - cot(inner) = D / L. 1e-9: cot amplifies rounding
    # near delta = 0 (|cot| up to ~60 for the smallest angle of the grid).
    d = DELTAS[DELTAS > 0]
    left, right = ackermann_angles(d, L, D)
    np.testing.assert_allclose(1 / np.tan(right) - 1 / np.tan(left), D / L, rtol=0, atol=1e-9)


def test_scalar_and_array_paths_agree():
    # The scalar fast path (math) and the numpy path evaluate the same formula; they may
    # differ by a rounding step, hence 1e-15 rad.
    for d in (-0.5, -0.1, 0.0, 1e-9, 0.3, 0.52):
        left_s, right_s = ackermann_angles(d, L, D)
        left_a, right_a = ackermann_angles(np.array([d]), L, D)
        assert isinstance(left_s, float)
        assert abs(left_s - left_a[0]) <= 1e-15 and abs(right_s - right_a[0]) <= 1e-15
    for v, w in ((0.3, 0.5), (2.0, -4.0), (1e-4, 1.0), (0.0, 0.0), (-0.5, 0.2)):
        s = steering_from_omega(v, w, L)
        a = steering_from_omega(np.array([v]), np.array([w]), L)
        assert isinstance(s, float) and abs(s - a[0]) <= 1e-15


def test_steering_inverts_eq24():
    # eq. 25 inverts eq. 24 for v != 0: arctan(L v tan(d) / (L v)) = d.
    v = 0.7
    np.testing.assert_allclose(
        steering_from_omega(v, omega_from_steering(v, DELTAS, L), L), DELTAS, atol=1e-14
    )
    # standing still: no steering angle is defined; 0 keeps the servo still
    assert steering_from_omega(0.0, 1.0, L) == 0.0


def test_apply_limits():
    veh = VehicleParams()
    assert apply_limits(1.0, 0.0, veh) == (1.0, 0.0, False)
    v, w, sat = apply_limits(10.0, 0.0, veh)
    assert (v, w, sat) == (veh.v_max, 0.0, True)
    # |omega| <= v tan(delta_max) / L: the 30 deg steering limit at 1 m/s
    v, w, sat = apply_limits(1.0, 100.0, veh)
    assert sat and w == pytest.approx(np.tan(veh.delta_max) / veh.wheelbase, rel=1e-12)
    assert steering_from_omega(v, w, veh.wheelbase) == pytest.approx(veh.delta_max, rel=1e-12)


def test_the_limit_map_is_one_map_in_three_forms():
    # ilc.limits: the per-sample clip (the plants), the whole-trial projection (learning
    # option P, the file loop) and the MuJoCo car's "left unchanged" test are one map: on
    # a grid of speeds across [v_min, v_max] and yaw rates across the steering bound
    # v tan(30 deg) / L (both edges exactly included) they give the same bits.
    from ilc.limits import clip, inside, project

    veh = VehicleParams()
    lim = (veh.v_min, veh.v_max, veh.delta_max, veh.wheelbase)
    v = np.r_[-0.5, 0.0, 1e-4, 0.7, veh.v_max, 3.0]
    w_edge = 0.7 * np.tan(veh.delta_max) / veh.wheelbase
    w = np.r_[-100.0, -w_edge, 0.0, 1.0, w_edge, 100.0, np.nan]
    u = np.array([(a, b) for a in v for b in w])
    rows = [clip(float(a), float(b), *lim) for a, b in u]
    projected = project(u, *lim)
    np.testing.assert_array_equal(projected, np.array([r[:2] for r in rows], float))
    tan_max = float(np.tan(veh.delta_max))
    unchanged = inside(u[:, 0], u[:, 1], veh.v_min, veh.v_max, tan_max, veh.wheelbase)
    scalar = [
        inside(float(a), float(b), veh.v_min, veh.v_max, tan_max, veh.wheelbase) for a, b in u
    ]
    np.testing.assert_array_equal(unchanged, scalar)
    # unchanged exactly where clip saturates nothing (NaN rows: clip passes NaN through
    # unsaturated, inside says no: the plants fail a non-finite input before either)
    finite = np.isfinite(u[:, 1])
    np.testing.assert_array_equal(
        unchanged[finite], [not r[2] for r, f in zip(rows, finite, strict=True) if f]
    )
    # by hand: v = -0.5 and 3 leave [0, 2.5]; v = 0 and 1e-4 keep only w = 0 (w_lim 0 and
    # 3.8e-4 rad/s); v = 0.7 and 2.5 keep -w_edge, 0, 1, w_edge (w_lim 2.69 and 9.6)
    assert unchanged.sum() == 1 + 1 + 4 + 4


def test_vehicle_params_reject_bad_values():
    with pytest.raises(JetracerError, match="wheelbase"):
        VehicleParams(wheelbase=0.0)
    with pytest.raises(JetracerError, match=r"steering_limit_deg must lie in \(0, 90\)"):
        VehicleParams(steering_limit_deg=114.6)
