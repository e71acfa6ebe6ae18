"""LMI synthesis of the ILC gains K1, K2 (Lemma 2, eq. 17-18; Lemma 3, eq. 19-20) with cvxpy.

The plant is a polytope of vertices; each vertex is a controlled DLRP (`DLRPPlant`)

    d/dt eta_{k+1} = A eta_{k+1} + B u + B0 y_k,   y_{k+1} = C eta_{k+1} + D u + D0 y_k,
    u = K1 eta_{k+1} + K2 y_k,

and the paper's ILC process (eq. 13) is the special case `DLRPPlant.from_ilc(At, Bt, Ct)`:
A = At, B = Bt, B0 = 0, C = -Ct At, D = -Ct Bt, D0 = I. One pair K1, K2 is common to all
vertices of a polytope (one heading sector).

How a design is computed (all of it documented in `synthesize`):

1. Margin. The LMIs are homogeneous, so the margin is measured under a stated
   normalisation: t* = max t such that every vertex LMI is <= -t I, and
   t I <= Y <= I, t I <= Z <= I (Lemma 3: the same for every Y_j, Z_j), with the
   Euclidean norm of all decision entries <= NORM_BOUND (a safeguard against unbounded
   directions; the returned point is checked to lie well inside it). t* is
   dimensionless, at most 1 (the -Z block); t* > MARGIN_TOL means strictly feasible.
2. Facial reduction. For the ILC process (13) the strict LMI is never feasible: every
   (eta, e) with A_c eta + B0_c e = 0 is a standstill of the process (eta' = 0 and
   e_{k+1} = e_k, because C_c = -Ct A_c and D0_c = I - Ct B0_c), so the Lyapunov form
   vanishes on a subspace of dimension >= p for every gain pair, and G(0) = I.
   When t* <= MARGIN_TOL the dual of the margin problem exposes the directions on which
   every solution of the non-strict LMI is singular (Borwein-Wolkowicz facial
   reduction); they are removed (linear equalities on the decision variables), and the
   margin is recomputed on the smaller face, until it is positive ("face margin").
   The removed directions are the part of the process nothing can learn or damp. For
   the paper's plant: per vertex the 3 standstill directions plus the unlearnable
   heading normal (4); with two or more distinct vertices in a sector also the heading
   direction (5), which forces zero position columns in K1, K2.
3. Gains. The gains come from the analytic centre of the normalised reduced LMI set,
   argmax sum log det(-LMI_j | face) + log det(Y) + log det(I - Y) + (same for Z):
   a unique point (no solver-dependent pick among the many feasible points), invariant
   under the symmetries of the vertex set, which is what makes the paper's zero pattern
   come out exactly (symmetric problem, unique centre => symmetric gains); it is the
   central point that interior-point feasibility solvers (the paper used SeDuMi) aim
   at. Computed by damped Newton in numpy (`_centre`), started from the max-margin point.
4. Check. The returned point is re-checked with numpy eigenvalues: every vertex LMI
   <= CHECK_TOL (non-strict), strictly negative on the face, Y, Z (or G_Y + G_Y',
   G_Z + G_Z') positive definite. A failed check raises JetracerError.

Lemma 3 form used (docs/theory.md §4, checked here): with AG = A G_Y + B N,
CG = C G_Y + D N, BG = B0 G_Z + B M, DG = D0 G_Z + D M, per-vertex Y_j, Z_j and common
G_Y, G_Z, N, M, eps > 0,

    Psi_j = [[eps (AG + AG'), eps CG',  Y_j - eps G_Y' + AG, BG             ],
             [eps CG,         -Z_j,     CG,                  DG             ],
             [*,              *,        -(G_Y + G_Y'),       0              ],
             [*,              *,        *,                   Z_j - G_Z - G_Z']] < 0,

K1 = N G_Y^-1, K2 = M G_Z^-1. Why it is sufficient: Psi = Psi0 + sym(U G V') with
G = diag(G_Y, G_Z), U = [[A_c, B0_c], [C_c, D0_c], [-I, 0], [0, -I]],
V = [[eps I, 0], [0, 0], [I, 0], [0, I]], Psi0 = [[0, 0, Y, 0], [0, -Z, 0, 0],
[Y, 0, 0, 0], [0, 0, 0, Z]]. Multiplying Psi < 0 by the basis [[I, 0], [0, I],
[A_c', C_c'], [B0_c', D0_c']] of ker U' (Finsler / projection lemma, necessity part)
gives [[A_c Y + Y A_c' + B0_c Z B0_c', Y C_c' + B0_c Z D0_c'], [*, D0_c Z D0_c' - Z]] < 0,
the Lyapunov condition of the dual process (A_c', C_c', B0_c', D0_c'), which has the
same transfer matrix transposed and hence the same stability along the pass. The
(3,3) and (4,4) blocks make G_Y + G_Y' > 0 and G_Z + G_Z' > Z > 0, so both are
invertible. eps is line-searched over EPS_GRID.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ilc import conic
from ilc.errors import JetracerError
from ilc.model import DLRP, b_matrix

#: t* above this counts as strictly feasible (the solvers' accuracy is about 1e-8).
MARGIN_TOL = 1e-6
#: non-strict re-check: largest eigenvalue of a vertex LMI at the returned point, relative
#: to the largest entry of that LMI.
CHECK_TOL = 1e-6
#: bound on the Euclidean norm of all decision entries (normalisation; never active).
NORM_BOUND = 1e3
#: eps values tried for Lemma 3 (in this order; ties keep the earlier one).
EPS_GRID = (1.0, 0.3, 3.0, 0.1, 10.0)
#: solvers tried in order when none is named.
DEFAULT_SOLVERS = ("CLARABEL", "SCS")
# A dual eigenvalue above this fraction of the largest one marks an exposed direction
# (the noise of interior-point duals here is ~1e-9; the exposed ones are >= 1e-3).
_EXPOSE_TOL = 1e-4
_MAX_REDUCTIONS = 8


@dataclass(frozen=True)
class DLRPPlant:
    """One vertex: a controlled DLRP, shapes A (n,n), B (n,m), B0 (n,p), C (p,n), D (p,m),
    D0 (p,p). Closed loop with u = K1 eta + K2 y_k: A + B K1, B0 + B K2, C + D K1, D0 + D K2.
    """

    A: np.ndarray
    B: np.ndarray
    B0: np.ndarray
    C: np.ndarray
    D: np.ndarray
    D0: np.ndarray

    @classmethod
    def from_ilc(cls, At: np.ndarray, Bt: np.ndarray, Ct: np.ndarray) -> DLRPPlant:
        """The ILC process of eq. (7)-(13): A = At, B = Bt, B0 = 0, C = -Ct At, D = -Ct Bt,
        D0 = I."""
        At, Bt, Ct = (np.asarray(a, float) for a in (At, Bt, Ct))
        p = Ct.shape[0]
        return cls(At, Bt, np.zeros((At.shape[0], p)), -Ct @ At, -Ct @ Bt, np.eye(p))

    @property
    def dims(self) -> tuple[int, int, int]:
        """(n states, m inputs, p pass-profile outputs)."""
        return self.A.shape[0], self.B.shape[1], self.C.shape[0]

    def closed_loop(self, K1: np.ndarray, K2: np.ndarray) -> DLRP:
        """The closed-loop DLRP for gains K1 (m,n), K2 (m,p)."""
        return DLRP(
            A=self.A + self.B @ K1,
            B0=self.B0 + self.B @ K2,
            C=self.C + self.D @ K1,
            D0=self.D0 + self.D @ K2,
        )


def ilc_vertices(thetas: Sequence[float]) -> list[DLRPPlant]:
    """The paper's plant (eq. 26-27: At = 0, Bt = B(theta), Ct = I3) at each heading (rad)."""
    return [DLRPPlant.from_ilc(np.zeros((3, 3)), b_matrix(float(th)), np.eye(3)) for th in thetas]


