"""Independent rechecks of the LMI design (issue 28, item 3).

LMI (17) of Lemma 2 and the extended LMI of Lemma 3 are rebuilt block by block in numpy
from docs/theory.md §3-§4 (tests/lmi_rebuild.py; the paper's eqs. 13 and 17-20), for ILC
processes with At != 0 and Ct != I, and the points the synthesis returns (ilc.lmi.synthesize,
ilc.design.design_gains) are re-checked against that rebuild, not against the synthesis'
own matrix builders:

- the rebuild is first checked against the theory it is written from (the congruence of
  eq. 17 with the standard DLRP Lyapunov matrix, the projection of Lemma 3 onto the dual
  Lyapunov matrix, the standstill kernels of docs/theory.md §5 item 6), on random matrices;
- then every returned point must make the rebuilt matrices negative semidefinite to the
  solver's tolerance, with the largest eigenvalue the synthesis reports (`lmi_max_eig`)
  and, off the standstills, the one it reports on its face (`face_max_eig`);
- a perturbed certificate must fail the same check (so the check can fail).
"""

import warnings

import cvxpy as cp
import numpy as np
import pytest
from lmi_rebuild import (
    ClosedLoop,
    closed_loop_13,
    dlrp_lyapunov,
    dual_lyapunov,
    eq17,
    eq17_kernel,
    lemma3_kernel,
    lemma3_projector,
    lemma3_psi,
    max_weighted_gain,
    rel_max_eig,
    rel_max_eig_off,
)

from ilc.design import design_gains
from ilc.errors import JetracerError
from ilc.lmi import DLRPPlant, synthesize
from ilc.model import b_matrix
from ilc.objective import DesignObjective

#: accuracy of the SDP solver (Clarabel's default feasibility and gap tolerances, 1e-8): a
#: returned point may violate a non-strict LMI by this much, relative to its largest entry.
SOLVER_TOL = 1e-8
#: eigenvalues of matrices with entries of order one agree to rounding (~1e-15) when the
#: same matrix is built twice; 1e-13 allows for a different order of the sums.
ROUNDING = 1e-13
#: a matrix that is negative semidefinite up to SOLVER_TOL can map a unit vector v with
#: v' L v = 0 to |L v| up to sqrt(SOLVER_TOL |L|): the kernel residual allowed, relative.
KERNEL_TOL = np.sqrt(SOLVER_TOL)
#: frequencies (rad/s) of the gain check |G(i w)|_P <= 1 (both signs; 0 left out: A_c may
#: be singular there, docs/theory.md §5 item 1).
OMEGAS = np.r_[-np.logspace(-3, 3, 61)[::-1], np.logspace(-3, 3, 61)]


def _random_case(seed: int, p: int):
    """At, Bt (3 x 2 or 3 x 3 for p = 3), Ct (p x 3) drawn with numpy's seeded generator."""
    rng = np.random.default_rng(seed)
    m = 2 if p == 2 else 3
    return (
        0.5 * rng.standard_normal((3, 3)),
        rng.standard_normal((3, m)),
        rng.standard_normal((p, 3)),
    )


# Processes with At != 0 and Ct != I. Each is an ILC process of eq. (7)-(13) (docs/theory.md
# §3) with rank Ct Bt = p, so that (17) is feasible (non-strictly: §5 item 6); the last is the
# paper's car with a damped state and a non-identity output map.
CASES = {
    "random_p2": [_random_case(3, 2)],  # Ct 2 x 3: not square
    "random_p3": [_random_case(0, 3)],  # At, Bt, Ct all full 3 x 3
    "damped_car": [
        (np.diag([-0.2, -0.2, -0.1]), b_matrix(0.3), np.array([[1, 0, 0], [0, 1, 0.3]]))
    ],
}


