"""The inputs figure (sim/figures inputs_figure): v and delta per trial, learned and applied,
the car's limits and the clipped samples, read back from the matplotlib objects."""

from __future__ import annotations

import numpy as np
import pytest

from ilc.trial import TrialData
from sim.figures import inputs_figure, render_figures, shown_trials
from sim.robots.vehicle import VehicleParams, apply_limits

VEH = VehicleParams()  # L = 0.15 m, delta_max = 30 deg, v in [0, 2.5] m/s


def _trial(k: int) -> TrialData:
    """A trial whose learned input leaves the limits: v up to 3 m/s, omega up to 8 rad/s,
    applied through sim.robots.vehicle.apply_limits as the plants do."""
    t = np.arange(0.0, 2.0 + 1e-9, 0.05)
    u = np.column_stack([1.0 + k * np.sin(t), 8.0 * np.cos(3 * t)])
    clipped = [apply_limits(float(v), float(w), VEH) for v, w in u]
    applied = np.array([[v, w] for v, w, _ in clipped])
    saturated = np.array([float(s) for *_, s in clipped])
    zeros = np.zeros((len(t), 3))
    return TrialData(t, zeros, u, zeros, {"applied_input": applied, "saturated": saturated})


def _line(ax, gid):
    (line,) = [ln for ln in ax.lines if ln.get_gid() == gid]
    return line


def test_inputs_figure_draws_learned_applied_limits_and_clipping():
    trials = [_trial(1), _trial(2)]
    fig = inputs_figure(trials, VEH)
    ax_v, ax_d = fig.axes
    for k, tr in enumerate(trials, start=1):
        np.testing.assert_array_equal(_line(ax_v, f"learned {k}").get_ydata(), tr.input[:, 0])
        applied = tr.extras["applied_input"]
        np.testing.assert_array_equal(_line(ax_v, f"applied {k}").get_ydata(), applied[:, 0])
        # delta = arctan(omega L / v) (eq. 25), in degrees; applied within the limit.
        delta = np.degrees(np.arctan(applied[:, 1] * VEH.wheelbase / applied[:, 0]))
        np.testing.assert_allclose(_line(ax_d, f"applied {k}").get_ydata(), delta, rtol=1e-12)
        assert np.max(np.abs(_line(ax_d, f"applied {k}").get_ydata())) <= 30.0 + 1e-9
        assert np.max(np.abs(_line(ax_d, f"learned {k}").get_ydata())) > 30.0
    limits_v = sorted(ln.get_ydata()[0] for ln in ax_v.lines if ln.get_gid() == "limit")
    limits_d = sorted(ln.get_ydata()[0] for ln in ax_d.lines if ln.get_gid() == "limit")
    assert limits_v == [0.0, 2.5]
    np.testing.assert_allclose(limits_d, [-30.0, 30.0], rtol=1e-12)
    # Clipped samples of the last trial: as many marks as apply_limits clipped.
    n_sat = int(trials[-1].extras["saturated"].sum())
    assert n_sat > 0
    assert len(_line(ax_v, "saturated").get_xdata()) == n_sat


def test_many_trials_show_first_last_and_evenly_between():
    assert shown_trials(4) == [1, 2, 3, 4]
    assert shown_trials(50) == [1, 11, 21, 30, 40, 50]
    assert len(shown_trials(7)) == 6


def test_render_figures_writes_the_inputs_figure_with_the_vehicle(tmp_path):
    from conftest import paper_ellipse_experiment

    samples, result = paper_ellipse_experiment(n_trials=2)
    paths = render_figures(tmp_path, samples, result.trials, result.metrics, 4, vehicle=VEH)
    assert tmp_path / "inputs.png" in paths and (tmp_path / "inputs.png").stat().st_size > 0
    assert tmp_path / "inputs.png" not in render_figures(
        tmp_path / "b", samples, result.trials, result.metrics, 4
    )


def test_a_robot_steered_by_its_wheels_draws_its_yaw_rate_against_the_wheels_limit():
    """inputs_figure with `wheels` (the differential drive, docs/diffdrive.md): the second
    panel is omega itself, and the limits are the wheels': a wheel at w_max r on a straight
    line, |v| <= w_max r = 0.9 m/s for b = 0.12 m, r = 0.03 m, w_max = 30 rad/s; in a turn
    the outer wheel reaches w_max r at |omega| = 2 (w_max r - |v|) / b, worked by hand from
    w_outer = (|v| + |omega| b / 2) / r = w_max (at v = 0.5 m/s: 6.667 rad/s)."""
    t = np.arange(0.0, 2.0 + 1e-9, 0.05)
    u = np.column_stack([0.5 + 0.2 * np.sin(t), 3.0 * np.cos(t)])
    zeros = np.zeros((len(t), 3))
    tr = TrialData(t, zeros, u, zeros, {"applied_input": u, "saturated": np.zeros(len(t))})
    fig = inputs_figure([tr], VEH, wheels=(0.12, 0.03, 30.0))
    ax_v, ax_w = fig.axes
    assert ax_w.get_ylabel() == "omega (rad/s)"
    np.testing.assert_array_equal(_line(ax_w, "applied 1").get_ydata(), u[:, 1])
    limits_v = sorted(ln.get_ydata()[0] for ln in ax_v.lines if ln.get_gid() == "limit")
    np.testing.assert_allclose(limits_v, [-0.9, 0.9], rtol=1e-12)
    upper = max(
        (ln for ln in ax_w.lines if ln.get_gid() == "limit"), key=lambda ln: ln.get_ydata()[0]
    )
    np.testing.assert_allclose(upper.get_ydata(), 2 * (0.9 - u[:, 0]) / 0.12, rtol=1e-12)
    assert upper.get_ydata()[0] == pytest.approx(2 * (0.9 - 0.5) / 0.12)  # 6.667 rad/s