def lemma2_matrix(
    v: DLRPPlant, Y: np.ndarray, Z: np.ndarray, N: np.ndarray, M: np.ndarray
) -> np.ndarray:
    """The matrix of LMI (17) at one vertex (must be < 0), blocks (n, p, p)."""
    L11 = v.A @ Y + Y @ v.A.T + v.B @ N + N.T @ v.B.T
    L12 = v.B0 @ Z + v.B @ M
    L31 = v.C @ Y + v.D @ N
    L32 = v.D0 @ Z + v.D @ M
    return np.block([[L11, L12, L31.T], [L12.T, -Z, L32.T], [L31, L32, -Z]])


def lemma3_matrix(
    v: DLRPPlant,
    Y: np.ndarray,
    Z: np.ndarray,
    GY: np.ndarray,
    GZ: np.ndarray,
    N: np.ndarray,
    M: np.ndarray,
    eps: float,
) -> np.ndarray:
    """The extended matrix Psi of Lemma 3 (module docstring) at one vertex, blocks
    (n, p, n, p); must be < 0."""
    n, _, p = v.dims
    AG = v.A @ GY + v.B @ N
    CG = v.C @ GY + v.D @ N
    BG = v.B0 @ GZ + v.B @ M
    DG = v.D0 @ GZ + v.D @ M
    X13 = Y - eps * GY.T + AG
    return np.block(
        [
            [eps * (AG + AG.T), eps * CG.T, X13, BG],
            [eps * CG, -Z, CG, DG],
            [X13.T, CG.T, -(GY + GY.T), np.zeros((n, p))],
            [BG.T, DG.T, np.zeros((p, n)), Z - GZ - GZ.T],
        ]
    )


# ---------------------------------------------------------------------------------------
# Decision variables as one vector x; every LMI block is linear in x: S(x) = sum_k x_k F_k.


@dataclass(frozen=True)
class _Var:
    name: str
    shape: tuple[int, int]
    symmetric: bool

    def basis(self) -> list[np.ndarray]:
        """Orthonormal basis (Frobenius) of the matrix space."""
        r, c = self.shape
        out = []
        for i in range(r):
            for j in range(i if self.symmetric else 0, c):
                E = np.zeros(self.shape)
                if self.symmetric and i != j:
                    E[i, j] = E[j, i] = 1.0 / np.sqrt(2.0)
                else:
                    E[i, j] = 1.0
                out.append(E)
        return out


