"""References of the paper (Sec. 5, 6.2) and user waypoints; docs/theory.md §5-§7."""

import numpy as np
import pytest

from ilc.errors import JetracerError
from sim.scenario.references import (
    ellipse,
    lissajous,
    path_length,
    time_grid,
    u_shape,
    waypoints,
)

L = 0.15  # m, wheelbase (the paper)


def _steer_deg(ref, n=20001):
    s = ref.sample(np.linspace(0, ref.duration, n))
    return np.rad2deg(np.arctan(np.abs(s.curvature).max() * L))


def test_ellipse_formula_and_tangent_heading():
    # Sec. 5.1: x = a cos t cos al - b sin t sin al, y = a cos t sin al + b sin t cos al
    t = np.linspace(0, 2 * np.pi, 7)
    s = ellipse().sample(t)
    al = np.deg2rad(25)
    x = 2 * np.cos(t) * np.cos(al) - np.sin(t) * np.sin(al)
    y = 2 * np.cos(t) * np.sin(al) + np.sin(t) * np.cos(al)
    np.testing.assert_allclose(s.state[:, 0], x, atol=1e-12)
    np.testing.assert_allclose(s.state[:, 1], y, atol=1e-12)
    # theta_ref = atan2(ydot, xdot), unwrapped: one full turn over the lap.
    np.testing.assert_allclose(s.state[-1, 2] - s.state[0, 2], 2 * np.pi, atol=1e-9)
    # Path speed 1..2 m/s at T = 2 pi (docs/theory.md §7).
    fine = ellipse().sample(np.linspace(0, 2 * np.pi, 4001))
    np.testing.assert_allclose([fine.speed.min(), fine.speed.max()], [1.0, 2.0], atol=1e-6)


def test_heading_is_continuous_even_on_a_coarse_grid():
    # The branch of the unwrapped heading comes from a fine grid, so a coarse grid agrees
    # with the fine one sample by sample.
    ref = lissajous()
    coarse = np.linspace(0, ref.duration, 9)
    fine = np.linspace(0, ref.duration, 8 * 2000 + 1)
    np.testing.assert_allclose(
        ref.sample(coarse).state[:, 2], ref.sample(fine).state[::2000, 2], atol=1e-12
    )
    assert np.max(np.abs(np.diff(ref.sample(fine).state[:, 2]))) < 0.1


def test_curvature_facts_of_notes_section_3():
    # docs/theory.md §5 item 5: the Lissajous needs about 67.6 deg of steering at the loop tips,
    # curvature about 16.2 1/m; the ellipse about 16.7 deg; the U-shape about 14.3 deg.
    # The notes print one decimal: tolerance 0.05 deg / 0.05 1/m.
    ls = lissajous().sample(np.linspace(0, 2 * np.pi, 20001))
    assert abs(np.abs(ls.curvature).max() - 16.2) < 0.05
    assert abs(_steer_deg(lissajous()) - 67.6) < 0.05
    assert abs(_steer_deg(ellipse()) - 16.7) < 0.05
    assert abs(_steer_deg(u_shape()) - 14.3) < 0.05
    # U-shape length about 5.1 m (docs/theory.md §7).
    assert abs(path_length(u_shape()) - 5.1) < 0.05


def test_time_scaling_keeps_path_and_scales_speed():
    fast, slow = ellipse(duration=2 * np.pi), ellipse(duration=4 * np.pi)
    a = fast.sample(np.linspace(0, 2 * np.pi, 101))
    b = slow.sample(np.linspace(0, 4 * np.pi, 101))
    np.testing.assert_allclose(a.state, b.state, atol=1e-12)
    np.testing.assert_allclose(a.speed, 2 * b.speed, rtol=1e-12)
    np.testing.assert_allclose(a.curvature, b.curvature, rtol=1e-9)


def test_u_shape_endpoints():
    # x(s) = -0.5 (4 (s - 0.5))^2 + 2, y(s) = 2 / (1 + exp(-10 (s - 0.5))), s in [0, 1]
    s = u_shape(20.0).sample(np.array([0.0, 10.0, 20.0]))
    np.testing.assert_allclose(s.state[:, 0], [0.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(s.state[:, 1], 2 / (1 + np.exp([5.0, 0.0, -5.0])), atol=1e-12)


def test_waypoint_circle(tmp_path):
    # Points on a circle of radius 2 m: the spline's curvature is 1/2 1/m away from the ends
    # (natural end conditions bend the first and last segments); 2 % for 64 points.
    ang = np.linspace(0, 1.5 * np.pi, 64)
    f = tmp_path / "c.csv"
    f.write_text("x,y\n" + "\n".join(f"{2 * np.cos(a)},{2 * np.sin(a)}" for a in ang))
    ref = waypoints(f, duration=10.0)
    s = ref.sample(np.linspace(2, 8, 50))
    np.testing.assert_allclose(s.curvature, 0.5, rtol=0.02)
    # A t column sets the duration itself.
    g = tmp_path / "t.csv"
    g.write_text("\n".join(f"{0.5 * i},{2 * np.cos(a)},{2 * np.sin(a)}" for i, a in enumerate(ang)))
    assert waypoints(g).duration == pytest.approx(0.5 * 63)


@pytest.mark.parametrize(
    "text, match",
    [
        ("x,y\n0,0\n1,a\n2,0\n3,1\n", "not numeric"),
        ("0,0\n1,1\n", "at least 4 rows"),
        ("0,0\n1,1\n1,1\n2,2\n", "must differ"),
    ],
)
def test_bad_waypoint_files(tmp_path, text, match):
    f = tmp_path / "w.csv"
    f.write_text(text)
    with pytest.raises(JetracerError, match=match):
        waypoints(f, duration=5.0)


def test_missing_waypoint_file():
    with pytest.raises(JetracerError, match="not found"):
        waypoints("/nonexistent.csv", duration=1.0)


def test_time_grid():
    t = time_grid(2 * np.pi, 0.02)
    assert t[0] == 0 and np.allclose(np.diff(t), 0.02)
    assert t[-1] <= 2 * np.pi and 2 * np.pi - t[-1] < 0.02
    with pytest.raises(JetracerError):
        time_grid(0.01, 0.02)
