"""The model-based box NOILC law (ilc/model_ilc.py) on the lag model itself: NOILC theory
(Amann, Owens and Rogers 1996) and the safeguards."""

from __future__ import annotations

import numpy as np
import pytest

from ilc.lag import LagModel, simulate
from ilc.model_ilc import (
    OFF,
    BoxNOILCLaw,
    Safeguards,
    commands_to_inputs,
    inputs_to_commands,
)
from ilc.trial import TrialData

DT = 0.06  # s
L = 0.15  # m
CAR = LagModel(tau_v=0.24, delay_v=0.0, tau_delta=0.023, yaw_gain=0.998, wheelbase=L)


def _path(n: int = 60):
    """A smooth S-curve from rest (speed ramp, then constant curvature changes)."""
    from sim.scenario.references import ellipse, time_grid, with_run_up

    ref = with_run_up(ellipse(duration=2 * np.pi), 1.0)
    t = time_grid(ref.duration, DT)[:n]
    return ref.sample(t)


def _trial(model: LagModel, law: BoxNOILCLaw, commands: np.ndarray, smp) -> TrialData:
    """Fly `commands` (S, 2) on the lag model from rest: the trial the law sees."""
    xs = simulate(model, commands[:-1], DT, np.array([*smp.state[0], 0.0, 0.0]), v_before=0.0)
    state = xs[:, :3]
    return TrialData(smp.time, state, commands_to_inputs(commands, L), smp.state - state, {}, None)


def _law(model: LagModel, sg: Safeguards = OFF, **kw) -> BoxNOILCLaw:
    smp = _path()
    return BoxNOILCLaw(
        smp.time, smp.state, smp.speed, smp.omega, model, 0.0, 2.5, np.deg2rad(30.0),
        safeguards=sg, **kw,
    )  # fmt: skip


def test_commands_and_inputs_round_trip_through_eq_24_25():
    c = np.array([[1.0, 0.2], [0.5, -0.4], [2.0, 0.0]])
    np.testing.assert_allclose(inputs_to_commands(commands_to_inputs(c, L), L), c, atol=1e-15)


def test_exact_model_gives_monotone_convergence():
    # NOILC with the plant's own (linearised) model: ||e_{k+1}||_Q <= ||e_k||_Q for every
    # trial (Amann et al. 1996, Thm. 1; to first order, the plant is nonlinear), and the
    # error falls by at least 10x in 6 trials on this feasible path.
    smp = _path()
    law = _law(CAR)
    c = law.first_commands()
    rms = []
    for _ in range(7):
        tr = _trial(CAR, law, c, smp)
        rms.append(float(np.sqrt(np.mean(np.sum(tr.error[:, :2] ** 2, axis=1)))))
        c = law.next_commands(tr)
    assert all(b <= a * (1 + 1e-6) for a, b in zip(rms, rms[1:], strict=False)), rms
    assert rms[-1] < 0.1 * rms[0]


def test_box_and_launch_cap_hold_on_every_sample():
    # The update's constraints: 0 <= v <= 2.5 m/s, |delta| <= 30 deg, and for t < 0.3 s the
    # speed at most max(v_ref_cmd, sqrt(a / |kappa|)) (a = 4.9 m/s^2, kappa = 2 1/m on the
    # ellipse's start arc: 1.565 m/s, by hand).
    smp = _path()
    law = _law(CAR, Safeguards())
    lo, hi = law.bounds()
    assert hi[0, 0] == pytest.approx(np.sqrt(4.9 / 2.0), rel=1e-6)
    assert np.all(hi[smp.time >= 0.3, 0] == 2.5)
    big = TrialData(  # an error of 1 m everywhere asks for far more than the box allows
        smp.time, smp.state, commands_to_inputs(law.first_commands(), L),
        np.tile([1.0, 1.0, 0.5], (len(smp.time), 1)), {}, None,
    )  # fmt: skip
    c = law.next_commands(big)
    assert np.all(c >= lo - 1e-9) and np.all(c <= hi + 1e-9)
    assert np.any(np.isclose(c, hi)) or np.any(np.isclose(c, lo))  # the box is active


def test_trust_region_rejects_a_worse_trial_and_returns_to_the_best_with_half_the_step():
    smp = _path()
    law = _law(CAR, Safeguards(launch_time=0.0, reject_ratio=1.2))
    c1 = law.first_commands()
    t1 = _trial(CAR, law, c1, smp)
    c2 = law.next_commands(t1)  # accepted: c2 = c1 + dc1
    dc1 = c2 - c1
    worse = TrialData(t1.time, t1.state, commands_to_inputs(c2, L), 2.0 * t1.error, {}, None)
    c3 = law.next_commands(worse)  # 2x the best error > 1.2x: not learned from
    assert law.rejected_trials == (2,)
    np.testing.assert_allclose(c3[:-1], c1[:-1] + 0.5 * dc1[:-1], atol=1e-12)


def test_identify_from_trial_1_finds_the_plants_lags():
    # The law fits the lag model to trial 1 by itself (ilc.identify); on data from the lag
    # model the fit returns it (1 % as in tests/test_identify.py).
    smp = _path()
    law = _law(LagModel(wheelbase=L), identify=True)
    law.next_commands(_trial(CAR, law, law.first_commands(), smp))
    assert law.identified.tau_v == pytest.approx(CAR.tau_v, rel=0.01)
    assert law.identified.yaw_gain == pytest.approx(CAR.yaw_gain, rel=0.01)