@dataclass(frozen=True)
class _Block:
    """S(x) = coeff . x, symmetric (d, d). kind 'cone': S >= t I on the face (margin);
    'upper': S <= I (normalisation); 'psd': S >= 0 (the gain check's LMIs)."""

    name: str
    coeff: np.ndarray  # (nv, d, d)
    kind: str


@dataclass
class _System:
    variables: list[_Var]
    blocks: list[_Block]
    offsets: dict[str, slice] = field(default_factory=dict)

    @property
    def nv(self) -> int:
        return sum(len(v.basis()) for v in self.variables)

    def unpack(self, x: np.ndarray) -> dict[str, np.ndarray]:
        out = {}
        for v in self.variables:
            sl = self.offsets[v.name]
            out[v.name] = np.tensordot(x[sl], np.array(v.basis()), axes=1)
        return out


def _build(
    variables: list[_Var],
    blocks: Callable[[dict[str, np.ndarray]], list[tuple[str, np.ndarray, str]]],
) -> _System:
    """Coefficient tensors of the blocks, by evaluating them at every basis vector."""
    offsets, k = {}, 0
    bases = []
    for v in variables:
        b = v.basis()
        offsets[v.name] = slice(k, k + len(b))
        bases.append((v, b))
        k += len(b)
    nv = k
    zero = {v.name: np.zeros(v.shape) for v in variables}
    evals = []
    for v, b in bases:
        for E in b:
            evals.append(blocks({**zero, v.name: E}))
    spec = blocks(zero)
    out = []
    for i, (name, _, kind) in enumerate(spec):
        coeff = np.stack([evals[k][i][1] for k in range(nv)])
        out.append(_Block(name, coeff, kind))
    return _System(variables, out, offsets)


def _lemma2_system(vertices: Sequence[DLRPPlant]) -> _System:
    n, m, p = vertices[0].dims
    variables = [
        _Var("Y", (n, n), True),
        _Var("Z", (p, p), True),
        _Var("N", (m, n), False),
        _Var("M", (m, p), False),
    ]

    def blocks(d: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, str]]:
        out = [
            (f"lmi{j}", -lemma2_matrix(v, d["Y"], d["Z"], d["N"], d["M"]), "cone")
            for j, v in enumerate(vertices)
        ]
        out += [("Y", d["Y"], "cone"), ("Z", d["Z"], "cone")]
        out += [("Y<=I", d["Y"], "upper"), ("Z<=I", d["Z"], "upper")]
        return out

    return _build(variables, blocks)


def _lemma3_system(vertices: Sequence[DLRPPlant], eps: float) -> _System:
    n, m, p = vertices[0].dims
    J = len(vertices)
    variables = [_Var(f"Y{j}", (n, n), True) for j in range(J)]
    variables += [_Var(f"Z{j}", (p, p), True) for j in range(J)]
    variables += [
        _Var("GY", (n, n), False),
        _Var("GZ", (p, p), False),
        _Var("N", (m, n), False),
        _Var("M", (m, p), False),
    ]

    def blocks(d: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, str]]:
        out = [
            (
                f"lmi{j}",
                -lemma3_matrix(v, d[f"Y{j}"], d[f"Z{j}"], d["GY"], d["GZ"], d["N"], d["M"], eps),
                "cone",
            )
            for j, v in enumerate(vertices)
        ]
        out += [(f"Y{j}", d[f"Y{j}"], "cone") for j in range(J)]
        out += [(f"Z{j}", d[f"Z{j}"], "cone") for j in range(J)]
        out += [(f"Y{j}<=I", d[f"Y{j}"], "upper") for j in range(J)]
        out += [(f"Z{j}<=I", d[f"Z{j}"], "upper") for j in range(J)]
        return out

    return _build(variables, blocks)


def _complement(V: np.ndarray, d: int) -> np.ndarray:
    """Orthonormal basis of the orthogonal complement of range(V) in R^d."""
    if V.shape[1] == 0:
        return np.eye(d)
    u, s, _ = np.linalg.svd(V, full_matrices=True)
    rank = int(np.sum(s > 1e-9 * s[0]))
    return u[:, rank:]


@dataclass
class _Face:
    """The current face: x = T xi; block b restricted to range(U_b), with S_b(x) V_b = 0."""

    T: np.ndarray
    U: list[np.ndarray]
    V: list[np.ndarray]


def _restricted(block: _Block, face: _Face, b: int) -> np.ndarray:
    """Matrix G (d*d, r) with vec_F(U_b' S_b(T xi) U_b) = G xi (U = I for 'upper' blocks)."""
    U = face.U[b] if block.kind == "cone" else np.eye(block.coeff.shape[1])
    G = np.einsum("kij,kr->rij", block.coeff, face.T)
    G = np.einsum("ia,rij,jb->rab", U, G, U)
    d = U.shape[1]
    # G is symmetric in (a, b), so row- and column-major flattening agree.
    return G.reshape(G.shape[0], d * d).T


@dataclass(frozen=True)
class _Solved:
    value: float
    xi: np.ndarray
    duals: list[np.ndarray | None]
    solver: str
    status: str


