"""Baseline learning laws (ilc.laws, ilc.noilc, ilc.lifted) against the theory they come from.

Linear test plants are lifted, e = e0 - G u (Bristow, Tharayil and Alleyne 2006, sec. II-B),
where the theory gives exact trial-to-trial maps; the kinematic smoke runs check that each
law does on the car what it should.

References:
- Arimoto, Kawamura, Miyazaki 1984, "Bettering operation of robots by learning".
- Amann, Owens, Rogers 1996, "Iterative learning control for discrete-time systems with
  exponential rate of convergence" (norm-optimal ILC).
- Bristow, Tharayil, Alleyne 2006, "A survey of iterative learning control", IEEE CSM.
- Coulter 1992, "Implementation of the pure pursuit path tracking algorithm", CMU-RI-TR-92-01.
"""

from __future__ import annotations

import numpy as np
import pytest

from ilc.errors import JetracerError
from ilc.laws import (
    ArimotoLaw,
    NormOptimalLaw,
    PurePursuitController,
    arimoto_update,
    heading_frame,
    make_law,
)
from ilc.lifted import LTVModel, lifted_unicycle, lti_model, unicycle_model
from ilc.noilc import NOILCQP, InputPolytope, NOILCStep, noilc_hessian, vehicle_polytope
from ilc.paper import paper_quadrant_gains
from ilc.trial import TrialData
from ilc.update import FeedforwardController, GainSchedule
from sim.robots.kinematic import KinematicPlant, arc_step
from sim.robots.params import PlantParams
from sim.robots.vehicle import VehicleParams
from sim.run.experiment import run_experiment, run_trial
from sim.scenario.references import ellipse, time_grid

RNG_SEED = 20240608


def _lifted_learning(gamma_p: np.ndarray, gamma_d: np.ndarray, dt: float, N: int) -> np.ndarray:
    """L with du = L [e_1; ...; e_N] for `arimoto_update` with lead 1 and e_0 = 0:
    du_j = Gamma_p e_{j+1} + Gamma_d (e_{j+1} - e_j) / dt."""
    return np.kron(np.eye(N), gamma_p + gamma_d / dt) - np.kron(np.eye(N, k=-1), gamma_d / dt)


def _p_trials(model, gamma_p, gamma_d, dt, y_d, n_trials):
    """Run the P/PD update on a linear plant from u_1 = 0; returns errors (trial, N, p).

    Trial arrays hold S = N + 1 samples: e(t_0) = 0 (start on the reference), u(t_N) unused.
    """
    N, m, p = model.n_steps, model.n_inputs, model.n_outputs
    u = np.zeros((N + 1, m))
    errors = []
    for _ in range(n_trials):
        e = np.vstack([np.zeros((1, p)), y_d - model.simulate(u[:-1])])
        errors.append(e[1:])
        u = arimoto_update(u, e, gamma_p, gamma_d, dt, lead=1)
    return np.array(errors)


# ---------------------------------------------------------------------------------------
# P / PD-type ILC on linear plants


