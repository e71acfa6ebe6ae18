"""Independent certificates (ilc.certificate) against hand-computed values.

For the paper's plant, A_c = B(th) K1 and D0 = I - B(th) K2 with C = I (eq. 13, 26-27).
With K = [[a1, a2, 0], [0, 0, k]] and n = [cos th, sin th, 0], w = [-sin th, cos th, 0]:
  B(th) K = n (a1, a2, 0) + e3 (0, 0, k), so
  eig(I - B K2) = {1 (left eigenvector w), 1 - a.n, 1 - k},
  eig(B K1)     = {0 (left eigenvector w), a.n, k},
and w' G(s) = w' for every s, G(0) = I (docs/theory.md §5 items 1 and 3).
"""

import numpy as np
import pytest

from ilc import paper
from ilc.certificate import (
    certify,
    certify_process,
    certify_sector,
    frequency_test,
    g_at_zero,
    lyapunov_analysis,
)
from ilc.errors import JetracerError
from ilc.model import DLRP, closed_loop_process


def _normal(th: float) -> np.ndarray:
    return np.array([-np.sin(th), np.cos(th), 0.0])


@pytest.mark.parametrize(
    "K1, K2, th",
    [
        (paper.K1_Q1, paper.K2_Q1, np.pi / 4),  # quadrant 1 at its centre
        (paper.K1_Q1, paper.K2_Q1, 0.3),  # quadrant 1 off-centre
        (paper.K1_Q2, paper.K2_Q2, 2.0),  # quadrant 2
    ],
)
def test_paper_quadrant_gains_certificate(K1, K2, th):
    # Paper Sec. 4 quadrant gains; values from the closed forms in the module docstring.
    c = certify(K1, K2, th)
    n = np.array([np.cos(th), np.sin(th), 0.0])
    a2, k2 = K2[0], K2[1, 2]
    a1, k1 = K1[0], K1[1, 2]
    assert not c.rank_condition and c.rank_CB == 2
    # unlearnable direction: w' B(th) = 0 exactly; SVD accuracy ~1e-15
    np.testing.assert_allclose(c.unlearnable, _normal(th)[None], atol=1e-12)
    # rho(I - C B K2) = 1 (fact 1), to 1e-9 as required; the spectrum to rounding
    assert abs(c.rho_learning - 1.0) < 1e-9
    np.testing.assert_allclose(
        np.sort(c.learning_eigenvalues.real), np.sort([1.0, 1.0 - a2 @ n, 1.0 - k2]), atol=1e-12
    )
    np.testing.assert_allclose(
        c.unlearnable[0] @ closed_loop_process(K1, K2, th).D0, c.unlearnable[0], atol=1e-12
    )
    # A + B K1 has an eigenvalue 0 (fact 1): not Hurwitz
    np.testing.assert_allclose(
        np.sort(c.state_eigenvalues.real), np.sort([0.0, a1 @ n, k1]), atol=1e-12
    )
    assert not c.state_hurwitz
    # G(0) = I (fact 3); w is an eigenvector of G(iw) with eigenvalue 1 at every w, and the
    # other two eigenvalues have modulus <= 1 here, so max rho G = 1 (to rounding)
    np.testing.assert_allclose(c.frequency.G0, np.eye(3), atol=1e-12)
    assert abs(c.frequency.max_rho_G - 1.0) < 1e-9
    assert c.frequency.omega_at_max == 0.0
    assert not c.stable_along_pass
    # analysis LMI: the standstill subspace makes the best margin 0 (solver accuracy 1e-8)
    assert not c.lyapunov.certified and abs(c.lyapunov.margin) < 1e-6
    assert "rank condition (15)-(16) fails" in c.explanation
    assert "[-sin th, cos th, 0]" in c.explanation
    assert "stability along the pass is NOT certified" in c.explanation
    d = c.to_dict()
    assert d["rank_condition"] is False and d["rho_learning"] == pytest.approx(1.0, abs=1e-9)


def test_paper_single_polytope_gains():
    # Paper Sec. 4, one polytope: K2 acts on theta only, so I - B K2 = diag(1, 1, 1 - 0.4525)
    # for every heading, and B K1 = diag(0, 0, -0.0817) (exact arithmetic, atol rounding).
    for th in (np.pi / 4, 3.0):
        c = certify(paper.K1_SINGLE, paper.K2_SINGLE, th, lyapunov=False)
        np.testing.assert_allclose(
            np.sort(c.learning_eigenvalues.real), [1.0 - 0.4525, 1.0, 1.0], atol=1e-12
        )
        np.testing.assert_allclose(np.sort(c.state_eigenvalues.real), [-0.0817, 0, 0], atol=1e-12)
        np.testing.assert_allclose(c.frequency.G0, np.eye(3), atol=1e-12)
        assert c.lyapunov is None and not c.stable_along_pass


