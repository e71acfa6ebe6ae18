"""The design's small conic problems (LMIs, second-order cones) handed to the solver as data.

Every problem of the design (ilc.lmi's margin and gain check, ilc.certificate's analysis
LMI, ilc.objective's SOCP) is written here in one form over a decision vector x (nv,):

    minimise c' x   subject to   a_i + A_i x  in  K_i  for every cone i,

with K_i the nonnegative orthant (`Cone("nonneg", ...)`), a second-order cone (first
entry >= norm of the rest, `Cone("soc", ...)`) or the PSD cone of symmetric d x d matrices
(`psd_cone(F0, F)`: F0 + sum_k x_k F_k >= 0). With Clarabel (the default) the data go
straight to `clarabel.DefaultSolver`: the problems are a few hundred numbers, and cvxpy's
canonicalisation of them cost far more than the solves (issue 27: 0.55 s of a 0.69 s
design), as did importing cvxpy (~0.7 s). Any other solver (SCS, a solver the user names)
goes through cvxpy, with the data as Parameters of a problem compiled once per shape (DPP).

Clarabel's PSD cone is the upper triangle of the matrix, column by column, off-diagonal
entries scaled by sqrt(2) (`svec`), so the trace inner product is the dot product;
the dual of a PSD cone comes back as the symmetric matrix `smat(z)`.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: status strings, as cvxpy names them (cvxpy.settings), for both paths.
OPTIMAL, OPTIMAL_INACCURATE = "optimal", "optimal_inaccurate"
INFEASIBLE, INFEASIBLE_INACCURATE = "infeasible", "infeasible_inaccurate"
OK = (OPTIMAL, OPTIMAL_INACCURATE)
_CLARABEL_STATUS = {  # as cvxpy's Clarabel interface maps them
    "Solved": OPTIMAL,
    "AlmostSolved": OPTIMAL_INACCURATE,
    "PrimalInfeasible": INFEASIBLE,
    "AlmostPrimalInfeasible": INFEASIBLE_INACCURATE,
    "DualInfeasible": "unbounded",
    "AlmostDualInfeasible": "unbounded_inaccurate",
}


class SolverFailed(Exception):
    """The solver raised (not a status): the caller tries its next solver."""


@dataclass(frozen=True)
class Cone:
    """a + A x in K. kind: 'nonneg' (a, A: (q,), (q, nv)), 'soc' (same, q >= 1) or 'psd'
    (a: svec of F0, A: svec of the F_k as columns; d the matrix size)."""

    kind: str
    a: np.ndarray
    A: np.ndarray
    d: int = 0


@functools.cache
def _triu(d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row and column indices of the upper triangle, column-major, and the svec scales."""
    rows, cols = [], []
    for j in range(d):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    r, c = np.array(rows), np.array(cols)
    return r, c, np.where(r == c, 1.0, np.sqrt(2.0))


def svec(S: np.ndarray) -> np.ndarray:
    """(..., d, d) symmetric -> (..., d (d + 1) / 2), Clarabel's PSD-triangle order."""
    r, c, w = _triu(S.shape[-1])
    return S[..., r, c] * w


def smat(v: np.ndarray, d: int) -> np.ndarray:
    """The inverse of svec: a symmetric (d, d) matrix."""
    r, c, w = _triu(d)
    S = np.zeros((d, d))
    S[r, c] = v / w
    S[c, r] = v / w
    return S


def psd_cone(F0: np.ndarray, F: np.ndarray) -> Cone:
    """F0 + sum_k x_k F_k >= 0 for symmetric F0 (d, d) and F (nv, d, d) (symmetrised)."""
    F0 = (F0 + F0.T) / 2
    F = (F + F.transpose(0, 2, 1)) / 2
    return Cone("psd", svec(F0), svec(F).T, F0.shape[0])


def sym_basis(n: int) -> np.ndarray:
    """(n (n + 1) / 2, n, n): an orthonormal (Frobenius) basis of the symmetric n x n
    matrices, the coordinates of a symmetric decision matrix."""
    r, c, w = _triu(n)
    E = np.zeros((len(r), n, n))
    k = np.arange(len(r))
    E[k, r, c] = 1.0 / w
    E[k, c, r] = 1.0 / w
    return E


@dataclass(frozen=True)
class Solution:
    """x (nv,), the dual of every cone (a (d, d) matrix for 'psd', a vector otherwise),
    the solver's name and the status (cvxpy's names)."""

    x: np.ndarray | None
    duals: tuple[np.ndarray, ...] | None
    solver: str
    status: str


def solve(c: np.ndarray, cones: Sequence[Cone], solver: str) -> Solution:
    """min c' x over the cones with `solver` (an upper-case cvxpy name); SolverFailed when
    the solver raises."""
    if solver == "CLARABEL":
        return _clarabel(np.asarray(c, float), cones)
    return _cvxpy(np.asarray(c, float), cones, solver)