def _vertex_matrix(lemma, d, eps, j, At, Bt, Ct):
    """The rebuilt matrix at vertex j for the LMI variables d of lemma 2 or 3."""
    if lemma == 2:
        return eq17(At, Bt, Ct, d["Y"], d["Z"], d["N"], d["M"])
    Y, Z = d[f"Y{j}"], d[f"Z{j}"]
    return lemma3_psi(At, Bt, Ct, Y, Z, d["GY"], d["GZ"], d["N"], d["M"], eps)


# -- the rebuild against the theory it is written from (no solver) -----------------------


@pytest.mark.parametrize("seed", range(5))
def test_eq17_is_the_dlrp_lyapunov_condition_after_congruence(seed):
    # docs/theory.md §4, Lemma 2: (17) is the standard DLRP Lyapunov condition with
    # Y = P1^-1, Z = P2^-1, N = K1 Y, M = K2 Z. Its Schur complement w.r.t. the (3,3) block
    # -Z must be diag(Y, Z) Q diag(Y, Z), Q the Lyapunov matrix of the closed loop (13).
    rng = np.random.default_rng(seed)
    At, Bt, Ct = _random_case(seed, 2)
    K1, K2 = rng.standard_normal((2, 3)), rng.standard_normal((2, 2))
    R = rng.standard_normal((3, 3))
    Y = R @ R.T + 0.1 * np.eye(3)
    R = rng.standard_normal((2, 2))
    Z = R @ R.T + 0.1 * np.eye(2)
    L = eq17(At, Bt, Ct, Y, Z, K1 @ Y, K2 @ Z)
    np.testing.assert_allclose(L, L.T, rtol=0, atol=1e-15 * np.abs(L).max())  # symmetric
    k = 5  # n + p
    S = L[:k, :k] + L[:k, k:] @ np.linalg.solve(Z, L[k:, :k])  # complement of -Z
    D = np.block([[Y, np.zeros((3, 2))], [np.zeros((2, 3)), Z]])
    Q = dlrp_lyapunov(closed_loop_13(At, Bt, Ct, K1, K2), np.linalg.inv(Y), np.linalg.inv(Z))
    np.testing.assert_allclose(S, D @ Q @ D, rtol=0, atol=1e-12 * np.abs(S).max())
    # the standstill directions of §5 item 6 are isotropic for (17) at every point
    V = eq17_kernel(closed_loop_13(At, Bt, Ct, K1, K2), Y, Z)
    assert V.shape[1] == 2  # p of them: [A_c, B0_c] has full row rank here
    np.testing.assert_allclose(
        V.T @ L @ V, 0.0, atol=1e-12 * np.abs(L).max() * np.abs(V).max() ** 2
    )


@pytest.mark.parametrize("seed", range(5))
def test_lemma3_projects_onto_the_dual_lyapunov_condition(seed):
    # docs/theory.md §4, Lemma 3: Psi = Psi0 + sym(U G V'); the basis W of ker U' gives
    # W' Psi W = the Lyapunov matrix of the dual process (A_c', C_c', B0_c', D0_c'), with
    # K1 = N G_Y^-1, K2 = M G_Z^-1, whatever Y, Z, G_Y, G_Z, eps.
    rng = np.random.default_rng(100 + seed)
    At, Bt, Ct = _random_case(seed, 2)
    GY, GZ = (
        rng.standard_normal((3, 3)) + 2 * np.eye(3),
        rng.standard_normal((2, 2)) + 2 * np.eye(2),
    )
    N, M = rng.standard_normal((2, 3)), rng.standard_normal((2, 2))
    R = rng.standard_normal((3, 3))
    Y = R @ R.T
    R = rng.standard_normal((2, 2))
    Z = R @ R.T
    eps = float(rng.uniform(0.1, 10.0))
    P = lemma3_psi(At, Bt, Ct, Y, Z, GY, GZ, N, M, eps)
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-14 * np.abs(P).max())
    c = closed_loop_13(At, Bt, Ct, N @ np.linalg.inv(GY), M @ np.linalg.inv(GZ))
    W = lemma3_projector(c)
    R = dual_lyapunov(c, Y, Z)
    np.testing.assert_allclose(W.T @ P @ W, R, rtol=0, atol=1e-11 * np.abs(R).max())
    # (Ct' e, e, 0, e) = W (Ct' e, e): the dual standstills, isotropic at every point (§5 item 6)
    V = lemma3_kernel(Ct)
    np.testing.assert_allclose(V.T @ P @ V, 0.0, atol=1e-12 * np.abs(P).max())