def test_scalar_dlrp_frequency_test_and_lyapunov():
    # Hand example: A = -1, B0 = 0.5, C = 0.5, D0 = 0.2, G(s) = 0.25 / (s + 1) + 0.2:
    # |G(iw)| decreases from G(0) = 0.45 to G(inf) = 0.2, so max rho G = 0.45 at w = 0.
    d = DLRP(A=np.array([[-1.0]]), B0=np.array([[0.5]]), C=np.array([[0.5]]), D0=np.array([[0.2]]))
    f = frequency_test(d)
    assert f.max_rho_G == pytest.approx(0.45, abs=1e-12)
    assert f.omega_at_max == 0.0 and f.rho_D0 == pytest.approx(0.2) and f.passes
    lyap = lyapunov_analysis([d])
    assert lyap.certified and lyap.max_eig < 0


def test_frequency_test_finds_an_interior_peak():
    # G(s) = 0.9 w0^2 / (s^2 + 2 z w0 s + w0^2) with z = 0.1, w0 = 2: resonant peak
    # |G| = 0.9 / (2 z sqrt(1 - z^2)) = 4.5227 at w = w0 sqrt(1 - 2 z^2) = 1.9596 rad/s.
    z, w0 = 0.1, 2.0
    d = DLRP(
        A=np.array([[0.0, 1.0], [-(w0**2), -2 * z * w0]]),
        B0=np.array([[0.0], [1.0]]),
        C=np.array([[0.9 * w0**2, 0.0]]),
        D0=np.array([[0.0]]),
    )
    f = frequency_test(d)
    # the bounded refinement resolves the peak to ~1e-6 in log w: value to 1e-6 relative
    assert f.max_rho_G == pytest.approx(0.9 / (2 * z * np.sqrt(1 - z**2)), rel=1e-6)
    assert f.omega_at_max == pytest.approx(w0 * np.sqrt(1 - 2 * z**2), rel=1e-3)
    assert not f.passes


def test_ilc_process_has_G0_identity_even_with_full_rank():
    # Structural fact (ilc.certificate docstring): for (13), G(0) = I whenever A_c is
    # nonsingular, whatever At, Bt, Ct, K1, K2 (C_c = -Ct A_c, D0 = I - Ct Bt K2).
    rng = np.random.default_rng(3)
    At, Bt, Ct = (rng.standard_normal((3, 3)) for _ in range(3))
    K1, K2 = rng.standard_normal((3, 3)), rng.standard_normal((3, 3))
    c = certify_process(K1, K2, At, Bt, Ct)
    assert c.rank_condition  # random square Ct Bt is invertible
    np.testing.assert_allclose(c.frequency.G0, np.eye(3), atol=1e-9)
    assert c.frequency.max_rho_G >= 1.0 - 1e-9 and not c.stable_along_pass
    assert not c.lyapunov.certified


def test_g_at_zero_reports_a_pole():
    # A = [[0, 1], [0, 0]] (defective zero eigenvalue) with C e1 != 0: G has a pole at 0.
    d = DLRP(
        A=np.array([[0.0, 1.0], [0.0, 0.0]]),
        B0=np.array([[0.0], [1.0]]),
        C=np.array([[1.0, 0.0]]),
        D0=np.array([[0.0]]),
    )
    assert g_at_zero(d) is None
    assert frequency_test(d).max_rho_G == np.inf


def test_sector_certificate_of_paper_quadrant_gains():
    s = certify_sector(paper.K1_Q1, paper.K2_Q1, 0.0, np.pi / 2, [np.pi / 4])
    assert np.pi / 4 in s.headings and 0.0 in s.headings and len(s.headings) == 9
    assert not s.rank_condition and not s.stable_along_pass and not s.lyapunov.certified
    assert abs(s.rho_learning - 1.0) < 1e-9 and abs(s.max_rho_G - 1.0) < 1e-9
    d = s.to_dict()
    assert {"rank_condition", "rho_learning", "max_rho_G", "explanation"} <= d.keys()


def test_bad_gain_shapes_raise():
    with pytest.raises(JetracerError, match="do not fit"):
        certify(np.zeros((3, 3)), np.zeros((2, 3)), 0.0)
    with pytest.raises(JetracerError, match="finite"):
        certify(np.full((2, 3), np.nan), np.zeros((2, 3)), 0.0)
    with pytest.raises(JetracerError, match="lo < hi"):
        certify_sector(paper.K1_Q1, paper.K2_Q1, 1.0, 1.0)
