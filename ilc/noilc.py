"""Norm-optimal ILC (Amann, Owens and Rogers 1996) on a lifted model, as plain functions.

With the lifted model e_{k+1} = e_k - G du (ilc.lifted) the update du = u_{k+1} - u_k
minimises

    J(du) = ||e_k - G du||_Q^2 + ||du||_R^2 + ||u_k + du||_S^2,              (NOILC)

Q, R, S diagonal (weights per lifted entry), Q >= 0, R > 0, S >= 0. Unconstrained, the
minimiser solves the normal equations

    (G' Q G + R + S) du = G' Q e_k - S u_k,

solved here by a Cholesky factorisation, never an explicit inverse. With input
constraints P u_{k+1}(t_j) <= h at every sample it is a QP, written in sparse state-space
form (the deviation states as variables, so the matrices stay banded) and solved by cvxpy.

e_k is the measured error of the last trial; the model only gives the update direction.
Properties with an exact model (Amann et al. 1996; Owens 2016, ch. 9), the test suite's
theory: ||e_{k+1}||_Q^2 + ||du||_R^2 <= ||e_k||_Q^2 (monotone, also with constraints when
u_k is feasible, since du = 0 is feasible); with S = 0 the error converges to the part of
e_1 that no input can remove, with S > 0 to the fixed point (G'QG + S) u = G'Q (e_1 + G u_1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.linalg.lapack import dpotrs as _dpotrs
from threadpoolctl import ThreadpoolController

from ilc.errors import JetracerError
from ilc.lifted import LTVModel

_OK = ("optimal",)  # cvxpy.OPTIMAL; cvxpy is imported only when a QP is built


def _weights(w: np.ndarray | float | None, size: int, name: str) -> np.ndarray:
    """A diagonal weight as a (size,) vector: from a scalar, a per-channel vector that
    tiles over samples, or a full vector."""
    if w is None:
        return np.zeros(size)
    arr = np.atleast_1d(np.asarray(w, float))
    if arr.ndim != 1 or size % arr.size:
        raise ValueError(f"weight {name} of shape {arr.shape} does not tile a vector of {size}")
    return np.tile(arr, size // arr.size)


class _OneBlasThread:
    """The BLAS libraries threadpoolctl found (numpy's and scipy's OpenBLAS), held at one
    thread inside the context and given back their thread counts after it: what
    `ThreadpoolController.limit(limits=1, user_api="blas")` does, with the libraries looked
    up once instead of on every entry (~4 us a use instead of ~11)."""

    def __init__(self) -> None:
        self._libs = [c for c in ThreadpoolController().lib_controllers if c.user_api == "blas"]
        self._was: list[list[int]] = []

    def __enter__(self) -> None:
        was = [c.get_num_threads() for c in self._libs]
        self._was.append(was)
        for c, n in zip(self._libs, was, strict=True):
            if n != 1:
                c.set_num_threads(1)

    def __exit__(self, *exc: object) -> None:
        for c, n in zip(self._libs, self._was.pop(), strict=True):
            if n != 1:
                c.set_num_threads(n)


_POOLS: list[_OneBlasThread] = []


def one_blas_thread() -> _OneBlasThread:
    """Context in which BLAS/LAPACK run on one thread: a threaded GEMM or Cholesky sums in
    an order that depends on the thread count (results moved by ~1e-11 between 1 and 2
    threads), so the NOILC update is computed single-threaded and a run is bit-identical
    on any machine. Its matrices are small (a few hundred rows): the cost is negligible.
    (The libraries are those loaded at its first use, after numpy and scipy.)"""
    if not _POOLS:
        _POOLS.append(_OneBlasThread())
    return _POOLS[0]


def cho_solve(factor: tuple, b: np.ndarray) -> np.ndarray:
    """scipy.linalg.cho_solve(factor, b, check_finite=False) for float64 arrays, without
    its per-call checks and batch wrapper (~15 us a call, more than the solve at this
    size): the same LAPACK potrs call on the same arrays, so the same bits."""
    c, lower = factor
    b = np.asarray(b)
    if c.dtype != np.float64 or b.dtype != np.float64 or b.ndim not in (1, 2) or not b.size:
        return sla.cho_solve(factor, b, check_finite=False)
    x, info = _dpotrs(c, b, lower=lower)
    if info != 0:
        raise ValueError(f"illegal value in argument {-info} of LAPACK potrs")
    return x


def noilc_hessian(
    G: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray | None = None
) -> np.ndarray:
    """H = G' Q G + R + S, shape (N m, N m), the matrix of the normal equations."""
    q = _weights(q, G.shape[0], "q")
    H = G.T @ (q[:, None] * G)
    H[np.diag_indices_from(H)] += _weights(r, G.shape[1], "r") + _weights(s, G.shape[1], "s")
    return H