def _clarabel(c: np.ndarray, cones: Sequence[Cone]) -> Solution:
    import clarabel
    import scipy.sparse as sp

    kinds = {
        "nonneg": lambda cone: clarabel.NonnegativeConeT(len(cone.a)),
        "soc": lambda cone: clarabel.SecondOrderConeT(len(cone.a)),
        "psd": lambda cone: clarabel.PSDTriangleConeT(cone.d),
    }
    nv = len(c)
    # Clarabel's form: A x + s = b, s in K; here s = a + A x, so b = a and A -> -A
    A = sp.csc_matrix(-np.vstack([cone.A.reshape(-1, nv) for cone in cones]))
    b = np.concatenate([cone.a for cone in cones])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    try:
        sol = clarabel.DefaultSolver(
            sp.csc_matrix((nv, nv)), c, A, b, [kinds[cone.kind](cone) for cone in cones], settings
        ).solve()
    except Exception as exc:  # a solver error is a failed solve, as cvxpy's SolverError
        raise SolverFailed(str(exc)) from exc
    status = _CLARABEL_STATUS.get(str(sol.status), "solver_error")
    if status not in OK:
        return Solution(None, None, "CLARABEL", status)
    z, duals, i = np.asarray(sol.z), [], 0
    for cone in cones:
        q = len(cone.a)
        duals.append(smat(z[i : i + q], cone.d) if cone.kind == "psd" else z[i : i + q])
        i += q
    return Solution(np.asarray(sol.x), tuple(duals), "CLARABEL", status)


_TEMPLATES: dict[tuple, tuple] = {}
_MAX_TEMPLATES = 64


def _template(nv: int, shape: tuple[tuple[str, int, int], ...]) -> tuple:
    """A cvxpy problem for cones of the given (kind, rows, d), the data as Parameters (DPP):
    compiled on its first solve, reused by every problem of the same shape."""
    import cvxpy as cp

    key = (nv, shape)
    if key in _TEMPLATES:
        return _TEMPLATES[key]
    x = cp.Variable(nv)
    c = cp.Parameter(nv)
    params, cons = [], []
    for kind, q, d in shape:
        a, A = cp.Parameter(q), cp.Parameter((q, nv))
        params.append((a, A))
        expr = a + A @ x
        if kind == "nonneg":
            cons.append(expr >= 0)
        elif kind == "soc":
            cons.append(cp.SOC(expr[0], expr[1:]))
        else:  # the full matrix from its svec: a linear map of the Parameter expression
            r, col, w = _triu(d)
            lift = np.zeros((d * d, q))
            for k, (i, j) in enumerate(zip(r, col, strict=True)):
                lift[i * d + j, k] = lift[j * d + i, k] = 1.0 / w[k]
            S = cp.reshape(lift @ expr, (d, d), order="C")
            cons.append((S + S.T) / 2 >> 0)
    tpl = (cp.Problem(cp.Minimize(c @ x), cons), x, c, params, cons)
    if len(_TEMPLATES) >= _MAX_TEMPLATES:
        _TEMPLATES.pop(next(iter(_TEMPLATES)))
    _TEMPLATES[key] = tpl
    return tpl


def _cvxpy(c: np.ndarray, cones: Sequence[Cone], solver: str) -> Solution:
    import cvxpy as cp

    shape = tuple((cone.kind, len(cone.a), cone.d) for cone in cones)
    prob, x, cpar, params, cons = _template(len(c), shape)
    cpar.value = c
    for (a, A), cone in zip(params, cones, strict=True):
        a.value, A.value = cone.a, cone.A.reshape(len(cone.a), len(c))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            prob.solve(solver=solver, warm_start=False)
    except cp.error.SolverError as exc:
        raise SolverFailed(str(exc)) from exc
    if prob.status not in OK or x.value is None:
        return Solution(None, None, solver, str(prob.status))
    duals = []
    for con, cone in zip(cons, cones, strict=True):
        dv = con.dual_value
        if cone.kind == "soc":
            dv = np.concatenate([np.atleast_1d(np.asarray(v, float)).ravel() for v in dv])
        duals.append(np.asarray(dv, float))
    return Solution(np.asarray(x.value), tuple(duals), solver, str(prob.status))


@functools.cache
def installed_solvers() -> tuple[str, ...]:
    """cvxpy's installed solvers; CLARABEL alone is known without importing cvxpy (the
    design's default needs no cvxpy), any other name asks cvxpy once per process."""
    import cvxpy as cp

    return tuple(cp.installed_solvers())


def clarabel_installed() -> bool:
    """Whether the clarabel package imports (the default solver)."""
    try:
        import clarabel  # noqa: F401
    except ImportError:
        return False
    return True