def _margin(system: _System, face: _Face, solvers: Sequence[str]) -> _Solved:
    """max t: S_b >= t I on the face for 'cone' blocks, S_b <= I for 'upper' blocks, with the
    first solver that returns optimal(_inaccurate); JetracerError otherwise.

    Decision vector (xi, t), xi (r,) the face's coordinates; the problem goes to the solver
    as data (ilc.conic)."""
    r = face.T.shape[1]
    live, cones = [], []  # live: (block index, cone index) of the 'cone' blocks
    for b, blk in enumerate(system.blocks):
        G = _restricted(blk, face, b)
        if not G.shape[0]:
            continue
        d = int(round(np.sqrt(G.shape[0])))
        F = np.zeros((r + 1, d, d))
        F[:r] = G.T.reshape(r, d, d)
        if blk.kind == "cone":  # S - t I >= 0
            F[r] = -np.eye(d)
            live.append((b, len(cones)))
            cones.append(conic.psd_cone(np.zeros((d, d)), F))
        else:  # I - S >= 0
            cones.append(conic.psd_cone(np.eye(d), -F))
    # ||xi|| <= NORM_BOUND
    A = np.zeros((r + 1, r + 1))
    A[1:, :r] = np.eye(r)
    cones.append(conic.Cone("soc", np.r_[NORM_BOUND, np.zeros(r)], A))
    c = np.zeros(r + 1)
    c[r] = -1.0
    errors = []
    for name in solvers:
        try:
            sol = conic.solve(c, cones, name)
        except conic.SolverFailed as exc:
            errors.append(f"{name}: {exc}")
            continue
        if sol.status in conic.OK:
            break
        errors.append(f"{name}: {sol.status}")
    else:
        raise JetracerError(
            "the SDP solver failed on the LMI design (" + "; ".join(errors) + "); "
            "try another solver (solver='SCS') or fewer vertices"
        )
    duals: list[np.ndarray | None] = [None] * len(system.blocks)
    for b, i in live:
        duals[b] = np.asarray(sol.duals[i])
    return _Solved(float(sol.x[r]), np.asarray(sol.x[:r]), duals, sol.solver, sol.status)


def _centre(system: _System, face: _Face, xi0: np.ndarray) -> tuple[np.ndarray, int]:
    """Analytic centre on the face: argmax phi(xi) = sum_cone log det S_b + sum_upper
    log det(I - S_b), by damped Newton (Boyd & Vandenberghe 2004, sec. 9.5 and 11.2) from
    the strictly feasible point xi0. Returns (xi, Newton steps).

    Done in numpy, not by an SDP solver: phi is smooth and the problem tiny, and interior-
    point solvers stall on the thin sets of barely feasible designs.
    """
    mats = []
    for b, blk in enumerate(system.blocks):
        G = _restricted(blk, face, b)
        if G.shape[0]:
            d = int(round(np.sqrt(G.shape[0])))
            F = G.T.reshape(-1, d, d)
            mats.append((F, blk.kind == "cone"))
    r = face.T.shape[1]

    def slack(xi: np.ndarray) -> list[np.ndarray] | None:
        out = []
        for F, cone in mats:
            S = np.tensordot(xi, F, axes=1)
            S = S if cone else np.eye(S.shape[0]) - S
            try:
                out.append(np.linalg.cholesky((S + S.T) / 2))
            except np.linalg.LinAlgError:
                return None
        return out

    def phi(chols: list[np.ndarray]) -> float:
        return float(sum(2.0 * np.log(np.diag(L)).sum() for L in chols))

    xi = np.asarray(xi0, float).copy()
    chols = slack(xi)
    if chols is None:
        raise JetracerError("internal: the analytic centre needs a strictly feasible start")
    for it in range(100):
        g = np.zeros(r)
        H = np.zeros((r, r))
        for (F, cone), L in zip(mats, chols, strict=True):
            # A_k = L^-1 F_k L^-T; d phi = +-tr A_k, d2 phi = -<A_k, A_l>.
            X = np.linalg.solve(L, F)  # (r, d, d): L^-1 F_k
            A = np.linalg.solve(L, X.transpose(0, 2, 1)).transpose(0, 2, 1)
            sign = 1.0 if cone else -1.0
            g += sign * np.trace(A, axis1=1, axis2=2)
            Af = A.reshape(r, -1)
            H -= Af @ Af.T
        w = np.linalg.eigvalsh(-H)
        if w[0] <= 1e-12 * max(w[-1], 1e-300):
            raise JetracerError(
                "the LMI does not determine the gains: some decision direction changes no "
                "LMI block (e.g. N along the kernel of B); check the vertices"
            )
        step = np.linalg.solve(-H, g)
        dec2 = float(g @ step)
        if dec2 < 1e-20:
            return xi, it
        if dec2 < 1e-8:
            # quadratic region: full steps (a line search cannot see gains below rounding);
            # each squares the error, so one or two reach rounding level.
            c = slack(xi + step)
            if c is None:
                return xi, it
            xi, chols = xi + step, c
            continue
        f0, s = phi(chols), 1.0
        while s > 1e-12:
            trial = xi + s * step
            c = slack(trial)
            if c is not None and phi(c) >= f0 + 0.25 * s * dec2:
                xi, chols = trial, c
                break
            s *= 0.5
        else:
            return xi, it
    return xi, 100