def _mimo_plant(N: int):
    A = np.array([[0.6, 0.2, 0.0], [0.0, 0.5, 0.1], [0.1, 0.0, 0.3]])
    B = np.array([[1.0, 0.0], [0.2, 0.8], [0.0, 0.5]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    return lti_model(A, B, C, N)


def test_pd_update_is_the_lifted_map_I_minus_GL():
    # Bristow et al. 2006, eq. (9)-(10): e_{k+1} = (I - G L) e_k for a lifted plant and a
    # lifted learning matrix L. Exact algebra, so machine precision (1e-12 relative).
    N, dt = 25, 0.1
    model = _mimo_plant(N)
    gp = np.array([[0.3, 0.0], [0.1, 0.2]])
    gd = np.array([[0.02, 0.0], [0.0, 0.03]])
    rng = np.random.default_rng(RNG_SEED)
    y_d = rng.standard_normal((N, 2))
    E = _p_trials(model, gp, gd, dt, y_d, 6).reshape(6, -1)
    T = np.eye(2 * N) - model.lifted() @ _lifted_learning(gp, gd, dt, N)
    for k in range(5):
        np.testing.assert_allclose(E[k + 1], T @ E[k], rtol=0, atol=1e-12 * np.abs(E[k]).max())


def test_first_sample_converges_at_arimotos_rate():
    # Arimoto et al. 1984 (discrete form, Bristow et al. 2006 sec. III-A): the diagonal
    # blocks of I - G L are I - CB (Gamma_p + Gamma_d / dt), so the first sample obeys
    # e_{k+1}(t_1) = (I - CB Gamma) e_k(t_1) exactly, and rho(I - CB Gamma) < 1 is the
    # condition for convergence. Exact algebra: 1e-12.
    N, dt = 25, 0.1
    model = _mimo_plant(N)
    gp = np.array([[0.3, 0.0], [0.1, 0.2]])
    gd = np.array([[0.02, 0.0], [0.0, 0.03]])
    CB = model.C @ model.B[0]
    M = np.eye(2) - CB @ (gp + gd / dt)
    rho = max(abs(np.linalg.eigvals(M)))
    assert rho < 1.0
    E = _p_trials(model, gp, gd, dt, np.ones((N, 2)), 40)
    for k in range(39):
        np.testing.assert_allclose(E[k + 1, 0], M @ E[k, 0], atol=1e-12)
    # Asymptotic per-trial ratio of the first sample -> rho (M has distinct real
    # eigenvalues, so after 40 trials the slower mode dominates: the other decays
    # (rho_2/rho)^40 relative to it, below 1e-3 here).
    eig = np.sort(abs(np.linalg.eigvals(M)))
    assert (eig[0] / eig[1]) ** 39 < 1e-3
    ratio = np.linalg.norm(E[-1, 0]) / np.linalg.norm(E[-2, 0])
    assert ratio == pytest.approx(rho, rel=1e-3)


def test_p_type_monotone_rate_is_the_induced_norm():
    # Bristow et al. 2006, sec. III-B: ||I - G L||_2 < 1 gives monotone convergence in the
    # 2-norm, ||e_{k+1}|| <= ||I - G L|| ||e_k||, and for SISO LTI plants ||I - G L||_2 is
    # bounded by sup_w |1 - gamma z G(z)| (a finite section of a Toeplitz operator).
    # Plant G(z) = 1/(z - 0.5), P gain 0.5, lead 1: the symbol is
    # f(w) = |1 - 0.5 z / (z - 0.5)| = 0.5 |z - 1| / |z - 0.5|, largest at z = -1 (w = pi),
    # where it is 2/3.
    N, dt, a, g = 40, 1.0, 0.5, 0.5
    model = lti_model([[a]], [[1.0]], [[1.0]], N)
    T = np.eye(N) - g * model.lifted()
    norm = np.linalg.norm(T, 2)
    z = np.exp(1j * np.linspace(0.0, np.pi, 4001))
    hinf = np.max(np.abs(1.0 - g * z / (z - a)))
    assert hinf == pytest.approx(2.0 / 3.0, rel=1e-12)
    # The N x N section approaches the sup from below. By hand, near w = pi (w = pi - eps)
    # f = (2/3)(1 - eps^2 / 72 + O(eps^4)), and the top singular vector of the section is
    # the lowest Dirichlet mode, eps = pi / (N + 1): gap = (2/3) pi^2 / (72 (N + 1)^2)
    # = 5.44e-5 at N = 40. Measured 5.67e-5 (0.666610 against 2/3); the hand value drops
    # the O(1/N) boundary correction (4 % at N = 40, 2 % at N = 80), so 6 %.
    gap = 2.0 / 3.0 - norm
    assert gap == pytest.approx((2.0 / 3.0) * np.pi**2 / (72.0 * (N + 1) ** 2), rel=0.06)
    # Starting from the top right singular vector the first ratio IS the induced norm
    # (exact algebra, 1e-10), and no later ratio exceeds it.
    v1 = np.linalg.svd(T)[2][0]
    E = _p_trials(model, g * np.eye(1), np.zeros((1, 1)), dt, v1[:, None], 12)
    ratios = np.linalg.norm(E[1:, :, 0], axis=1) / np.linalg.norm(E[:-1, :, 0], axis=1)
    assert ratios[0] == pytest.approx(norm, rel=1e-10)
    assert np.all(ratios <= norm * (1 + 1e-12))


def test_p_type_on_an_integrator_grows_before_it_converges():
    # The car's channels are integrators (v -> along-track position, omega -> heading).
    # For y_{j+1} = y_j + dt u_j, P-type with gamma dt = 0.5 has rho(I - G L) = 0.5 (so it
    # converges, Arimoto) but ||I - G L||_2 >> 1: the transient grows by orders of
    # magnitude first (Bristow et al. 2006, sec. III-C, "learning transients"). This is
    # why the "p" law stalls on the car while "pd" (D-type on those channels) does not.
    N, dt, g = 40, 0.05, 10.0
    model = lti_model([[1.0]], [[dt]], [[1.0]], N)
    T = np.eye(N) - g * model.lifted()
    assert max(abs(np.linalg.eigvals(T))) == pytest.approx(0.5, abs=1e-6)
    y_d = np.sin(np.linspace(0.0, np.pi, N + 1)[1:])[:, None]
    E = _p_trials(model, g * np.eye(1), np.zeros((1, 1)), dt, y_d, 400)
    norms = np.linalg.norm(E[:, :, 0], axis=1)
    assert norms.max() > 100.0 * norms[0]  # measured: peak 1.5e3 x at trial 7
    assert norms[-1] < 1e-12 * norms[0]  # measured: 1e-70 x after 400 trials


def test_body_frame_gains_map_along_track_error_to_speed():
    # heading_frame: an error along the reference heading is e_long only; the body-frame
    # row v = [k, 0, 0] turns it into speed and leaves omega alone.
    theta = np.array([0.3, 2.0, -2.5])
    law = ArimotoLaw(np.array([[0.7, 0.0, 0.0], [0.0, 0.4, 0.9]]), name="p")
    gp, _, _ = law.gains(np.column_stack([np.zeros((3, 2)), theta]))
    along = np.column_stack([np.cos(theta), np.sin(theta), np.zeros(3)])
    left = np.column_stack([-np.sin(theta), np.cos(theta), np.zeros(3)])
    np.testing.assert_allclose(np.einsum("sij,sj->si", gp, along), [[0.7, 0.0]] * 3, atol=1e-15)
    np.testing.assert_allclose(np.einsum("sij,sj->si", gp, left), [[0.0, 0.4]] * 3, atol=1e-15)
    T = heading_frame(theta)
    np.testing.assert_allclose(
        T @ T.transpose(0, 2, 1), np.broadcast_to(np.eye(3), T.shape), atol=1e-15
    )


def test_current_trial_feedback_vanishes_on_a_repeated_trial():
    # K (x_{k+1} - x_k) is zero when the trial repeats, so u equals the learned feedforward.
    dt, S = 0.1, 11
    time = np.arange(S) * dt
    rng = np.random.default_rng(RNG_SEED)
    ref = np.column_stack([rng.standard_normal((S, 2)), np.linspace(0, 1, S)])
    prev = TrialData(
        time, rng.standard_normal((S, 3)), rng.standard_normal((S, 2)), rng.standard_normal((S, 3))
    )
    law = ArimotoLaw(np.eye(2, 3), feedback=-np.eye(2, 3), name="p")
    c = law.controller(prev, ref)
    ff = law.feedforward(prev, ref)
    for j in (0, 4, 10):
        np.testing.assert_allclose(c(time[j], prev.state[j]), ff[j], atol=1e-14)
    # Off the last trial, the body-frame K acts: 1 m along the heading reduces v by 1.
    th = ref[4, 2]
    x = prev.state[4] + [np.cos(th), np.sin(th), 0.0]
    np.testing.assert_allclose(c(time[4], x), ff[4] + [-1.0, 0.0], atol=1e-12)


# ---------------------------------------------------------------------------------------
# Norm-optimal ILC on linear plants


def _random_models(N: int):
    """Plants of the model class: stable, unstable, non-minimum-phase, MIMO, LTV."""
    rng = np.random.default_rng(RNG_SEED)
    yield "stable SISO", lti_model([[0.9, 0.3], [0.0, 0.5]], [[0.0], [1.0]], [[1.0, 0.0]], N)
    yield "unstable SISO", lti_model([[1.1]], [[1.0]], [[1.0]], N)
    # zero at z = 1.5 (non-minimum phase): G(z) = (z - 1.5) / (z^2 - 0.5 z)
    yield "non-minimum phase", lti_model([[0.5, 0.0], [1.0, 0.0]], [[1.0], [0.0]], [[1.0, -1.5]], N)
    A = rng.standard_normal((N, 3, 3)) * 0.4 + np.eye(3)
    B = rng.standard_normal((N, 3, 2))
    yield "LTV 3 outputs 2 inputs", LTVModel(A, B, np.eye(3))


@pytest.mark.parametrize(
    "label", ["stable SISO", "unstable SISO", "non-minimum phase", "LTV 3 outputs 2 inputs"]
)
def test_noilc_error_norm_is_monotone_for_any_plant(label):
    # Amann, Owens, Rogers 1996, Thm 1: with the exact model, J(du*) <= J(0) gives
    # ||e_{k+1}||_Q^2 + ||du||_R^2 <= ||e_k||_Q^2 for every plant, so ||e||_Q is monotone.
    # Floating point only: 1e-10 relative.
    N = 30
    model = dict(_random_models(N))[label]
    G = model.lifted()
    p, m = model.n_outputs, model.n_inputs
    rng = np.random.default_rng(RNG_SEED + 1)
    q = rng.uniform(0.5, 2.0, p)
    r = rng.uniform(0.05, 0.2, m)
    step = NOILCStep(G, q, r)
    qv = np.tile(q, N)
    rv = np.tile(r, N)
    e = rng.standard_normal(N * p)
    for _ in range(15):
        du = step(e)
        e_next = e - G @ du
        lhs = e_next @ (qv * e_next) + du @ (rv * du)
        assert lhs <= (e @ (qv * e)) * (1 + 1e-10)
        e = e_next


def test_noilc_rate_per_singular_direction():
    # Amann et al. 1996: with Q = qI, R = rI, S = 0 the error map is
    # I - G (G'G + r/q I)^-1 G' = (I + (q/r) G G')^-1, so along the i-th left singular
    # vector of G the error contracts by exactly 1 / (1 + q sigma_i^2 / r) per trial.
    N, q, r = 30, 2.0, 0.5
    model = dict(_random_models(N))["stable SISO"]
    G = model.lifted()
    U, sig, _ = np.linalg.svd(G)
    step = NOILCStep(G, q, r)
    rng = np.random.default_rng(RNG_SEED)
    e = rng.standard_normal(N)
    e_next = e - G @ step(e)
    measured = (U.T @ e_next) / (U.T @ e)
    np.testing.assert_allclose(measured, 1.0 / (1.0 + q * sig**2 / r), rtol=1e-9)


def test_noilc_fixed_point_without_input_weight():
    # S = 0, G of full column rank with more outputs than inputs (3 outputs, 2 inputs, as
    # the car): e_k -> (I - G (G'QG)^-1 G'Q) e_1, the least-squares residual no input can
    # remove (Amann et al. 1996; Owens 2016, ch. 9). The distance shrinks at least by
    # max_i 1/(1 + sigma_i^2 / r) in the Q^(1/2)-weighted basis; tolerance: that bound^K.
    N, K = 15, 15
    model = dict(_random_models(N))["LTV 3 outputs 2 inputs"]
    G = model.lifted()
    q, r = np.array([1.0, 2.0, 0.5]), np.array([0.01, 0.02])
    step = NOILCStep(G, q, r)
    qv = np.tile(q, N)
    rng = np.random.default_rng(RNG_SEED)
    e1 = rng.standard_normal(3 * N)
    e = e1.copy()
    for _ in range(K):
        e = e - G @ step(e)
    GQ = G.T * qv
    e_inf = e1 - G @ np.linalg.solve(GQ @ G, GQ @ e1)
    # Contraction bound of the removable part, in the Q-norm:
    sq, isr = np.sqrt(qv), 1.0 / np.sqrt(np.tile(r, N))
    sig_min = np.linalg.svd(sq[:, None] * G * isr[None, :], compute_uv=False).min()
    bound = (1.0 / (1.0 + sig_min**2)) ** K * np.linalg.norm(sq * e1)
    assert 1e-6 < bound < 1e-3  # measured 8e-5: well above round-off, far below trial 1
    assert np.linalg.norm(sq * (e - e_inf)) <= bound
    assert np.linalg.norm(sq * (e1 - e_inf)) > 1.0  # measured 4.7


def test_noilc_fixed_point_with_input_weight():
    # S > 0: du = 0 iff G'Q e = S u, i.e. u_inf minimises ||e(u)||_Q^2 + ||u||_S^2 with
    # e(u) = e_1 - G (u - u_1). Since G'Q e_k - S u_k = (G'QG + S)(u_inf - u_k), the input
    # error obeys u_{k+1} - u_inf = H^-1 R (u_k - u_inf), H = G'QG + R + S; with R = rI
    # that matrix is symmetric, so ||u_K - u_inf|| <= (r / lambda_min(H))^K ||u_1 - u_inf||
    # exactly (floating point: 1e-9 relative).
    N, K = 20, 10
    model = dict(_random_models(N))["stable SISO"]
    G = model.lifted()
    q, r, s = 1.0, 0.05, 0.2
    step = NOILCStep(G, q, r, s)
    rng = np.random.default_rng(RNG_SEED)
    e1, u1 = rng.standard_normal(N), rng.standard_normal(N)
    u_inf = np.linalg.solve(q * G.T @ G + s * np.eye(N), q * G.T @ (e1 + G @ u1))
    u, e = u1.copy(), e1.copy()
    for _ in range(K):
        du = step(e, u)
        u, e = u + du, e - G @ du
    rate = r / np.linalg.eigvalsh(noilc_hessian(G, q, r, s)).min()
    d0 = np.linalg.norm(u1 - u_inf)
    assert d0 > 1.0 and rate < 0.25  # measured: 3.5 and 0.2
    assert np.linalg.norm(u - u_inf) <= rate**K * d0 * (1 + 1e-9)
    np.testing.assert_allclose(q * G.T @ e, s * u, atol=2 * rate**K * d0)


def test_noilc_qp_equals_closed_form_when_limits_are_inactive():
    # With every constraint slack the QP and the normal equations have the same unique
    # minimiser (R > 0: strictly convex). Clarabel's default tolerances (1e-8 gap and
    # feasibility) give agreement to about 1e-6 relative.
    N = 25
    model = dict(_random_models(N))["LTV 3 outputs 2 inputs"]
    G = model.lifted()
    q, r, s = np.array([1.0, 2.0, 0.5]), np.array([0.1, 0.05]), np.array([0.01, 0.02])
    rng = np.random.default_rng(RNG_SEED)
    e, u = rng.standard_normal(3 * N), rng.standard_normal(2 * N)
    wide = InputPolytope(np.vstack([np.eye(2), -np.eye(2)]), np.full(4, 1e3))
    du_qp = NOILCQP(model, q, r, s, wide)(e, u)
    du_cf = NOILCStep(G, q, r, s)(e, u)
    np.testing.assert_allclose(du_qp, du_cf, rtol=0, atol=1e-6 * np.abs(du_cf).max())


def test_noilc_qp_respects_car_limits_and_stays_monotone():
    # Constrained NOILC (Amann et al. 1996 with a convex input set; Chu and Owens 2010):
    # with u_k feasible, du = 0 is feasible, so ||e_{k+1}||_Q^2 + ||du||_R^2 <= ||e_k||_Q^2
    # still holds with the exact model. Linear model: the unicycle along the ellipse; the
    # speed limit 1.5 m/s is below the reference's 2 m/s, so limits must bind.
    # Limits hold to Clarabel's feasibility tolerance (1e-8, scaled): 1e-7 here.
    dt = 0.05
    ref = ellipse().sample(time_grid(2 * np.pi, dt))
    model = unicycle_model(ref.state[:-1], ref.inputs[:-1], dt)
    G = model.lifted()
    N = model.n_steps
    kappa = np.tan(np.deg2rad(30.0)) / 0.15
    box = vehicle_polytope(0.0, 1.5, kappa)
    q, r = np.array([1.0, 1.0, 1.0]), np.array([1e-3, 1e-3])
    qp = NOILCQP(model, q, r, None, box)
    qv = np.tile(q, N)
    u = np.tile([1.0, 1.0], N)  # the paper's u_1, feasible
    # exact-model error of u_1: e_1 = e(u_ref) - G (u_1 - u_ref), e(u_ref) = 0
    e = -G @ (u - ref.inputs[:-1].ravel())
    for _ in range(5):
        du = qp(e, u)
        u_next = (u + du).reshape(N, 2)
        assert box.violation(u_next) <= 1e-7
        e_next = e - G @ du
        lhs = e_next @ (qv * e_next) + du @ (np.tile(r, N) * du)
        assert lhs <= (e @ (qv * e)) * (1 + 1e-6)
        u, e = u + du, e_next
    assert u.reshape(N, 2)[:, 0].max() == pytest.approx(1.5, abs=1e-6)  # the limit binds


# ---------------------------------------------------------------------------------------
# The lifted unicycle (eq. 23)


def test_lifted_unicycle_is_the_jacobian_of_the_zoh_plant():
    # G of ilc.lifted is the exact Jacobian of the fixed-step arc plant (sim.robots.kinematic).
    # Central differences with h = 1e-4: truncation ~h^2 = 1e-8 times O(1) third
    # derivatives, round-off ~1e-16/h; 1e-7 absolute covers both. Also equals the generic
    # LTV lifting (same algebra, 1e-14).
    rng = np.random.default_rng(RNG_SEED)
    N, dt = 20, 0.05
    u = np.column_stack([1.0 + 0.3 * rng.standard_normal(N), 2.0 * rng.standard_normal(N)])
    u[7, 1] = 0.0  # straight step: the sinc series branch
    x = np.zeros((N + 1, 3))
    x[0] = [0.3, -0.2, 0.7]
    for j in range(N):
        x[j + 1] = arc_step(x[j], u[j, 0], u[j, 1], dt)
    G = lifted_unicycle(x[:N], u, dt)
    np.testing.assert_allclose(G, unicycle_model(x[:N], u, dt).lifted(), atol=1e-14)

    def outputs(uu):
        xx, out = x[0].copy(), []
        for j in range(N):
            xx = arc_step(xx, uu[j, 0], uu[j, 1], dt)
            out.append(xx)
        return np.ravel(out)

    h = 1e-4
    cols = []
    for i in range(2 * N):
        d = np.zeros(2 * N)
        d[i] = h
        cols.append((outputs(u + d.reshape(N, 2)) - outputs(u - d.reshape(N, 2))) / (2 * h))
    np.testing.assert_allclose(G, np.column_stack(cols), atol=1e-7)


def _reachable_reference(dt: float, S: int):
    """A reference the fixed plant follows exactly: its own trajectory under u_ref."""
    t = np.arange(S) * dt
    u_ref = np.column_stack([1.0 + 0.3 * np.sin(t), 1.2 * np.cos(0.7 * t)])
    x = np.zeros((S, 3))
    for j in range(S - 1):
        x[j + 1] = arc_step(x[j], u_ref[j, 0], u_ref[j, 1], dt)
    return t, x, u_ref


def test_noilc_law_follows_the_lifted_theory_to_second_order():
    # On the fixed plant near a reachable reference, trial k+1 of the law must be the
    # NOILC map of the lifted theory, e_{k+1} = (I - G H^-1 G'Q) e_k with e_k taken at
    # t_1..t_{S-1} (Amann et al. 1996), up to a Taylor remainder O(|delta|^2). That checks
    # the law's sample alignment and the ZOH Jacobian together: halving the perturbation
    # must cut the remainder by about 4 (accept 3..5); a misaligned error or a wrong
    # Jacobian leaves a first-order remainder (ratio about 2).
    dt, S = 0.05, 80
    t, x_ref, u_ref = _reachable_reference(dt, S)
    plant = KinematicPlant(VehicleParams(), PlantParams(control_period=dt, integrator="fixed"))
    q, r = np.ones(3), np.full(2, 1e-2)
    law = NormOptimalLaw(x_ref, u_ref, dt, q=q, r=r)
    G = lifted_unicycle(x_ref[:-1], u_ref[:-1], dt)
    theory = NOILCStep(G, q, r)
    remainders = []
    for scale in (1e-2, 5e-3):
        delta = scale * np.column_stack([np.cos(3 * t), np.sin(2 * t)])
        prev = run_trial(plant, FeedforwardController(t, u_ref + delta), t, x_ref)
        nxt = run_trial(plant, FeedforwardController(t, law.next_input(prev)), t, x_ref)
        e_k = prev.error[1:].ravel()
        predicted = e_k - G @ theory(e_k)
        remainders.append(np.linalg.norm(nxt.error[1:].ravel() - predicted))
        assert np.linalg.norm(nxt.error) < 0.5 * np.linalg.norm(prev.error)
    assert 3.0 < remainders[0] / remainders[1] < 5.0


# ---------------------------------------------------------------------------------------
# Pure pursuit


def test_pure_pursuit_is_exact_on_a_circle():
    # Coulter 1992: kappa = 2 sin(alpha) / l. For a car on a circle of radius R with the
    # tangent heading, any goal point on the circle gives sin(alpha) = l / (2R), so
    # kappa = 1/R exactly (chord geometry; 1e-9 covers the trigonometry). Below the
    # minimum turn radius kappa is clipped to tan(delta_max)/L.
    dt, R, v = 0.02, 1.5, 1.2
    t = np.arange(400) * dt
    phi = v * t / R
    ref = np.column_stack([R * np.sin(phi), R * (1 - np.cos(phi)), phi])
    speed = np.full(len(t), v)
    kmax = np.tan(np.deg2rad(30.0)) / 0.15
    c = PurePursuitController(t, ref, speed, kmax, 0.3, 0.25, 50)
    for j in (0, 37, 200):
        np.testing.assert_allclose(c(t[j], ref[j]), [v, v / R], rtol=1e-9)
    tight = PurePursuitController(t, ref * 0.05, speed, kmax, 0.01, 0.0001, 50)
    x = ref[10] * 0.05
    x[2] = ref[10, 2]
    assert tight(t[10], x)[1] == pytest.approx(v * kmax, rel=1e-12)


# ---------------------------------------------------------------------------------------
# Factory


def _ellipse_setup(dt: float = 0.02):
    t = time_grid(2 * np.pi, dt)
    return t, ellipse().sample(t)


def test_make_law_rejects_unknown_names_keys_and_values():
    _, ref = _ellipse_setup()
    veh = VehicleParams()
    kw = {"reference": ref, "vehicle": veh, "dt": 0.02}
    with pytest.raises(JetracerError, match="'ilqr' is unknown"):
        make_law("ilqr", **kw)
    with pytest.raises(JetracerError, match="'gamma_d' is not an option of law 'p'"):
        make_law("p", **kw, options={"gamma_d": [[0, 0, 0], [0, 0, 0]]})
    with pytest.raises(JetracerError, match="gamma_p for law 'pd' must be a 2x3"):
        make_law("pd", **kw, options={"gamma_p": [1, 2, 3]})
    with pytest.raises(JetracerError, match="r for law 'noilc' must be 2 numbers"):
        make_law("noilc", **kw, options={"r": 0.1})
    with pytest.raises(JetracerError, match="r must be > 0"):
        make_law("noilc", **kw, options={"r": [0.1, 0.0]})
    with pytest.raises(JetracerError, match="limits for law 'noilc' must be true or false"):
        make_law("noilc", **kw, options={"limits": "yes"})
    with pytest.raises(JetracerError, match="lookahead_min for law 'feedback'"):
        make_law("feedback", **kw, options={"lookahead_min": -1.0})
    with pytest.raises(JetracerError, match="needs a gain schedule"):
        make_law("dlrp", **kw)
    with pytest.raises(JetracerError, match="sampled every 0.02 s but the trial period is 0.05"):
        make_law("noilc", reference=ref, vehicle=veh, dt=0.05)


# ---------------------------------------------------------------------------------------
# Kinematic smoke on the paper's ellipse (Sec. 5.1): u_1 = [1, 1], 0.02 s, exact ZOH arcs.

N_TRIALS = 30
# Every smoke run is deterministic (fixed-step arcs, BLAS on one thread). Changing u_1 by
# 1e-12 relative moves every trial's rms_error by at most 4.5e-11 relative (measured for
# pd, noilc, p and feedback), so platform float noise (~1e-12 relative per operation)
# stays far below NOISE; any change of a law's algebra moves the values by many digits.
NOISE = 1e-8


def _run(name: str, options: dict | None = None, n_trials: int = N_TRIALS, limits=False):
    t, ref = _ellipse_setup()
    veh = VehicleParams()
    plant = KinematicPlant(veh, PlantParams(integrator="fixed", limits=limits))
    sched = GainSchedule(*paper_quadrant_gains())
    law = make_law(name, schedule=sched, reference=ref, vehicle=veh, dt=0.02, options=options)
    assert law.name == name
    res = run_experiment(plant, law, t, ref.state, np.ones((len(t), 2)), n_trials)
    return res, np.array([m["rms_error"] for m in res.metrics])


@pytest.fixture(scope="module")
def feedback_run():
    return _run("feedback")


@pytest.fixture(scope="module")
def noilc_run():
    return _run("noilc")


# Trial 1 of every law is u_1 = [1, 1] (the unit circle against the ellipse), the same for
# all: 1.2462 (tests/test_experiment.py pins it against the reference).
RMS_1 = 1.2462038245197207


def test_smoke_pd_converges_on_the_ellipse(feedback_run):
    # D-type on the relative-degree-one channels (Arimoto): measured rms_error 1.2462
    # (trial 1), 1.4774e-3 (10), 6.9171e-5 (30), pinned to NOISE; a wrong sign or lead
    # diverges, a changed gain moves trial 10 by digits.
    res, rms = _run("pd")
    assert rms[0] == pytest.approx(RMS_1, rel=NOISE)
    assert rms[9] == pytest.approx(1.477363661428702e-3, rel=NOISE)
    assert rms[29] == pytest.approx(6.91706168927507e-5, rel=NOISE)
    assert np.all(np.diff(rms[:15]) < 0)  # monotone until the numerical floor (~7e-5)
    assert rms[29] < feedback_run[1][29]
    assert res.status == "converged"


def test_smoke_p_stalls_but_reduces_the_error_on_the_ellipse():
    # P-type on integrator channels has learning transients (test above): on the car the
    # default "p" law is not monotone and only slowly reduces the error. Measured rms:
    # 1.2462 (1), 1.3880 (10), 0.55380 (30); the peak, 1.152x trial 1, at trial 9. Pinned
    # to NOISE: the growth before the decay is what theory predicts (rho < 1 but
    # ||I - G L|| > 1), so a peak above trial 1 must be there, and the net reduction too.
    _, rms = _run("p")
    assert np.argmax(rms) == 8
    assert rms.max() / rms[0] == pytest.approx(1.1519988100226377, rel=NOISE)
    assert rms[9] == pytest.approx(1.3880318426547962, rel=NOISE)
    assert rms[29] == pytest.approx(0.5537958520513956, rel=NOISE)


def test_smoke_p_with_current_trial_feedback_converges():
    # Current-trial feedback on x_{k+1} - x_k (the paper's K1 form) makes the trial map
    # of P-type well damped. Measured rms: 1.2462 (1), 0.081826 (10), 3.6906e-3 (30),
    # pinned to NOISE.
    _, rms = _run("p", {"gamma_p": [[1, 0, 0], [0, 1, 1]], "feedback": [[-2, 0, 0], [0, -4, -4]]})
    assert rms[9] == pytest.approx(0.08182622592237122, rel=NOISE)
    assert rms[29] == pytest.approx(3.690595033692107e-3, rel=NOISE)


def test_smoke_noilc_converges_on_the_ellipse(feedback_run, noilc_run):
    # NOILC with the model linearised along the reference: monotone in theory for an exact
    # model; the car's trial 1 is far off (a unit circle vs the ellipse), yet the model
    # direction is good enough. Measured rms: 1.2462 (1), 0.097184 (2), 7.8350e-5 (10),
    # 2.7943e-5 (30), pinned to NOISE.
    res, rms = noilc_run
    assert rms[1] == pytest.approx(0.09718385428384128, rel=NOISE)
    assert rms[9] == pytest.approx(7.834980752321638e-5, rel=NOISE)
    assert rms[29] == pytest.approx(2.794257708450013e-5, rel=NOISE)
    assert np.all(np.diff(rms) < 0)
    assert rms[29] < feedback_run[1][29]
    assert res.status == "converged"


def test_smoke_noilc_newton_and_qp_variants(noilc_run):
    # The QP with the car's limits on a car with limits: the limits are inactive at every
    # optimum on this ellipse (the speed peaks at 2.0 m/s < v_max), and with every
    # constraint slack the QP and the normal equations have the same unique minimiser
    # (R > 0), so the QP run must be the closed-form NOILC run trial by trial, to Clarabel's
    # tolerances (1e-8 gap and feasibility): measured within 4e-11 relative at trial 2,
    # 3e-8 at trial 5 (each trial's QP error adds to the next), so 1e-6. Its inputs respect
    # the limits to Clarabel's feasibility (1e-7).
    res, rms = _run("noilc", {"limits": True}, n_trials=5, limits=True)
    np.testing.assert_allclose(rms, noilc_run[1][:5], rtol=1e-6)
    veh = VehicleParams()
    box = vehicle_polytope(veh.v_min, veh.v_max, np.tan(veh.delta_max) / veh.wheelbase)
    for trial in res.trials[1:]:
        assert box.violation(trial.input) <= 1e-7
    # linearize="previous" (a Newton-type step about the last trial): measured rms 1.2462,
    # 0.090581, 2.7766e-3, 4.0687e-4, 2.6561e-4 at trials 1-5, pinned to NOISE (no solver
    # inside: normal equations). Trial 2 differs from the reference-linearised step's
    # 0.09718: the model is the circle's, not the ellipse's.
    _, rms = _run("noilc", {"linearize": "previous"}, n_trials=5)
    np.testing.assert_allclose(
        rms[1:],
        [0.09058136006275831, 2.7765692613537975e-3, 4.068713960556782e-4, 2.656063702289261e-4],
        rtol=NOISE,
    )


def test_smoke_feedback_is_the_same_every_trial(feedback_run):
    # No learning: the same deterministic tracker each trial gives the same error to the
    # last bit. Pure pursuit has no steady-state error on a circle (test above); on the
    # ellipse it lags where the curvature changes, and v = v_ref(t) leaves along-track
    # drift uncorrected. Measured rms 0.016651 m, pinned to NOISE.
    res, rms = feedback_run
    assert np.all(rms == rms[0])
    assert rms[0] == pytest.approx(0.016651076759044647, rel=NOISE)
    assert res.status == "stalled"


def test_noilc_is_bit_identical_for_any_blas_thread_count():
    # A threaded GEMM / Cholesky sums in a thread-count-dependent order (the update moved by
    # ~1e-11 between 1 and 2 threads); the law pins BLAS to one thread, so the same seed
    # gives the same bits on any machine.
    from conftest import run_scenario
    from threadpoolctl import threadpool_limits

    runs = []
    for threads in (1, 4):
        with threadpool_limits(limits=threads, user_api="blas"):
            _, result = run_scenario("ellipse", {"ilc.law": "noilc", "ilc.trials": 2})
        runs.append(result.trials[-1].input)
    np.testing.assert_array_equal(runs[0], runs[1])