# -- the synthesis' points against the rebuild -------------------------------------------


@pytest.mark.parametrize("lemma", [2, 3])
@pytest.mark.parametrize("case", list(CASES))
def test_returned_point_satisfies_the_rebuilt_lmi(case, lemma):
    vertices = CASES[case]
    r = synthesize([DLRPPlant.from_ilc(*v) for v in vertices], lemma=lemma)
    d = r.lyapunov
    p = vertices[0][2].shape[0]
    # the gains are the ones the LMI variables give (eq. 18 / eq. 20)
    GY, GZ = (d["Y"], d["Z"]) if lemma == 2 else (d["GY"], d["GZ"])
    np.testing.assert_allclose(r.K1 @ GY, d["N"], rtol=0, atol=1e-12 * np.abs(d["N"]).max())
    np.testing.assert_allclose(r.K2 @ GZ, d["M"], rtol=0, atol=1e-12 * np.abs(d["M"]).max())
    worst, worst_off = -np.inf, -np.inf
    for j, (At, Bt, Ct) in enumerate(vertices):
        Y, Z = (d["Y"], d["Z"]) if lemma == 2 else (d[f"Y{j}"], d[f"Z{j}"])
        assert np.linalg.eigvalsh(Y).min() > 0 and np.linalg.eigvalsh(Z).min() > 0
        L = _vertex_matrix(lemma, r.lyapunov, r.eps, j, At, Bt, Ct)
        c = closed_loop_13(At, Bt, Ct, r.K1, r.K2)
        V = eq17_kernel(c, Y, Z) if lemma == 2 else lemma3_kernel(Ct)
        assert V.shape[1] == p
        # negative semidefinite to the solver's accuracy ...
        top = rel_max_eig(L)
        assert top <= SOLVER_TOL
        # ... singular exactly on the standstills of §5 item 6 (their count is what the synthesis
        # removed by facial reduction) and negative definite off them
        Vn = V / np.linalg.norm(V, axis=0)
        assert np.abs(L @ Vn).max() <= KERNEL_TOL * np.abs(L).max()  # 2.7e-7 measured
        assert r.removed_dims[j] == p
        off = rel_max_eig_off(L, V)
        assert off < -1e-5
        worst, worst_off = max(worst, top), max(worst_off, off)
        if lemma == 2:
            # a consequence (Lemma 1's frequency test, non-strict): |G(iw)|_{Z^-1} <= 1
            g = max_weighted_gain(c, np.linalg.inv(Z), OMEGAS)
        else:
            assert np.linalg.eigvalsh(GY + GY.T).min() > 0  # block (3,3) of Psi
            assert np.linalg.eigvalsh(GZ + GZ.T - Z).min() > 0  # block (4,4)
            dual = ClosedLoop(c.A.T, c.C.T, c.B0.T, c.D0.T)  # its transfer matrix is G'
            g = max_weighted_gain(dual, Z, OMEGAS)
        assert g <= 1.0 + 1e-6
    # the synthesis reports the same numbers as the rebuild
    assert abs(worst - r.lmi_max_eig) <= ROUNDING
    assert worst_off == pytest.approx(r.face_max_eig, rel=1e-9)


def _check(lemma, d, eps, vertices) -> bool:
    """The recheck as a verdict: every rebuilt vertex matrix <= SOLVER_TOL (relative)."""
    return all(
        rel_max_eig(_vertex_matrix(lemma, d, eps, j, *v)) <= SOLVER_TOL
        for j, v in enumerate(vertices)
    )