@dataclass(frozen=True)
class FaceReduction:
    """What facial reduction removed: per vertex LMI, the dimension of the subspace on which
    every solution of the non-strict LMI is singular (0: none removed)."""

    removed_dims: tuple[int, ...]
    steps: int


def _reduce(system: _System, solvers: Sequence[str]) -> tuple[_Face, float, _Solved, FaceReduction]:
    """Margin on the full problem, then facial reduction until the face margin is positive."""
    nv = system.nv
    dims = [blk.coeff.shape[1] for blk in system.blocks]
    face = _Face(np.eye(nv), [np.eye(d) for d in dims], [np.zeros((d, 0)) for d in dims])
    full_margin = None
    for step in range(_MAX_REDUCTIONS + 1):
        sol = _margin(system, face, solvers)
        if full_margin is None:
            full_margin = sol.value
        if sol.value > MARGIN_TOL:
            break
        if step == _MAX_REDUCTIONS:
            raise JetracerError(
                f"facial reduction did not reach a strictly feasible face in {step} steps; "
                "the LMI is numerically ill-posed for these vertices"
            )
        face = _expose(system, face, sol)
    lmi_blocks = [b for b, blk in enumerate(system.blocks) if blk.name.startswith("lmi")]
    fr = FaceReduction(tuple(face.V[b].shape[1] for b in lmi_blocks), step)
    return face, float(full_margin), sol, fr


def _expose(system: _System, face: _Face, sol: _Solved) -> _Face:
    """One facial-reduction step from the dual of a margin problem with t* <= 0.

    The dual gives W_b >= 0 (not all zero) with sum_b <S_b(x), W_b> = 0 on the face for
    every x; at any feasible point each term is >= 0, so S_b(x) W_b = 0: range(W_b) is
    in the kernel of every feasible S_b. Interior-point duals of such degenerate problems
    are accurate to about the square root of the solver tolerance, so only the number of
    directions is read from the dual; the directions themselves are then polished
    (`_polish`) until S_b(x) V_b = 0 holds to rounding error on the whole face.
    """
    scale = max(
        (np.linalg.eigvalsh(W).max() for W in sol.duals if W is not None and W.size), default=0.0
    )
    if not scale > 0.0:
        raise JetracerError(
            "the LMI margin is not positive but the solver gave no certificate; "
            "the design is numerically ill-posed for these vertices"
        )
    V = [v.copy() for v in face.V]
    grew = False
    for b, blk in enumerate(system.blocks):
        W = sol.duals[b] if blk.kind == "cone" else None
        if W is None or W.size == 0:
            continue
        w, vec = np.linalg.eigh((W + W.T) / 2)
        sel = vec[:, w > _EXPOSE_TOL * scale]
        if sel.shape[1] == 0:
            continue
        if not blk.name.startswith("lmi"):
            raise JetracerError(
                f"the strict LMI is infeasible: the solver's dual certificate (to its tolerance) "
                f"leaves only solutions with a singular {blk.name}, so gains K = N "
                f"{blk.name.rstrip('0123456789')}^-1 would be unbounded or ill-conditioned; no "
                "common gain pair is certified for these vertices (try Lemma 3, or fewer or "
                "closer vertices)"
            )
        V[b] = np.linalg.qr(np.hstack([V[b], face.U[b] @ sel]))[0]
        grew = True
    if not grew:
        raise JetracerError(
            "the LMI margin is not positive but facial reduction found no direction to "
            "remove; the design is numerically ill-posed for these vertices"
        )
    T, V = _polish(system, V)
    if T.shape[1] == 0:
        raise JetracerError("the LMI is infeasible: only the zero point solves it")
    U = [_complement(V[b], blk.coeff.shape[1]) for b, blk in enumerate(system.blocks)]
    return _Face(T, U, V)


def _equality_map(system: _System, V: list[np.ndarray]) -> np.ndarray:
    """Rows of the linear map x -> (S_b(x) V_b)_b."""
    rows = [
        np.einsum("kij,jv->ivk", blk.coeff, V[b]).reshape(-1, system.nv)
        for b, blk in enumerate(system.blocks)
        if V[b].shape[1]
    ]
    return np.vstack(rows)


