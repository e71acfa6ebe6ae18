"""The design's conic problems as data (ilc/conic.py, issue 27): the same gains as the
cvxpy formulation they replaced, to the solver's accuracy; Clarabel's PSD-triangle layout;
the cvxpy path (any other solver) compiled once per shape (DPP)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilc import conic
from ilc.design import design_gains
from ilc.lmi import ilc_vertices, synthesize
from ilc.objective import DesignObjective, LagRange

# Gains of sector 0 computed ONCE by the code before issue 27 (cvxpy canonicalising every
# problem, Clarabel solving), commit 31dd455, with
#   PYTHONPATH=. python -c "from ilc.design import design_gains; d = design_gains(4); \
#       print(repr(d.schedule.K1[0].tolist()), repr(d.schedule.K2[0].tolist()))"
# and likewise design_gains(4, lemma=3) and design_gains(4, objective=DesignObjective(28.0,
# 0.06), lag=LagRange(**sim.scenario.config.MUJOCO_LAG)) (ellipse_robot's design model).
BEFORE = {
    "centre": (
        [[-1.0606600902496124, -1.0606600902779413, 0.0], [0.0, 0.0, -1.49999988475862]],
        [[0.7071067793013595, 0.7071067792646546, 0.0], [0.0, 0.0, 0.9999999973089143]],
    ),
    "lemma3": (
        [[-0.4828954435522973, -0.48289544352737684, 0.0], [0.0, 0.0, -0.6829172854658666]],
        [[0.46565905911917166, 0.46565905949904424, 0.0], [0.0, 0.0, 0.6585413571166548]],
    ),
    "objective": (
        [[-0.035408463846900155, -0.03540846384506215, 0.0], [0.0, 0.0, -0.03752689776490997]],
        [[0.8353377001299283, 0.835337700086567, 0.0], [0.0, 0.0, 1.018200878662381]],
    ),
}
# Both formulations stop at Clarabel's default tolerances (tol_gap_rel = tol_feas = 1e-8),
# which is what the max-margin point, and through it the analytic centre, is accurate to:
# the two differ by up to 1.0e-8 (lemma 2 centre, K1). 5e-8 is that with a margin for the
# solver's path through a differently scaled but equivalent problem.
SOLVER_ATOL = 5e-8
MUJOCO_LAG = {
    "tau_v": (0.21, 0.26),
    "delay_v": (0.0, 0.03),
    "tau_delta": (0.02, 0.04),
    "yaw_gain": (0.95, 0.98),
}


@pytest.mark.parametrize("case", sorted(BEFORE))
def test_same_gains_as_the_cvxpy_formulation(case):
    kwargs = {
        "centre": {},
        "lemma3": {"lemma": 3},
        "objective": {
            "objective": DesignObjective(28.0, 0.06),
            "lag": LagRange(**MUJOCO_LAG),
        },
    }[case]
    d = design_gains(4, certify=False, **kwargs)
    K1, K2 = BEFORE[case]
    np.testing.assert_allclose(d.schedule.K1[0], K1, rtol=0, atol=SOLVER_ATOL)
    np.testing.assert_allclose(d.schedule.K2[0], K2, rtol=0, atol=SOLVER_ATOL)


def test_centre_is_the_dead_beat_gain_to_solver_accuracy():
    # docs/design_gains.md: Lemma 2's centre is the dead-beat point 1 - k = 0 of the interval
    # 0 < k < 2 of each channel, so at theta = pi/4 K2 = [[k n', 0], [0, 0, k]] with k = 1,
    # n = (cos, sin)(pi/4). Clarabel's tolerance is 1e-8; measured 2.4e-9 off (yaw entry).
    d = design_gains(1, vertex_angles=[math.pi / 4], certify=False)
    np.testing.assert_allclose(d.schedule.K2[0, 0, :2], [1 / math.sqrt(2)] * 2, atol=1e-8)
    np.testing.assert_allclose(d.schedule.K2[0, 1, 2], 1.0, atol=1e-8)


def test_svec_is_clarabels_triangle_and_keeps_the_inner_product():
    rng = np.random.default_rng(0)
    X, Y = (rng.normal(size=(4, 4)) for _ in range(2))
    X, Y = X + X.T, Y + Y.T
    v = conic.svec(X)
    assert v.shape == (10,)
    # upper triangle column by column: (0,0), (0,1), (1,1), (0,2), ...
    assert v[0] == X[0, 0] and v[2] == X[1, 1] and v[1] == pytest.approx(math.sqrt(2) * X[0, 1])
    assert conic.svec(X) @ conic.svec(Y) == pytest.approx(np.trace(X @ Y), rel=1e-12)
    np.testing.assert_allclose(conic.smat(v, 4), X, rtol=1e-15, atol=1e-15)
    E = conic.sym_basis(3)
    G = np.einsum("aij,bij->ab", E, E)
    np.testing.assert_allclose(G, np.eye(6), atol=1e-15)  # orthonormal


def _lambda_max_problem(M: np.ndarray) -> tuple[np.ndarray, list[conic.Cone]]:
    """min t s.t. t I - M >= 0: t* = the largest eigenvalue of M (a hand-checkable SDP)."""
    d = M.shape[0]
    return np.array([1.0]), [conic.psd_cone(-M, np.eye(d)[None])]


def test_both_paths_solve_a_known_sdp():
    M = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 0.5]])  # eigenvalues 3, 1, .5
    c, cones = _lambda_max_problem(M)
    sol = conic.solve(c, cones, "CLARABEL")
    assert sol.status == conic.OPTIMAL
    assert sol.x[0] == pytest.approx(3.0, abs=1e-7)  # Clarabel's tolerance 1e-8, scaled
    # the dual is the projector on the top eigenvector (1, 1, 0)/sqrt(2), trace 1
    W = sol.duals[0]
    np.testing.assert_allclose(W, np.outer([1, 1, 0], [1, 1, 0]) / 2, atol=1e-6)
    before = len(conic._TEMPLATES)
    sol_scs = conic.solve(c, cones, "SCS")
    assert sol_scs.x[0] == pytest.approx(3.0, abs=1e-3)  # SCS: first-order, eps ~1e-4
    # a second problem of the same shape reuses the compiled (DPP) problem
    c2, cones2 = _lambda_max_problem(np.diag([0.2, -1.0, 0.7]))
    sol2 = conic.solve(c2, cones2, "SCS")
    assert len(conic._TEMPLATES) == before + 1
    assert sol2.x[0] == pytest.approx(0.7, abs=1e-3)
    prob = next(reversed(conic._TEMPLATES.values()))[0]
    assert prob.is_dpp()


def test_scs_path_gives_the_design_to_its_accuracy():
    """The fallback solver through cvxpy: the quadrant controller of sector 0 to SCS's
    accuracy (a first-order method: about 1e-4 here)."""
    v = ilc_vertices([math.pi / 4])
    ref = synthesize(v)
    scs = synthesize(v, solver="SCS")
    assert scs.solver == "SCS"
    np.testing.assert_allclose(scs.K2, ref.K2, atol=1e-3)