@pytest.mark.parametrize("lemma", [2, 3])
def test_perturbed_certificate_fails_the_recheck(lemma):
    # The check can fail: the returned certificate passes it; the same with N moved by
    # 1e-2 of its size (a seeded direction), or with M -> -M (learning away from the
    # reference, K2 -> -K2), fails it clearly.
    vertices = CASES["random_p2"]
    r = synthesize([DLRPPlant.from_ilc(*v) for v in vertices], lemma=lemma)
    d = r.lyapunov
    assert _check(lemma, d, r.eps, vertices)
    rng = np.random.default_rng(1)
    E = rng.standard_normal(d["N"].shape)
    bad_n = {**d, "N": d["N"] + 1e-2 * np.abs(d["N"]).max() * E / np.abs(E).max()}
    bad_m = {**d, "M": -d["M"]}
    for bad in (bad_n, bad_m):
        assert not _check(lemma, bad, r.eps, vertices)
        assert rel_max_eig(_vertex_matrix(lemma, bad, r.eps, 0, *vertices[0])) > 100 * SOLVER_TOL


def test_paper_plant_polytope_with_scaled_output_is_singular_on_more_than_standstills():
    # At = 0, Ct = diag(1, 2, 0.5) != I, two headings: rank Ct Bt = 2 < 3, so beyond the 3
    # standstills per vertex (§5 item 6) the heading normal (the unlearnable direction, §5 item
    # 1) and, with two distinct vertices, the heading direction are singular (5 in all,
    # ilc.lmi docstring); the rebuilt (17) must still be <= 0 with the standstills in its
    # kernel, and have exactly the removed number of zero eigenvalues.
    Ct = np.diag([1.0, 2.0, 0.5])
    vertices = [(np.zeros((3, 3)), b_matrix(th), Ct) for th in (np.pi / 4, 3 * np.pi / 4)]
    # Lemma 3 at eps = 1 only (the first of ilc.lmi.EPS_GRID, the one its search picks
    # here): the search over all five costs ~5 s for this polytope.
    for lemma, eps in ((2, None), (3, 1.0)):
        r = synthesize([DLRPPlant.from_ilc(*v) for v in vertices], lemma=lemma, eps=eps)
        assert r.removed_dims == (5, 5)
        worst = -np.inf
        for j, v in enumerate(vertices):
            L = _vertex_matrix(lemma, r.lyapunov, r.eps, j, *v)
            top = rel_max_eig(L)
            assert top <= SOLVER_TOL
            worst = max(worst, top)
            Y, Z = (r.lyapunov["Y"], r.lyapunov["Z"]) if lemma == 2 else (None, None)
            V = (
                eq17_kernel(closed_loop_13(*v, r.K1, r.K2), Y, Z)
                if lemma == 2
                else lemma3_kernel(Ct)
            )
            Vn = V / np.linalg.norm(V, axis=0)
            assert np.abs(L @ Vn).max() <= KERNEL_TOL * np.abs(L).max()  # 5.9e-6 measured
            ev = np.linalg.eigvalsh((L + L.T) / 2) / np.abs(L).max()
            # five within 8e-10 of 0, the next at -0.31 (both lemmas, measured)
            assert int(np.sum(ev > -1e-7)) == 5, ev
        assert abs(worst - r.lmi_max_eig) <= ROUNDING


