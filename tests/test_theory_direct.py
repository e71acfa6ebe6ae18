"""Direct checks of the pieces of the law against hand-computed values: the sector switch
(`sector_index`, boundaries and wrap-around), the current-trial K1 term and the D-term
derivative of eq. (28), and LMI (17) rebuilt from the paper's printed blocks
(tests/lmi_rebuild.py, not the synthesis' own matrix builders) at the point the synthesis
returns for the paper's plant."""

import math

import numpy as np
import pytest
from lmi_rebuild import eq17

from ilc.lmi import CHECK_TOL, DLRPPlant, synthesize
from ilc.model import b_matrix
from ilc.sectors import sector_index, sector_of
from ilc.trial import TrialData, error_derivative
from ilc.update import DLRPLaw, GainSchedule

PI = math.pi


# -- the sector switch: sector i holds [i 2pi/N, (i+1) 2pi/N) ---------------------------


@pytest.mark.parametrize(
    ("theta", "sector"),
    [
        (0.0, 0),
        (PI / 4, 0),
        (np.nextafter(PI / 2, 0.0), 0),  # the last float below the boundary
        (PI / 2, 1),  # a boundary belongs to the sector it opens
        (PI, 2),
        (3 * PI / 2, 3),
        (np.nextafter(2 * PI, 0.0), 3),
        (2 * PI, 0),  # one full turn wraps to sector 0
        (-0.1, 3),  # negative headings wrap: -0.1 rad = 2pi - 0.1
        (-1e-300, 3),  # mod gives exactly 2pi here; folded back into the last sector
        (-2 * PI + 0.1, 0),
        (4 * PI + PI / 2 + 0.01, 1),  # two extra windings (theta is unwrapped)
        (-7 * PI / 2 + 0.01, 1),  # -3.5 pi + 0.01 = 0.5 pi + 0.01 - 4 pi: quadrant 2
    ],
)
def test_sector_index_four_quadrants(theta, sector):
    # The paper's four quadrant controllers (Sec. 4): quadrant q covers [q pi/2, (q+1) pi/2).
    assert int(sector_index(theta, 4)) == sector
    assert sector_of(theta, 4) == sector


def test_sector_index_vectorised_and_single_sector():
    th = np.array([-10.0, -PI, 0.0, 1.0, 2 * PI, 100.0])
    assert sector_index(th, 1).tolist() == [0] * 6
    # N = 3: boundaries at 2pi/3 = 2.094 and 4pi/3 = 4.189. -10 + 4pi = 2.566 and -pi + 2pi
    # = pi fall in sector 1; 0, 1 and 2pi (mod: 0) in sector 0; 100 - 15 (2pi) = 5.752 in 2.
    assert sector_index(th, 3).tolist() == [1, 1, 0, 0, 0, 2]


def test_sector_of_is_sector_index_at_every_boundary():
    # The controller switches with `sector_of`, the summaries report `sector_index`: they
    # must agree exactly, also for headings one float either side of each boundary (a
    # floor(theta / w) version disagreed with floor division at 741 such points).
    for n in range(1, 40):
        w = 2 * PI / n
        for k in range(-2 * n, 3 * n):
            for th in (k * w, np.nextafter(k * w, -np.inf), np.nextafter(k * w, np.inf)):
                assert sector_of(th, n) == int(sector_index(th, n)), (n, k, th)
                assert 0 <= sector_of(th, n) < n


# -- the D term: edot_k by second-order differences --------------------------------------