def _kkt_violation(H, g, lo, hi, x) -> float:
    """Largest violation of the box QP's KKT conditions at x (theory: x within the box, the
    gradient Hx - g zero on free entries, >= 0 at a lower and <= 0 at an upper bound)."""
    grad = H @ x - g
    at_lo, at_hi = x <= lo, x >= hi
    free = ~(at_lo | at_hi)
    return max(
        float(np.max(lo - x)),
        float(np.max(x - hi)),
        float(np.max(np.abs(grad[free]), initial=0.0)),
        float(np.max(-grad[at_lo], initial=0.0)),
        float(np.max(grad[at_hi], initial=0.0)),
    )


def test_box_minimiser_is_the_box_qp_minimiser_bvls_finds():
    # min 0.5 x'Hx - g'x on a box (H > 0: one minimiser, its KKT point). Random SPD H of
    # condition ~1e4 (the law's own H has ~1e5) with about a third of the entries pushed
    # outside the box by the unconstrained minimiser. The active set must satisfy KKT to
    # rounding (1e-10 on a gradient of order 1: cond x eps) and agree with scipy's BVLS on
    # the same problem written as least squares, ||A x - b||, A'A = H, A'b = g, to 1e-12
    # (both exact on the same face: the difference is rounding, cond x eps ~ 1e-12).
    import scipy.linalg as sla
    from scipy.optimize import lsq_linear

    from ilc.noilc import box_minimiser

    rng = np.random.default_rng(14)
    for _ in range(5):
        n = 40
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        H = Q @ np.diag(np.logspace(0, 4, n)) @ Q.T
        g = rng.standard_normal(n) * 10
        cho = sla.cho_factor(H)
        x0 = sla.cho_solve(cho, g)
        lo = -np.abs(x0) * rng.uniform(0.3, 1.5, n)
        hi = np.abs(x0) * rng.uniform(0.3, 1.5, n)
        x = box_minimiser(cho, x0, np.diag(H).copy(), lo, hi)
        assert x is not None
        # the law keeps H^-1 E of each active set met: a second solve served from that
        # cache, and the one that filled it, are the uncached solve, bit for bit
        cache: dict = {}
        for _ in range(2):
            np.testing.assert_array_equal(
                box_minimiser(cho, x0, np.diag(H).copy(), lo, hi, cache=cache), x
            )
        assert cache
        # the cache's last sets are the next solve's first guess: a solve for another
        # right-hand side and box on the same H, started from this one's sets, is the
        # uncached solve of that problem, bit for bit (the guess sets the step count only)
        g2 = rng.standard_normal(n) * 10
        x2 = sla.cho_solve(cho, g2)
        lo2, hi2 = -np.abs(x2) * rng.uniform(0.3, 1.5, n), np.abs(x2) * rng.uniform(0.3, 1.5, n)
        np.testing.assert_array_equal(
            box_minimiser(cho, x2, np.diag(H).copy(), lo2, hi2, cache=cache),
            box_minimiser(cho, x2, np.diag(H).copy(), lo2, hi2),
        )
        assert np.any(x == lo) and np.any(x == hi)  # the box is active on both sides
        assert _kkt_violation(H, g, lo, hi, x) < 1e-10
        A = sla.cholesky(H)  # upper: A'A = H
        b = sla.solve_triangular(A, g, trans="T")  # A'b = g
        ref = lsq_linear(A, b, bounds=(lo, hi), method="bvls").x
        np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


def test_box_step_of_the_law_equals_bvls_on_its_stacked_problem():
    # The law's boxed step (active set on its cached factor) against the bounded least-
    # squares problem it replaces (scipy lsq_linear, BVLS, on [sqrt(Q) G; sqrt(R)]) for an
    # error that drives the box active: the same minimiser, to 1e-12 relative (rounding of
    # two exact solvers on H of condition ~1e5; measured 1e-13 on the MuJoCo ellipse).
    from scipy.optimize import lsq_linear

    smp = _path()
    law = _law(CAR, Safeguards())
    c1 = law.first_commands()
    big = TrialData(
        smp.time, smp.state, commands_to_inputs(c1, L),
        np.tile([0.3, -0.3, 0.2], (len(smp.time), 1)), {}, None,
    )  # fmt: skip
    law.next_commands(big)  # builds G and the factor
    dc = law.step_from(big, c1).ravel()
    G, (_, q, r, _) = law._s.G, law._s.factor
    lo, hi = law.bounds()
    c = c1[:-1].ravel()
    lo_d, hi_d = np.minimum(lo[:-1].ravel() - c, 0.0), np.maximum(hi[:-1].ravel() - c, 0.0)
    assert np.any(dc == lo_d) or np.any(dc == hi_d)  # the box is active
    A = np.vstack([np.sqrt(q)[:, None] * G, np.diag(np.sqrt(r))])
    b = np.r_[np.sqrt(q) * np.ravel(big.error[1:]), np.zeros(len(r))]
    ref = lsq_linear(A, b, bounds=(lo_d, hi_d), method="bvls").x
    np.testing.assert_allclose(dc, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