def _independent_y_margin(vertices, bound: float = 10.0) -> float:
    """max t with t I <= Y <= I, t I <= Z <= I and (17) <= 0 at every vertex, |(N, M)| <=
    bound: an SDP written here from docs/theory.md §4 (cvxpy, Clarabel)."""
    n, m, p = vertices[0][0].shape[0], vertices[0][1].shape[1], vertices[0][2].shape[0]
    Y = cp.Variable((n, n), symmetric=True)
    Z = cp.Variable((p, p), symmetric=True)
    N, M, t = cp.Variable((m, n)), cp.Variable((m, p)), cp.Variable()
    cons = [Y >> t * np.eye(n), Z >> t * np.eye(p), Y << np.eye(n), Z << np.eye(p)]
    cons.append(cp.norm(cp.hstack([cp.vec(N, order="F"), cp.vec(M, order="F")])) <= bound)
    for At, Bt, Ct in vertices:
        c31 = -(Ct @ At @ Y + Ct @ Bt @ N)
        c32 = Z - Ct @ Bt @ M
        L = cp.bmat(
            [
                [Y @ At.T + At @ Y + N.T @ Bt.T + Bt @ N, Bt @ M, c31.T],
                [M.T @ Bt.T, -Z, c32.T],
                [c31, c32, -Z],
            ]
        )
        cons.append((L + L.T) / 2 << 0)
    prob = cp.Problem(cp.Maximize(t), cons)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prob.solve(solver="CLARABEL")
    assert prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
    return float(t.value)


def test_rank_deficient_process_with_state_dynamics_has_no_certificate():
    # At = -diag(0.5, 1, 2) != 0, Ct = diag(1, 2, 0.5), Bt = B(pi/3): rank Ct Bt = 2 < p = 3.
    # The synthesis refuses it (every solution of (17) has a singular Y); an SDP written
    # here independently agrees: the best t with Y, Z >= t I is 0 (8.9e-11 measured; below
    # 2.3e-9 for norm bounds 10 to 1e4 and with SCS too). The same SDP on a damped process
    # with rank Ct Bt = p (CASES["damped_car"], feasible above) gives t = 0.0196: it can
    # tell the two apart.
    vertices = [(-np.diag([0.5, 1.0, 2.0]), b_matrix(np.pi / 3), np.diag([1.0, 2.0, 0.5]))]
    for lemma in (2, 3):
        with pytest.raises(JetracerError, match="singular Y"):
            synthesize([DLRPPlant.from_ilc(*v) for v in vertices], lemma=lemma)
    assert _independent_y_margin(vertices) < 1e-6  # ilc.lmi.MARGIN_TOL, "not strictly positive"
    assert _independent_y_margin(CASES["damped_car"]) > 1e-3


def test_designed_gains_recheck_against_rebuilt_eq17():
    # ilc.design with the design objective (docs/design_objective.md): the gains are sized
    # by the objective and then re-checked against Lemma 2 with the gains fixed (N = K1 Y,
    # M = K2 Z; GainCheck). Rebuild (17) at each sector's vertex (the paper's plant, At = 0,
    # Ct = I, eq. 26-27) from the returned Y, Z and gains: <= 0 to the solver's accuracy,
    # the largest eigenvalue the design reports, and Y, Z >= t I with its reported t.
    design = design_gains(4, objective=DesignObjective(duration=28.0, period=0.06), certify=False)
    for sec in design.sectors:
        chk = sec.gain_check
        assert chk is not None and chk.holds
        worst = -np.inf
        for th in sec.vertices:
            L = eq17(
                np.zeros((3, 3)),
                b_matrix(th),
                np.eye(3),
                chk.Y,
                chk.Z,
                sec.K1 @ chk.Y,
                sec.K2 @ chk.Z,
            )
            worst = max(worst, rel_max_eig(L))
        assert worst <= SOLVER_TOL  # 5.7e-9 at most measured
        assert abs(worst - chk.max_eig) <= ROUNDING
        for P in (chk.Y, chk.Z):
            w = np.linalg.eigvalsh(P)
            assert w.min() >= chk.t - SOLVER_TOL and w.max() <= 1.0 + SOLVER_TOL
        # the recheck can fail: the designed K2 with its sign flipped
        L = eq17(
            np.zeros((3, 3)),
            b_matrix(sec.vertices[0]),
            np.eye(3),
            chk.Y,
            chk.Z,
            sec.K1 @ chk.Y,
            -sec.K2 @ chk.Z,
        )
        assert rel_max_eig(L) > 100 * SOLVER_TOL