def test_error_derivative_hand_values():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    # e = t^2: central (e_{j+1} - e_{j-1}) / 2 = 2t inside; the one-sided second-order ends
    # (-3 e0 + 4 e1 - e2) / 2 = (0 + 4 - 4) / 2 = 0 and (3 e3 - 4 e2 + e1) / 2 = (27 - 16 +
    # 1) / 2 = 6: exact for a quadratic.
    e = np.c_[t**2, -(t**2), np.zeros(4)]
    np.testing.assert_allclose(error_derivative(e, t)[:, 0], [0.0, 2.0, 4.0, 6.0], atol=1e-15)
    np.testing.assert_allclose(error_derivative(e, t)[:, 1], [0.0, -2.0, -4.0, -6.0], atol=1e-15)
    # e = [0, 1, 0, 1]: inside (0 - 0)/2 = 0 and (1 - 1)/2 = 0; ends (-0 + 4 - 0)/2 = 2 and
    # (3 - 0 + 1)/2 = 2.
    e2 = np.c_[[0.0, 1.0, 0.0, 1.0], np.zeros(4), np.zeros(4)]
    np.testing.assert_allclose(error_derivative(e2, t)[:, 0], [2.0, 0.0, 0.0, 2.0], atol=1e-15)
    # dt = 0.5 scales the derivative by 2
    np.testing.assert_allclose(error_derivative(e2, t / 2)[:, 0], [4.0, 0.0, 0.0, 4.0], atol=1e-15)


def test_error_derivative_of_two_samples_is_zero():
    e = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(error_derivative(e, np.array([0.0, 0.1])), np.zeros((2, 3)))


# -- eq. (28): u_{k+1}(t) = u_k(t) + K2 edot_k(t) + K1 (x_{k+1}(t) - x_k(t)) -----------


def _two_sector_law():
    K1 = np.array([[[-1.0, 0.0, 0.5], [0.0, -2.0, 0.0]], [[3.0, 0.0, 0.0], [0.0, 0.0, -4.0]]])
    K2 = np.array([[[0.1, 0.0, 0.0], [0.0, 0.2, 0.3]], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    return DLRPLaw(GainSchedule(K1, K2)), K1, K2


def test_k1_and_k2_terms_hand_computed():
    law, K1, K2 = _two_sector_law()
    t = np.array([0.0, 0.5, 1.0])
    prev_state = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0], [2.0, 4.0, 0.0]])
    prev_input = np.array([[1.0, 0.0], [1.5, 0.5], [2.0, 1.0]])
    # error e = [t, 0, t^2]: edot = [1, 0, 2t] exactly (second order, quadratic)
    prev_error = np.c_[t, np.zeros(3), t**2]
    prev = TrialData(t, prev_state, prev_input, prev_error)
    ctrl = law.controller(prev, np.zeros((3, 3)))
    # At t = 0.5 the measured state x = [1.1, 2.3, 0.2] (heading 0.2 rad: sector 0 of 2):
    # dx = x - x_k(0.5) = [0.1, 0.3, 0.2]; K1_0 dx = [-0.1 + 0.1, -0.6] = [0.0, -0.6];
    # K2_0 edot(0.5) = K2_0 [1, 0, 1] = [0.1, 0.3]; u_k(0.5) = [1.5, 0.5].
    u = ctrl(0.5, np.array([1.1, 2.3, 0.2]))
    np.testing.assert_allclose(u, [1.5 + 0.1 + 0.0, 0.5 + 0.3 - 0.6], atol=1e-14)
    # Same time, heading pi + 0.2 (sector 1): K2_1 = 0, K1_1 dx with dx = [0.1, 0.3, pi + 0.2]:
    # [3 * 0.1, -4 (pi + 0.2)].
    u = ctrl(0.5, np.array([1.1, 2.3, PI + 0.2]))
    np.testing.assert_allclose(u, [1.5 + 0.3, 0.5 - 4.0 * (PI + 0.2)], atol=1e-13)
    # Between samples (t = 0.25) u_k, x_k and edot are interpolated linearly:
    # u_k = [1.25, 0.25], x_k = [0.5, 1, 0], edot = [1, 0, 0.5]; x = x_k: K1 term 0;
    # K2_0 edot = [0.1, 0.15].
    u = ctrl(0.25, np.array([0.5, 1.0, 0.0]))
    np.testing.assert_allclose(u, [1.25 + 0.1, 0.25 + 0.15], atol=1e-14)
    # With x = x_k everywhere the K1 term vanishes: u = u_k + K2 edot (the D-type update).
    u = ctrl(1.0, np.array([2.0, 4.0, 0.0]))
    np.testing.assert_allclose(u, [2.0 + 0.1, 1.0 + 0.2 * 0 + 0.3 * 2.0], atol=1e-14)