def _svd(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full SVD; LAPACK's divide-and-conquer (gesdd) occasionally fails to converge on these
    rank-deficient maps, then the slower QR-iteration driver (gesvd) is used."""
    try:
        return np.linalg.svd(M)
    except np.linalg.LinAlgError:
        import scipy.linalg

        return scipy.linalg.svd(M, lapack_driver="gesvd")


def _als(
    system: _System, V: list[np.ndarray], rank: int, iters: int, target: float
) -> tuple[np.ndarray, list[np.ndarray], float]:
    """Alternating least squares at a fixed rank of the equality map (see `_polish`);
    returns T, V and the final relative squared residual."""
    k = [v.shape[1] for v in V]
    W = [v.copy() for v in V]
    T = np.eye(system.nv)
    resid = np.inf
    for _ in range(iters):
        vt = _svd(_equality_map(system, W))[2]
        T = vt[rank:].T
        resid = 0.0
        for b, blk in enumerate(system.blocks):
            if k[b] == 0:
                continue
            F = np.einsum("kij,kr->rij", blk.coeff, T)
            H = np.einsum("rij,rjl->il", F, F)
            w, vec = np.linalg.eigh(H)
            W[b] = vec[:, : k[b]]
            resid = max(resid, float(max(w[: k[b]].sum(), 0.0)) / max(float(w[-1]), 1e-300))
        if resid < target:
            break
    return T, W, resid


def _polish(system: _System, V: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Make the exposed directions exact: T (orthonormal, nv x r) and V_b (d_b x k_b, k_b
    fixed) minimising the relative residual of S_b(T xi) V_b = 0, by alternating least
    squares (given V, T = the smallest right singular vectors of the equality map; given T,
    V_b = the smallest eigenvectors of sum_i S_b(T e_i)^2).

    The rank of the equality map is not known exactly from ~1e-5-accurate directions: the
    candidates are the ranks where its singular values drop by 100x or more. Too small a
    rank stalls at a residual of order the dropped singular value squared (>= 1e-10 here);
    the smallest candidate that goes below 1e-16 is taken (a larger rank would
    over-constrain the face) and iterated to rounding level (the rate is linear).
    """
    s = _svd(_equality_map(system, V))[1]
    s = s / max(s[0], 1e-300)
    n_big = int(np.sum(s > 1e-13))
    candidates = [r for r in range(1, n_big) if s[r] < 1e-2 * s[r - 1]] + [n_big]
    for rank in candidates:
        T, W, resid = _als(system, V, rank, 400, 1e-16)
        if resid < 1e-16:
            T, W, resid = _als(system, W, rank, 2000, 1e-28)
            return T, W
    raise JetracerError(
        "facial reduction could not make the exposed directions exact; the design is "
        "numerically ill-posed for these vertices (try solver='SCS')"
    )


@dataclass(frozen=True)
class LMIResult:
    """A synthesized gain pair and the evidence for it.

    K1 (m, n), K2 (m, p): the gains. margin: t* of the full LMI under the normalisation of
    the module docstring (dimensionless; <= MARGIN_TOL: only non-strictly feasible).
    face_margin: the same on the face left after facial reduction (= margin when nothing
    was removed). removed_dims: per vertex, the dimension removed by facial reduction.
    lmi_max_eig: largest eigenvalue over all vertex LMIs at the returned point, relative
    to the LMI's largest entry (<= CHECK_TOL; < -MARGIN_TOL-ish when strictly feasible).
    face_max_eig: the same restricted to the face (< 0). lyapunov: the matrices found
    (Y, Z, N, M for Lemma 2; also Y_j, Z_j, G_Y, G_Z for Lemma 3).
    """

    lemma: int
    K1: np.ndarray
    K2: np.ndarray
    margin: float
    face_margin: float
    strictly_feasible: bool
    removed_dims: tuple[int, ...]
    reduction_steps: int
    centre_steps: int
    lmi_max_eig: float
    face_max_eig: float
    eps: float | None
    solver: str
    status: str
    lyapunov: dict[str, np.ndarray]


def resolve_solvers(solver: str | None) -> tuple[str, ...]:
    """The solvers to try, in order: the named one, or DEFAULT_SOLVERS. Clarabel is used
    directly (ilc.conic, no cvxpy import); any other name is checked against cvxpy's
    installed solvers (SCS, the default's fallback, is checked when it is first needed)."""
    if solver is None:
        if conic.clarabel_installed():
            return DEFAULT_SOLVERS
        return tuple(s for s in DEFAULT_SOLVERS if s in conic.installed_solvers())
    name = str(solver).upper()
    if name == "CLARABEL" and conic.clarabel_installed():
        return (name,)
    if name not in conic.installed_solvers():
        raise JetracerError(
            f"solver {solver!r} is not installed; installed: {', '.join(conic.installed_solvers())}"
        )
    return (name,)


def _check_vertices(vertices: Sequence[DLRPPlant]) -> None:
    if len(vertices) == 0:
        raise JetracerError("the polytope needs at least one vertex")
    dims = {v.dims for v in vertices}
    if len(dims) != 1:
        raise JetracerError(f"all vertices need the same dimensions (n, m, p); got {dims}")
    for v in vertices:
        for name in ("A", "B", "B0", "C", "D", "D0"):
            if not np.all(np.isfinite(getattr(v, name))):
                raise JetracerError(f"vertex matrix {name} has non-finite entries")


@dataclass(frozen=True)
class _Reduced:
    system: _System
    face: _Face
    margin: float
    face_sol: _Solved
    fr: FaceReduction


def _finish(
    red: _Reduced,
    lmi_of: Callable[[dict[str, np.ndarray], int], np.ndarray],
    gains_of: Callable[[dict[str, np.ndarray]], tuple[np.ndarray, np.ndarray]],
    lemma: int,
    eps: float | None,
) -> LMIResult:
    """Analytic centre on the face, gains, and the numpy re-check."""
    system, face = red.system, red.face
    # Halving the max-margin point keeps 'cone' blocks >= t/2 I and makes S <= I/2 < I.
    xi, steps = _centre(system, face, red.face_sol.xi / 2.0)
    x = face.T @ xi
    if np.linalg.norm(x) > 0.999 * NORM_BOUND:
        raise JetracerError(
            "the analytic centre lies on the norm bound of the decision variables: the LMI "
            "set is unbounded in some direction (gains not determined); check the vertices"
        )
    d = system.unpack(x)
    K1, K2 = gains_of(d)
    # numpy re-check (docs/theory.md §11: status optimal is not proof).
    lmi_blocks = [b for b, blk in enumerate(system.blocks) if blk.name.startswith("lmi")]
    worst, worst_face = -np.inf, -np.inf
    for j, b in enumerate(lmi_blocks):
        L = lmi_of(d, j)
        L = (L + L.T) / 2
        scale = max(np.abs(L).max(), 1e-300)
        worst = max(worst, np.linalg.eigvalsh(L).max() / scale)
        U = face.U[b]
        if U.shape[1]:
            worst_face = max(worst_face, np.linalg.eigvalsh(U.T @ L @ U).max() / scale)
    pos = [b.name for b in system.blocks if b.kind == "cone" and not b.name.startswith("lmi")]
    min_pos = min(np.linalg.eigvalsh(d[name]).min() for name in pos)
    if not (worst <= CHECK_TOL and worst_face < 0.0 and min_pos > 0.0):
        raise JetracerError(
            f"the LMI point fails the numpy re-check (largest LMI eigenvalue {worst:.3g}, "
            f"on the face {worst_face:.3g}, smallest Lyapunov eigenvalue {min_pos:.3g}); "
            "try solver='SCS'"
        )
    if not (np.all(np.isfinite(K1)) and np.all(np.isfinite(K2))):
        raise JetracerError("the LMI gave non-finite gains")
    if max(np.abs(K1).max(), np.abs(K2).max()) < 1e-9:
        raise JetracerError(
            "the only gains the LMI certifies are zero: nothing can be learned on this polytope"
        )
    return LMIResult(
        lemma=lemma,
        K1=K1,
        K2=K2,
        margin=red.margin,
        face_margin=red.face_sol.value,
        strictly_feasible=bool(red.margin > MARGIN_TOL),
        removed_dims=red.fr.removed_dims,
        reduction_steps=red.fr.steps,
        centre_steps=steps,
        lmi_max_eig=float(worst),
        face_max_eig=float(worst_face),
        eps=eps,
        solver=red.face_sol.solver,
        status=red.face_sol.status,
        lyapunov=d,
    )


def _prepare(system: _System, solvers: Sequence[str]) -> _Reduced:
    face, margin, sol, fr = _reduce(system, solvers)
    return _Reduced(system, face, margin, sol, fr)


def synthesize_lemma2(vertices: Sequence[DLRPPlant], solver: str | None = None) -> LMIResult:
    """Common K1, K2 over the vertices from LMI (17)-(18): K1 = N Y^-1, K2 = M Z^-1.

    Steps (margin, facial reduction, analytic centre, numpy re-check) as in the module
    docstring. Raises JetracerError when the design is truly infeasible (Y or Z forced
    singular, only zero gains) or the solver fails.
    """
    _check_vertices(vertices)
    solvers = resolve_solvers(solver)
    system = _lemma2_system(vertices)

    def lmi_of(d, j):
        return lemma2_matrix(vertices[j], d["Y"], d["Z"], d["N"], d["M"])

    def gains_of(d):
        return d["N"] @ np.linalg.inv(d["Y"]), d["M"] @ np.linalg.inv(d["Z"])

    return _finish(_prepare(system, solvers), lmi_of, gains_of, 2, None)


def _eps_key(red: _Reduced) -> tuple[int, int]:
    """Order of Lemma 3 candidates in the eps search: margin (0 when not strict), then face
    margin, both in units of MARGIN_TOL."""
    margin = red.margin if red.margin > MARGIN_TOL else 0.0
    return round(margin / MARGIN_TOL), round(red.face_sol.value / MARGIN_TOL)


def synthesize_lemma3(
    vertices: Sequence[DLRPPlant], solver: str | None = None, eps: float | None = None
) -> LMIResult:
    """Common K1, K2 from the extended LMI of Lemma 3 (module docstring) with per-vertex
    Y_j, Z_j: K1 = N G_Y^-1, K2 = M G_Z^-1.

    eps None: line search over EPS_GRID on the margins (largest margin, then largest face
    margin; ties keep the earlier grid value), then the analytic centre for the chosen eps.
    Raises JetracerError when infeasible for every eps.
    """
    _check_vertices(vertices)
    solvers = resolve_solvers(solver)
    grid = EPS_GRID if eps is None else (float(eps),)
    if any(not (np.isfinite(e) and e > 0.0) for e in grid):
        raise JetracerError(f"eps must be a positive number, got {eps!r}")
    candidates: list[tuple[tuple[int, int], int, float, _Reduced]] = []
    errors = []
    for i, e in enumerate(grid):
        try:
            red = _prepare(_lemma3_system(vertices, e), solvers)
        except JetracerError as exc:
            errors.append(f"eps={e:g}: {exc}")
            continue
        candidates.append((_eps_key(red), -i, e, red))
    candidates.sort(key=lambda c: (c[0], c[1]), reverse=True)
    for _, _, e, red in candidates:

        def lmi_of(d, j, e=e):
            return lemma3_matrix(
                vertices[j], d[f"Y{j}"], d[f"Z{j}"], d["GY"], d["GZ"], d["N"], d["M"], e
            )

        def gains_of(d):
            return d["N"] @ np.linalg.inv(d["GY"]), d["M"] @ np.linalg.inv(d["GZ"])

        try:
            return _finish(red, lmi_of, gains_of, 3, e)
        except JetracerError as exc:
            errors.append(f"eps={e:g}: {exc}")
    raise JetracerError("Lemma 3 LMI has no solution for any eps: " + " | ".join(errors))


def synthesize(
    vertices: Sequence[DLRPPlant],
    lemma: int = 2,
    solver: str | None = None,
    eps: float | None = None,
) -> LMIResult:
    """Common gains K1, K2 for a polytope of vertices by Lemma 2 or Lemma 3."""
    if lemma == 2:
        if eps is not None:
            raise JetracerError("eps applies to Lemma 3 only")
        return synthesize_lemma2(vertices, solver)
    if lemma == 3:
        return synthesize_lemma3(vertices, solver, eps)
    raise JetracerError(f"lemma must be 2 or 3, got {lemma!r}")


@dataclass(frozen=True)
class GainCheck:
    """Whether given gains K1, K2 lie in the non-strict LMI (17) set: the largest t with
    LMI_j(Y, Z, K1 Y, K2 Z) <= 0 at every vertex, t I <= Y <= I, t I <= Z <= I (found by
    an SDP in Y, Z, which is linear once the gains are fixed), and the largest eigenvalue
    of the LMIs at that point relative to their largest entry (numpy re-check).
    holds: t > MARGIN_TOL and max_eig <= CHECK_TOL."""

    t: float
    max_eig: float
    Y: np.ndarray
    Z: np.ndarray

    @property
    def holds(self) -> bool:
        return bool(self.t > MARGIN_TOL and self.max_eig <= CHECK_TOL)


def _gain_check_system(vertices: Sequence[DLRPPlant], K1: np.ndarray, K2: np.ndarray) -> _System:
    """Lemma 2 with N = K1 Y, M = K2 Z: blocks -LMI_j ('psd', >= 0), Y, Z ('cone', >= t I)
    and Y, Z <= I ('upper'), linear in the coordinates of Y and Z."""
    n, _, p = vertices[0].dims
    variables = [_Var("Y", (n, n), True), _Var("Z", (p, p), True)]

    def blocks(d: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray, str]]:
        Y, Z = d["Y"], d["Z"]
        out = [(f"lmi{j}", -lemma2_matrix(v, Y, Z, K1 @ Y, K2 @ Z), "psd") for j, v in
               enumerate(vertices)]  # fmt: skip
        out += [("Y", Y, "cone"), ("Z", Z, "cone"), ("Y<=I", Y, "upper"), ("Z<=I", Z, "upper")]
        return out

    return _build(variables, blocks)


