"""LMI synthesis (ilc.lmi): Lemma 2 (eq. 17-18), Lemma 3 (slack form), margins, facial
reduction, infeasibility, and the numpy re-check of every returned point."""

import numpy as np
import pytest
from lmi_rebuild import eq17, lemma3_psi, rel_max_eig

from ilc.certificate import certify_process, frequency_test
from ilc.errors import JetracerError
from ilc.lmi import (
    CHECK_TOL,
    MARGIN_TOL,
    DLRPPlant,
    ilc_vertices,
    synthesize,
)


def _random_dlrp(seed: int, n: int = 3, m: int = 2, p: int = 2, vertices: int = 2):
    """A nominal random controlled DLRP and `vertices` perturbations of it (spread 0.2)."""
    rng = np.random.default_rng(seed)
    base = {
        "A": 0.7 * rng.standard_normal((n, n)),
        "B": rng.standard_normal((n, m)),
        "B0": 0.5 * rng.standard_normal((n, p)),
        "C": 0.5 * rng.standard_normal((p, n)),
        "D": rng.standard_normal((p, m)),
        "D0": 0.5 * rng.standard_normal((p, p)),
    }
    return [
        DLRPPlant(**{k: v + 0.2 * rng.standard_normal(v.shape) for k, v in base.items()})
        for _ in range(vertices)
    ]


def _lemma3_dual_lyapunov(v: DLRPPlant, K1, K2, Y, Z) -> np.ndarray:
    """[[A_c Y + Y A_c' + B0_c Z B0_c', Y C_c' + B0_c Z D0_c'], [*, D0_c Z D0_c' - Z]]: the
    projection of Lemma 3's Psi onto ker U' (ilc.lmi docstring); must be < 0."""
    d = v.closed_loop(K1, K2)
    top = np.hstack([d.A @ Y + Y @ d.A.T + d.B0 @ Z @ d.B0.T, Y @ d.C.T + d.B0 @ Z @ d.D0.T])
    bot = np.hstack([(Y @ d.C.T + d.B0 @ Z @ d.D0.T).T, d.D0 @ Z @ d.D0.T - Z])
    return np.vstack([top, bot])


def test_random_dlrps_lemma3_feasible_where_lemma2_is_and_gains_pass_lemma1():
    # docs/theory.md §4: on random general DLRPs the Lemma 3 form and Lemma 2 were feasible
    # for the same cases and every gain pair passed the frequency test. Here: 16 seeded
    # DLRPs (3 states, 2 inputs, 2 outputs, 2 vertices). Every strictly feasible design of
    # either lemma must pass Lemma 1 at every vertex (independent test), and Lemma 3 must
    # be strictly feasible wherever Lemma 2 is.
    n_feasible2 = 0
    for seed in range(16):
        vs = _random_dlrp(seed)
        results = {}
        for lemma in (2, 3):
            try:
                results[lemma] = synthesize(vs, lemma=lemma)
            except JetracerError as exc:
                assert "infeasible" in str(exc) or "no solution" in str(exc)
        r2, r3 = results.get(2), results.get(3)
        if r2 is not None and r2.strictly_feasible:
            n_feasible2 += 1
            assert r3 is not None and r3.strictly_feasible, f"seed {seed}"
        for r in (r2, r3):
            if r is None or not r.strictly_feasible:
                continue
            assert r.lmi_max_eig < 0.0
            for v in vs:
                f = frequency_test(v.closed_loop(r.K1, r.K2))
                assert f.passes, f"seed {seed}, lemma {r.lemma}: {f}"
            if r.lemma == 3:
                for j, v in enumerate(vs):
                    L = _lemma3_dual_lyapunov(
                        v, r.K1, r.K2, r.lyapunov[f"Y{j}"], r.lyapunov[f"Z{j}"]
                    )
                    assert np.linalg.eigvalsh((L + L.T) / 2).max() < 0.0
    # the test is not vacuous: about half of such random DLRPs are feasible (8 of 16 here)
    assert n_feasible2 >= 5


def test_returned_point_passes_numpy_recheck():
    # docs/theory.md §11: 'optimal' is not proof. Recompute LMI (17) and Lemma 3's matrix
    # from the returned variables with the independent numpy rebuild of docs/theory.md §4
    # (tests/lmi_rebuild.py; not ilc.lmi's own lemma2_matrix / lemma3_matrix): <= 0 to the
    # solver's accuracy (1e-8 relative), and the largest eigenvalue the synthesis reports.
    # An ILC process (eq. 7-13) with At != 0 and Ct (2 x 3) != I, rank Ct Bt = p = 2.
    rng = np.random.default_rng(3)
    vs = [
        (
            0.5 * rng.standard_normal((3, 3)),
            rng.standard_normal((3, 2)),
            rng.standard_normal((2, 3)),
        )
    ]
    r = synthesize([DLRPPlant.from_ilc(*v) for v in vs], lemma=2)
    d = r.lyapunov
    tops = [rel_max_eig(eq17(*v, d["Y"], d["Z"], d["N"], d["M"])) for v in vs]
    assert max(tops) <= 1e-8
    assert abs(max(tops) - r.lmi_max_eig) <= 1e-13
    np.testing.assert_allclose(r.K1, d["N"] @ np.linalg.inv(d["Y"]), atol=1e-12)
    np.testing.assert_allclose(r.K2, d["M"] @ np.linalg.inv(d["Z"]), atol=1e-12)
    r3 = synthesize([DLRPPlant.from_ilc(*v) for v in vs], lemma=3)
    d3 = r3.lyapunov
    tops = [
        rel_max_eig(
            lemma3_psi(*v, d3[f"Y{j}"], d3[f"Z{j}"], d3["GY"], d3["GZ"], d3["N"], d3["M"], r3.eps)
        )
        for j, v in enumerate(vs)
    ]
    assert max(tops) <= 1e-8
    assert abs(max(tops) - r3.lmi_max_eig) <= 1e-13
    # the recheck can fail: the same point learning away from the reference (M -> -M)
    assert rel_max_eig(eq17(*vs[0], d["Y"], d["Z"], d["N"], -d["M"])) > 1e-4