def test_reported_sector_is_the_one_the_controller_used():
    law, K1, _ = _two_sector_law()
    t = np.array([0.0, 0.5, 1.0])
    zeros = np.zeros((3, 3))
    prev = TrialData(t, zeros, np.zeros((3, 2)), zeros)
    ctrl = law.controller(prev, zeros)
    for theta in (0.0, np.nextafter(PI, 0.0), PI, 2 * PI - 1e-12, -1e-300):
        x = np.array([0.0, 0.0, theta])
        s = int(law.active_sector(x[None], zeros[:1])[0])
        np.testing.assert_allclose(ctrl(0.0, x), K1[s] @ x, atol=0, rtol=0)


# -- LMI (17) of Lemma 2, from the paper's printed blocks (docs/theory.md §4; rebuilt in
# tests/lmi_rebuild.py, where At != 0 and Ct != I are covered too: test_theory_rebuild.py)


@pytest.mark.parametrize("theta", [PI / 4, 3 * PI / 4, 5 * PI / 4, 7 * PI / 4])
def test_paper_plant_point_satisfies_printed_lmi17(theta):
    # The paper's plant at one heading (eq. 26-27: At = 0, Bt = B(theta), Ct = I). Lemma 2 is
    # only non-strictly feasible for it (every D-type ILC process has standstill directions:
    # the LMI is singular on them), so the check is <= 0 up to the solver's accuracy,
    # CHECK_TOL relative to the matrix's size, and Y, Z > 0.
    At, Bt, Ct = np.zeros((3, 3)), b_matrix(theta), np.eye(3)
    r = synthesize([DLRPPlant.from_ilc(At, Bt, Ct)], lemma=2)
    d = r.lyapunov
    L = eq17(At, Bt, Ct, d["Y"], d["Z"], d["N"], d["M"])
    np.testing.assert_allclose(L, L.T, atol=1e-12)  # (17) is symmetric as printed
    scale = np.abs(L).max()
    assert np.linalg.eigvalsh(L).max() <= CHECK_TOL * scale
    assert np.linalg.eigvalsh(d["Y"]).min() > 0 and np.linalg.eigvalsh(d["Z"]).min() > 0
    np.testing.assert_allclose(r.K1 @ d["Y"], d["N"], atol=1e-9)  # K1 = N Y^-1 (eq. 18)
    np.testing.assert_allclose(r.K2 @ d["Z"], d["M"], atol=1e-9)  # K2 = M Z^-1
    # The check can fail: the same point with the learning gain's sign flipped (M -> -M,
    # K2 -> -K2, learning away from the reference) violates (17) clearly.
    bad = eq17(At, Bt, Ct, d["Y"], d["Z"], d["N"], -d["M"])
    assert np.linalg.eigvalsh(bad).max() > 1e-2 * scale


def test_paper_polytope_point_satisfies_printed_lmi17_at_every_vertex():
    # The paper's single polytope (Sec. 4: theta in {pi/4, 3pi/4, 5pi/4, 7pi/4}, one common
    # Y, Z, N, M): (17) must hold at each of the four vertices.
    vertices = [(np.zeros((3, 3)), b_matrix(q * PI / 4), np.eye(3)) for q in (1, 3, 5, 7)]
    r = synthesize([DLRPPlant.from_ilc(*v) for v in vertices], lemma=2)
    d = r.lyapunov
    for At, Bt, Ct in vertices:
        L = eq17(At, Bt, Ct, d["Y"], d["Z"], d["N"], d["M"])
        assert np.linalg.eigvalsh((L + L.T) / 2).max() <= CHECK_TOL * np.abs(L).max()
    # NOTES/paper: the polytope design has zero position gains (only the heading row acts)
    np.testing.assert_allclose(r.K1[:, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(r.K2[:, :2], 0.0, atol=1e-6)