def check_gains(
    vertices: Sequence[DLRPPlant], K1: np.ndarray, K2: np.ndarray, solver: str | None = None
) -> GainCheck:
    """Lemma 2 with the gains fixed (N = K1 Y, M = K2 Z): is (K1, K2) one of the gain pairs
    the non-strict LMI allows? See GainCheck. Decision vector: the coordinates of Y, Z and
    t; the SDP goes to the solver as data (ilc.conic)."""
    _check_vertices(vertices)
    n, m, p = vertices[0].dims
    K1, K2 = np.asarray(K1, float), np.asarray(K2, float)
    system = _gain_check_system(vertices, K1, K2)
    nv = system.nv
    cones = []
    for blk in system.blocks:
        d = blk.coeff.shape[1]
        F = np.zeros((nv + 1, d, d))
        F[:nv] = blk.coeff
        if blk.kind == "upper":  # I - S >= 0
            cones.append(conic.psd_cone(np.eye(d), -F))
            continue
        if blk.kind == "cone":  # S - t I >= 0
            F[nv] = -np.eye(d)
        cones.append(conic.psd_cone(np.zeros((d, d)), F))
    c = np.zeros(nv + 1)
    c[nv] = -1.0
    status = "not solved"
    for name in resolve_solvers(solver):
        try:
            sol = conic.solve(c, cones, name)
        except conic.SolverFailed:
            continue
        status = sol.status
        if status in conic.OK:
            vals = system.unpack(sol.x[:nv])
            Yv, Zv = vals["Y"], vals["Z"]
            worst = -np.inf
            for v in vertices:
                L = lemma2_matrix(v, Yv, Zv, K1 @ Yv, K2 @ Zv)
                L = (L + L.T) / 2
                worst = max(worst, np.linalg.eigvalsh(L).max() / max(np.abs(L).max(), 1e-300))
            return GainCheck(float(sol.x[nv]), float(worst), Yv, Zv)
        if status in (conic.INFEASIBLE, conic.INFEASIBLE_INACCURATE):
            return GainCheck(-np.inf, np.inf, np.zeros((n, n)), np.zeros((p, p)))
    raise JetracerError(f"the Lemma 2 gain check could not be solved ({status})")
