"""The design objective (ilc/objective.py, docs/design_objective.md) against closed forms.

Expected values come from hand derivations in this file, not from the design code's own
matrices: the kinematic channel's sampled loop in closed form, the decay-rate rule solved
by hand, the speed lag discretised by scipy.signal.cont2discrete, Lemma 2's point for
fixed gains derived per channel.
"""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.signal import cont2discrete, freqz

from ilc.design import design_gains
from ilc.errors import JetracerError
from ilc.objective import (
    ChannelVertex,
    DesignObjective,
    LagRange,
    growth_limit,
    learning_response,
    start_window,
)

T_PAPER, DT_PAPER = 2.0 * math.pi, 0.02  # the paper's ellipse on the kinematic plant


def _closed_form_L(w: np.ndarray, g: float, c: float, dt: float) -> np.ndarray:
    """Kinematic channel y' = g u under zero-order hold: y+ = y + g dt u, so with
    u = -c y + r, S(z) = g dt / (z - 1 + c g dt); the central difference is
    D(z) = (z - 1/z) / (2 dt) (numpy.gradient inside the trial), L = D S."""
    z = np.exp(1j * w * dt)
    return (z - 1.0 / z) / (2.0 * dt) * g * dt / (z - 1.0 + c * g * dt)


def _brute_force(gains, T, dt, harmonics=10):
    """(J1)-(J3) solved by hand for kinematic channels with heading gains `gains`:
    c from exp(-alpha dt) = 1 - c g_min dt (the discrete pole of the loop, alpha = 1/T),
    then k minimising the (convex) worst |1 - k L| on a 2000-point band over 0..2 by
    bounded scalar minimisation to 1e-7 ((J2) allows all of 0..2 here: Re L > 0)."""
    w1 = 2 * math.pi / T
    c = (1.0 - math.exp(-dt / T)) / (min(gains) * dt)
    band = np.geomspace(w1, harmonics * w1, 2000)
    Lb = np.concatenate([_closed_form_L(band, g, c, dt) for g in gains])
    res = minimize_scalar(
        lambda k: float(np.abs(1.0 - k * Lb).max()),
        bounds=(0.0, 2.0),
        method="bounded",
        options={"xatol": 1e-7},
    )
    return c, float(res.x), float(res.fun)


def test_channel_response_matches_the_closed_form():
    w = np.geomspace(0.01, math.pi / DT_PAPER, 50)
    for g, c in ((1.0, 0.0), (0.7, 0.3)):
        got = learning_response(ChannelVertex(g), DT_PAPER, c, 0, w)
        np.testing.assert_allclose(got, _closed_form_L(w, g, c, DT_PAPER), rtol=1e-10, atol=1e-12)
    # a lead of m samples is z^m
    z = np.exp(1j * w * DT_PAPER)
    got = learning_response(ChannelVertex(1.0), DT_PAPER, 0.0, 2, w)
    np.testing.assert_allclose(got, z**2 * _closed_form_L(w, 1.0, 0.0, DT_PAPER), rtol=1e-10)


def test_paper_plant_gains_are_the_hand_solved_objective():
    # Four quadrant sectors (the paper's), kinematic model, the paper's ellipse timing.
    # Yaw channel: gain 1; speed channel: cos(theta - pi/4) over the 9 headings of the
    # quadrant (lo..hi), so g_min = cos(pi/4). Expected values by _brute_force; tolerance
    # 1e-3 on k: the design solves on a 48-point band, the hand solution on 2000 points;
    # c and the pattern are exact (1e-9).
    d = design_gains(4, objective=DesignObjective(T_PAPER, DT_PAPER))
    c_w, k_w, g_w = _brute_force([1.0], T_PAPER, DT_PAPER)
    heads = np.linspace(0.0, math.pi / 2, 9)
    c_v, k_v, g_v = _brute_force(
        sorted({round(math.cos(h - math.pi / 4), 12) for h in heads}), T_PAPER, DT_PAPER
    )
    assert c_w == pytest.approx(0.158902, abs=1e-6)  # (1 - exp(-0.02 / 2pi)) / 0.02
    assert k_w == pytest.approx(1.0, abs=1e-4)  # dead-beat on theta
    for s in d.sectors:
        phi = (s.index + 0.5) * math.pi / 2
        n = np.array([math.cos(phi), math.sin(phi)])
        np.testing.assert_allclose(s.K2[0, :2], k_v * n, rtol=1e-3)
        np.testing.assert_allclose(s.K1[0, :2], -c_v * n, rtol=1e-9, atol=1e-9)
        assert s.K2[1, 2] == pytest.approx(k_w, rel=1e-3)
        assert s.K1[1, 2] == pytest.approx(-c_w, rel=1e-9)
        assert s.K2[0, 2] == s.K2[1, 0] == s.K2[1, 1] == 0.0
        assert s.K1[0, 2] == s.K1[1, 0] == s.K1[1, 1] == 0.0
        np.testing.assert_array_equal(s.lead, [0.0, 0.0])  # no lag: no lead (ties keep 0)
        speed, yaw = s.channels
        assert speed.gamma_check == pytest.approx(g_v, rel=2e-3)
        assert yaw.gamma_check == pytest.approx(g_w, rel=2e-3)
    assert d.objective_value == pytest.approx(max(g_v, g_w), rel=2e-3)  # 0.2464