@dataclass(frozen=True)
class NOILCStep:
    """The closed-form NOILC update for a fixed lifted G: H factored once, each trial one
    matrix-vector product and two triangular solves.

    G (N p, N m); q (N p,) or per channel (p,); r, s (N m,) or per channel (m,).
    """

    G: np.ndarray
    q: np.ndarray
    r: np.ndarray
    s: np.ndarray | None = None
    _factor: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        G = np.asarray(self.G, float)
        q = _weights(self.q, G.shape[0], "q")
        r = _weights(self.r, G.shape[1], "r")
        s = _weights(self.s, G.shape[1], "s")
        if np.any(q < 0) or np.any(r <= 0) or np.any(s < 0):
            raise ValueError("NOILC needs q >= 0, r > 0, s >= 0")
        object.__setattr__(self, "G", G)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "s", s)
        H = noilc_hessian(G, q, r, s)
        object.__setattr__(self, "_factor", sla.cho_factor(H, check_finite=False))

    def __call__(self, e: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """du (N m,) from the previous error e (N p,) and input u (N m,) (u needed if S > 0)."""
        rhs = self.G.T @ (self.q * np.ravel(e))
        if np.any(self.s):
            rhs -= self.s * np.ravel(u)
        return cho_solve(self._factor, rhs)


def noilc_update(
    G: np.ndarray,
    e: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    s: np.ndarray | None = None,
    u: np.ndarray | None = None,
) -> np.ndarray:
    """One closed-form NOILC step du (module docstring) for lifted G, error e, input u."""
    return NOILCStep(G, q, r, s)(e, u)


BOX_CACHE = 64  # active sets whose H^-1 E box_minimiser keeps (n x |A| floats each)
_LAST_SETS = "last"  # cache key of the sets the last solve ended on (its first guess next)


def box_minimiser(
    factor: tuple,
    x0: np.ndarray,
    diag: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    max_iter: int = 50,
    cache: dict | None = None,
) -> np.ndarray | None:
    """argmin 0.5 x'Hx - g'x subject to lo <= x <= hi, for H positive definite given by its
    Cholesky factor `factor` (scipy.linalg.cho_factor), x0 = H^-1 g the unconstrained
    minimiser and diag = diag(H); None if the active set did not settle in max_iter steps.

    Primal-dual active set (Hintermueller, Ito and Kunisch 2003), each step exact: with the
    set A of variables held at a bound b_A (selector E), the minimiser on that face is
    x = x0 - W mu, W = H^-1 E, from the small system (E' W) mu = E'x0 - b_A, and mu the
    multipliers (mu = -(Hx - g)_A). The sets are re-chosen from mu and x,
        upper: mu_i + d_i (x_i - hi_i) > 0,   lower: mu_i + d_i (x_i - lo_i) < 0,
    (d_i = H_ii makes the test scale-free) until they repeat. Repeating sets are exactly the
    KKT conditions of the box QP (free x within its bounds, mu >= 0 on upper, mu <= 0 on
    lower bounds), so the result is the QP's unique minimiser, the same point as any exact
    bounded least-squares solver gives, to rounding. The cached factor is reused: a step
    costs |A| triangular solves and a |A| x |A| solve, no refactorisation. It runs on one
    BLAS thread (`one_blas_thread`): bit-identical on any machine, and two threads only wait
    on each other at this size.

    cache: a dict the caller keeps for this factor (and empties when the factor changes):
    W = H^-1 E of each active set met is kept there, computed the same way, so a set met
    again (the launch cap and the steering limit bind at the same samples trial after
    trial: a 20-trial run on the car meets 4 sets in 37 steps) costs no solve; and the
    sets the last solve ended on are the next solve's first guess instead of the bounds
    x0 violates. Any first guess ends on the KKT sets, and x is computed from them the
    same way, so the guess changes how many steps it takes, not the result.
    """
    with one_blas_thread():
        return _box_active_set(factor, x0, diag, lo, hi, max_iter, cache)


def _box_active_set(factor, x0, diag, lo, hi, max_iter, cache=None):
    n = x0.size
    up = x0 > hi
    low = x0 < lo
    last = None if cache is None else cache.get(_LAST_SETS)
    if last is not None and last[0].shape == up.shape:
        up, low = last  # the sets the previous solve ended on (replaced, never written)
    for _ in range(max_iter):
        act = np.flatnonzero(up | low)
        x = x0.copy()
        mu = np.zeros(n)
        if act.size:
            bound = np.where(up[act], hi[act], lo[act])
            key = act.tobytes()
            W = None if cache is None else cache.get(key)
            if W is None:
                E = np.zeros((n, act.size))
                E[act, np.arange(act.size)] = 1.0
                W = cho_solve(factor, E)
                if cache is not None and len(cache) < BOX_CACHE:
                    cache[key] = W
            m = np.linalg.solve(W[act], x0[act] - bound)
            x -= W @ m
            x[act] = bound
            mu[act] = m
        new_up = mu + diag * (x - hi) > 0
        new_low = mu + diag * (x - lo) < 0
        if new_up.tobytes() == up.tobytes() and new_low.tobytes() == low.tobytes():
            if cache is not None:
                cache[_LAST_SETS] = (up, low)
            return x
        up, low = new_up, new_low
    return None


@dataclass(frozen=True)
class InputPolytope:
    """Per-sample input constraints P u(t_j) <= h: P (c, m), h (c,)."""

    P: np.ndarray
    h: np.ndarray

    def violation(self, u: np.ndarray) -> float:
        """Largest constraint violation max_j,i (P u_j - h)_i over inputs u (N, m); <= 0 if
        feasible."""
        return float(np.max(np.asarray(u, float) @ np.asarray(self.P, float).T - self.h))


def vehicle_polytope(v_min: float, v_max: float, kappa_max: float) -> InputPolytope:
    """Speed range and steering limit as linear constraints on u = [v, omega].

    v_min <= v <= v_max and |omega| <= kappa_max v with kappa_max = tan(delta_max)/L (1/m):
    exact in v, not linearised, because omega = v tan(delta)/L is linear in v at fixed delta
    and v >= 0 (v_min >= 0 is required).
    """
    if v_min < 0:
        raise JetracerError(f"the NOILC steering limit needs v_min >= 0 m/s, got {v_min}")
    P = np.array([[1.0, 0.0], [-1.0, 0.0], [-kappa_max, 1.0], [-kappa_max, -1.0]])
    h = np.array([v_max, -v_min, 0.0, 0.0])
    return InputPolytope(P, h)


class NOILCQP:
    """Constrained NOILC: minimise J(du) (module docstring) subject to P (u_k + du)_j <= h.

    Sparse state-space form: with deviation states z_{j+1} = A_j z_j + B_j du_j (z_0 = 0)
    the predicted error is e_k - C z, so the KKT system stays banded (no dense G). Built
    once per model as a cvxpy problem with parameters e_k, u_k; each trial re-solves it.
    """

    def __init__(
        self,
        model: LTVModel,
        q: np.ndarray,
        r: np.ndarray,
        s: np.ndarray | None,
        limits: InputPolytope,
        solver: str = "CLARABEL",
    ) -> None:
        import cvxpy as cp  # lazily: only a constrained update needs it (~1 s to import)

        N, n, m, p = model.n_steps, model.n_states, model.n_inputs, model.n_outputs
        self.model, self.limits, self.solver = model, limits, solver
        sq = np.sqrt(_weights(q, N * p, "q"))
        sr = np.sqrt(_weights(r, N * m, "r"))
        ss = np.sqrt(_weights(s, N * m, "s"))
        self.e = cp.Parameter(N * p)
        self.u = cp.Parameter(N * m)
        self.du = cp.Variable(N * m)
        z = cp.Variable(N * n)  # z_1..z_N stacked
        # (I - sub-diag(A_1..A_{N-1})) z = blockdiag(B_0..B_{N-1}) du
        M = sp.eye(N * n, format="csr")
        if N > 1:  # block (j, j-1) holds A_j, j = 1..N-1
            sub = sp.block_diag(list(model.A[1:]), format="csr")
            M = M - sp.bmat([[None, sp.csr_matrix((n, n))], [sub, None]], format="csr")
        Bblk = sp.block_diag(list(model.B), format="csr")
        Cblk = sp.kron(sp.eye(N), sp.csr_matrix(model.C), format="csr")
        P = sp.kron(sp.eye(N), sp.csr_matrix(limits.P), format="csr")
        h = np.tile(limits.h, N)
        unext = self.u + self.du
        cost = cp.sum_squares(cp.multiply(sq, self.e - Cblk @ z)) + cp.sum_squares(
            cp.multiply(sr, self.du)
        )
        if np.any(ss):
            cost = cost + cp.sum_squares(cp.multiply(ss, unext))
        self.problem = cp.Problem(cp.Minimize(cost), [M @ z == Bblk @ self.du, P @ unext <= h])

    def __call__(self, e: np.ndarray, u: np.ndarray) -> np.ndarray:
        """du (N m,) for previous error e (N p,) and previous input u (N m,)."""
        self.e.value = np.ravel(np.asarray(e, float))
        self.u.value = np.ravel(np.asarray(u, float))
        self.problem.solve(solver=self.solver)
        if self.problem.status not in _OK or self.du.value is None:
            raise JetracerError(
                f"constrained NOILC QP ended with status {self.problem.status!r} "
                f"({self.solver}); check that the previous input satisfies the limits "
                "or raise the weight r"
            )
        return np.asarray(self.du.value, float)