@pytest.mark.parametrize("lemma", [2, 3])
def test_paper_plant_margin_is_zero_and_gains_are_nonstrict(lemma):
    # docs/theory.md §5 items 1-2: for At = 0, Bt = B(th), Ct = I the strict LMI is infeasible (best
    # margin 0); the design returns the non-strict gains, flagged, and they satisfy the
    # LMI to CHECK_TOL (relative) and strictly on the reduced face.
    r = synthesize(ilc_vertices([np.pi / 4]), lemma=lemma)
    assert abs(r.margin) <= MARGIN_TOL and not r.strictly_feasible
    assert r.face_margin > 0.1
    # one vertex: 3 standstill directions + the heading normal [0; w; w] (ilc.lmi docstring)
    assert r.removed_dims == (4,)
    assert r.lmi_max_eig <= CHECK_TOL and r.face_max_eig < 0.0
    assert np.abs(r.K2).max() > 0.1  # never silently zeros


def test_full_rank_ilc_process_is_still_only_nonstrictly_feasible():
    # Beyond docs/theory.md §5: even where the rank condition holds (rank Ct Bt = p), the ILC
    # process (13) has the p-dimensional standstill subspace, so the margin is 0 and exactly p
    # directions are removed; the analytic centre then learns dead-beat (rho(D0) ~ 0).
    rng = np.random.default_rng(0)
    At, Bt, Ct = (rng.standard_normal((3, 3)) for _ in range(3))
    r = synthesize([DLRPPlant.from_ilc(At, Bt, Ct)], lemma=2)
    assert abs(r.margin) <= MARGIN_TOL and r.removed_dims == (3,)
    c = certify_process(r.K1, r.K2, At, Bt, Ct, lyapunov=False)
    assert c.rank_condition
    # Dead-beat by hand: the trial-to-trial error map of the process is I - Ct Bt K2, which
    # is 0 for K2 = (Ct Bt)^-1. The analytic centre stops at Clarabel's tolerances (1e-8
    # gap), about 1e-7 from that point: measured rho 1.48e-7, K2 Ct Bt - I at most 1.3e-6
    # entrywise; bounds 2x those (a gain off by 1e-5 relative, e.g. one more digit of
    # solver error, fails them).
    assert c.rho_learning < 3e-7
    np.testing.assert_allclose(r.K2 @ Ct @ Bt, np.eye(3), rtol=0, atol=3e-6)
    np.testing.assert_allclose(c.frequency.G0, np.eye(3), atol=1e-9)


@pytest.mark.parametrize("lemma", [2, 3])
def test_unstable_uncontrollable_mode_is_infeasible(lemma):
    # x1' = x1 with no input: no K1 makes A + B K1 Hurwitz, so no Lyapunov certificate
    # exists (v' L v = 2 Y11 > 0 for v = e1 forces Y11 = 0). Must raise, never return zeros.
    A = np.diag([1.0, -1.0, -1.0])
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    v = DLRPPlant(
        A, B, 0.1 * np.ones((3, 2)), 0.3 * np.ones((2, 3)), np.eye(2)[:, :2] * 0.5, 0.2 * np.eye(2)
    )
    with pytest.raises(JetracerError, match="infeasible|no solution"):
        synthesize([v], lemma=lemma)


def test_deterministic():
    vs = ilc_vertices([0.3, 1.1])
    a, b = synthesize(vs, lemma=2), synthesize(vs, lemma=2)
    assert np.array_equal(a.K1, b.K1) and np.array_equal(a.K2, b.K2)


def test_bad_arguments():
    with pytest.raises(JetracerError, match="lemma must be 2 or 3"):
        synthesize(ilc_vertices([0.0]), lemma=4)
    with pytest.raises(JetracerError, match="at least one vertex"):
        synthesize([], lemma=2)
    with pytest.raises(JetracerError, match="eps must be a positive"):
        synthesize(ilc_vertices([0.0]), lemma=3, eps=-1.0)
    with pytest.raises(JetracerError, match="not installed"):
        synthesize(ilc_vertices([0.0]), solver="NO_SUCH_SOLVER")
    v1, v2 = ilc_vertices([0.0])[0], _random_dlrp(0)[0]
    with pytest.raises(JetracerError, match="same dimensions"):
        synthesize([v1, v2])