def test_objective_gains_lie_in_the_lemma2_set():
    # Lemma 2 (17) for one channel with K1 = -c, K2 = k at the vertex: N = K1 Y, M = K2 Z,
    # and the standstill direction forces N = -M, i.e. c y = k z, so with Y, Z <= I the
    # best t = min z = min over channels of c / k (the LMI only fixes c/k > 0, not c).
    d = design_gains(4, objective=DesignObjective(T_PAPER, DT_PAPER))
    for s in d.sectors:
        speed, yaw = s.channels
        assert s.gain_check.holds
        assert s.gain_check.t == pytest.approx(min(speed.c / speed.k, yaw.c / yaw.k), rel=1e-3)


def test_the_lag_model_asks_for_one_sample_of_lead():
    # The speed channel with the MuJoCo car's lag, P(s) = 1 / (s (tau s + 1)), held every
    # 60 ms (scipy's ZOH discretisation, independent of ilc.objective): with a lead of m
    # samples, |1 - k L| <= 1 at every frequency for some k > 0 only if Re L >= 0
    # everywhere; that holds for m = 1 and fails for m = 0 and m = 2 (the lag's phase).
    dt = 0.06
    w = np.geomspace(1e-3, math.pi / dt, 20000)
    z = np.exp(1j * w * dt)
    for tau in (0.21, 0.26):
        num, den, _ = cont2discrete(([1.0], [tau, 1.0, 0.0]), dt, method="zoh")
        _, P = freqz(num.ravel(), den, worN=w * dt)
        for m, learns in ((0, False), (1, True), (2, False)):
            L = z**m * (z - 1 / z) / (2 * dt) * P
            assert bool(L.real.min() >= -1e-12) == learns, (tau, m)
            assert (growth_limit(L, 2.0) > 0) == learns
    lag = LagRange((0.21, 0.26), (0.0, 0.03), (0.02, 0.04), (0.95, 0.98))
    d = design_gains(4, objective=DesignObjective(28.0, dt), lag=lag, certify=False)
    for s in d.sectors:
        np.testing.assert_allclose(s.lead, [dt, dt])
        assert s.gain_check.holds
        for c in s.channels:
            assert c.growth_check <= 1.0 + 1e-6  # (J2) re-checked on the dense grid


def test_start_window_is_the_lag_rule():
    # h = 4 (tau_v + d) v(0) / v_peak: the ellipse leaves at b w = 0.224 m/s, peaks at
    # a w = 0.449 m/s (a = 2, b = 1), so h = 2 (tau_v + d); kinematic: 0.
    lag = LagRange((0.21, 0.26), (0.0, 0.03))
    assert start_window(lag, 0.224, 0.448) == pytest.approx(4 * 0.29 / 2)
    assert start_window(LagRange(), 0.224, 0.448) == 0.0


def test_bad_objective_and_lag_values_are_refused():
    with pytest.raises(JetracerError, match="duration"):
        DesignObjective(0.0, 0.02)
    with pytest.raises(JetracerError, match="period"):
        DesignObjective(1.0, 2.0)
    with pytest.raises(JetracerError, match="tau_v"):
        LagRange((0.3, 0.2))
    with pytest.raises(JetracerError, match="yaw_gain"):
        LagRange(yaw_gain=(0.0, 1.0))


def test_one_sector_learns_no_position_and_keeps_no_k1_there():
    # N = 1, M = 1: the speed channel's heading gain cos(theta - theta_c) reaches -1 in the
    # sector, where |1 + k L| <= 1 needs Re L <= 0 while Re L > 0 at low frequency: (J2)
    # forces k = 0, and with it K1 = -K2 Z Y^-1 = 0 on that row (section 1 of the doc);
    # the yaw channel is the kinematic dead-beat of the quadrant design.
    d = design_gains(1, 1, objective=DesignObjective(T_PAPER, DT_PAPER), certify=False)
    (s,) = d.sectors
    assert np.abs(s.K2[0]).max() == 0.0 and np.abs(s.K1[0]).max() == 0.0
    assert s.K2[1, 2] == pytest.approx(1.0, abs=1e-4)
    assert s.gain_check.holds
    assert d.objective_value == 1.0


# -- convergence with the designed gains (issue 13's kinematic targets) ----------------


def _rms(name, **over):
    from conftest import run_scenario

    _, res = run_scenario(name, over)
    return np.array([m["rms_error"] for m in res.metrics])


def test_kinematic_ellipse_beats_the_analytic_centre():
    # Issue 13: at least as good as the analytic centre's 1.98e-5 at trial 30 (the rig's
    # designed gains before; docs/design_objective.md, section 5). Measured 6.83e-6 (RK45,
    # the paper's law inside the solver). The error is near the floor that the solver's
    # tolerances and the 20 ms reference grid set, so the pin allows 15 %.
    r = _rms("ellipse", **{"ilc.trials": 30})
    assert r[29] < 1.98e-5
    assert r[29] == pytest.approx(6.83e-6, rel=0.15)


@pytest.mark.parametrize(("name", "measured"), [("ellipse_slow", 5.49e-5), ("u_shape", 1.25e-4)])
def test_kinematic_robot_loop_below_1e3_by_trial_30(name, measured):
    # Issue 13: below 1e-3 rms_error by trial 30, here on the robot's loop (60 ms hold,
    # limits), the harder of the two kinematic settings (plant defaults: 8.2e-7, 1.9e-6).
    # Fixed-step and deterministic: 5 % covers a different BLAS (the trials contract).
    r = _rms(
        name,
        **{
            "ilc.trials": 30,
            "plant.integrator": "fixed",
            "plant.limits": True,
            "plant.control_period": 0.06,
        },
    )
    assert r[29] < 1e-3
    assert r[29] == pytest.approx(measured, rel=0.05)
