"""Independent certificates for given gains K1, K2: what is guaranteed and what is not.

Nothing here depends on how the gains were made (LMI, paper, hand-tuned). For one heading
(or any ILC process At, Bt, Ct) `certify` checks

- the rank condition (15)-(16): rank [zI - I, Ct Bt] = p for all z, i.e. rank(Ct Bt) = p;
  where it fails, the left null space w of Ct Bt is the unlearnable error direction
  (w' e_{k+1} = w' e_k for every K1, K2; for the paper's plant w = [-sin th, cos th, 0]);
- rho(I - Ct Bt K2), the trial-to-trial learning matrix (D0 of the DLRP);
- the spectrum of A_c = At + Bt K1 (stability within a trial);
- Lemma 1's frequency test: rho(D0) < 1, A_c Hurwitz, max over w of the spectral radius of
  G(iw) = C_c (iwI - A_c)^-1 B0_c + D0_c below 1, with G(0) as a limit where A_c is singular;
- an analysis LMI: the DLRP Lyapunov condition with the gains fixed.

Frequency grid (`FREQ_GRID`): w = 0 (limit), 401 log-spaced points 1e-4..1e4 rad/s, w = inf
(G(inf) = D0), then a bounded scalar refinement in log w between the neighbours of the
largest grid value.

Structural fact (found while building this, beyond docs/theory.md §5): for every ILC process of the
form (13), whatever At, Bt, Ct, K1, K2, C_c = -Ct A_c and D0_c = I - Ct B0_c, so every
(eta, e) with A_c eta + B0_c e = 0 is a standstill (eta' = 0, e_{k+1} = e_k): Lemma 1's
characteristic polynomial vanishes at (s, z) = (0, 1), G(0) = I wherever the limit exists,
and the strict Lyapunov LMI is infeasible. Stability along the pass (an infinite-pass
notion) is therefore never certified for the D-type law (12); what makes ILC converge on
a finite pass is e_k(0) = 0 and, for the car, the nonlinear coupling theta -> (x, y).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ilc import conic
from ilc.errors import JetracerError
from ilc.model import DLRP, closed_loop_process, open_loop_process

#: log-spaced frequency grid of the frequency test (rad/s); w = 0 and w = inf are added.
FREQ_GRID = np.logspace(-4.0, 4.0, 401)
#: a guarantee must hold by more than this (rho < 1 - TOL, max Re < -TOL, margin > TOL).
TOL = 1e-9
#: analysis-LMI margin above this counts as a Lyapunov certificate (solver accuracy ~1e-8).
LYAP_TOL = 1e-6
_TIE = 1e-12
#: headings per sector in the sector-level certificate (plus the polytope vertices).
SECTOR_GRID = 9


def _c(z: complex) -> list[float]:
    return [float(np.real(z)), float(np.imag(z))]


def _rho_G(dlrp: DLRP, omegas: np.ndarray) -> np.ndarray:
    """Spectral radius of G(iw) for each w > 0 (rad/s); inf where iw is a pole."""
    n = dlrp.A.shape[0]
    s = 1j * np.asarray(omegas, float)
    M = s[:, None, None] * np.eye(n) - dlrp.A[None]
    out = np.full(len(s), np.inf)
    ok = np.abs(np.linalg.det(M)) > 1e-300
    if np.any(ok):
        X = np.linalg.solve(M[ok], np.broadcast_to(dlrp.B0, (int(ok.sum()), *dlrp.B0.shape)))
        G = dlrp.C[None] @ X + dlrp.D0[None]
        out[ok] = np.abs(np.linalg.eigvals(G)).max(axis=1)
    return out


def g_at_zero(dlrp: DLRP) -> np.ndarray | None:
    """G(0) = lim_{w -> 0} G(iw); None where the limit does not exist (pole at s = 0).

    A_c nonsingular: D0 - C A^-1 B0. A_c singular: with A = sum_i lambda_i v_i w_i'
    (diagonalisable), the zero modes contribute C v_i w_i' B0 / s, which must vanish; the
    limit is then D0 - sum_{lambda_i != 0} C v_i w_i' B0 / lambda_i.
    """
    A, B0, C, D0 = dlrp.A, dlrp.B0, dlrp.C, dlrp.D0
    scale = max(1.0, float(np.abs(A).max()))
    if np.linalg.cond(A) < 1e12:
        return D0 - C @ np.linalg.solve(A, B0)
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) > 1e10:
        return None  # defective: not handled, report no limit
    W = np.linalg.inv(V)
    zero = np.abs(lam) <= 1e-9 * scale
    res0 = (C @ V[:, zero]) @ (W[zero] @ B0)
    if np.abs(res0).max(initial=0.0) > 1e-9 * max(1.0, np.abs(C).max() * np.abs(B0).max()):
        return None
    nz = ~zero
    G0 = D0 - (C @ V[:, nz]) @ np.diag(1.0 / lam[nz]) @ (W[nz] @ B0)
    return np.real_if_close(G0, tol=1e6).real


@dataclass(frozen=True)
class FrequencyTest:
    """Lemma 1 (stability along the pass, necessary and sufficient) for one DLRP.

    rho_D0: spectral radius of D0 (= G at w = inf). state_max_real: largest real part of
    eig(A) (1/s). max_rho_G: sup over w >= 0 of rho(G(iw)), at omega_at_max (rad/s; 0 for
    the limit at w = 0, inf for D0). G0: G(0) as a limit, None when G has a pole at 0.
    """

    rho_D0: float
    state_max_real: float
    max_rho_G: float
    omega_at_max: float
    G0: np.ndarray | None

    @property
    def passes(self) -> bool:
        return bool(
            self.rho_D0 < 1.0 - TOL and self.state_max_real < -TOL and self.max_rho_G < 1.0 - TOL
        )


def frequency_test(dlrp: DLRP, omegas: np.ndarray | None = None) -> FrequencyTest:
    """Lemma 1's test on the grid w = 0 (limit), `omegas` (rad/s, default FREQ_GRID), inf,
    refined around the maximum."""
    omegas = FREQ_GRID if omegas is None else np.asarray(omegas, float)
    rho_D0 = float(np.abs(np.linalg.eigvals(dlrp.D0)).max())
    state_max_real = float(np.linalg.eigvals(dlrp.A).real.max())
    G0 = g_at_zero(dlrp)
    rho0 = np.inf if G0 is None else float(np.abs(np.linalg.eigvals(G0)).max())
    r = _rho_G(dlrp, omegas)
    # Ties within _TIE (flat maxima, e.g. rho = 1 at every w) go to the lowest frequency,
    # so the reported location does not depend on rounding noise.
    i = int(np.argmax(r >= r.max() - _TIE))
    best, w_best = float(r[i]), float(omegas[i])
    if np.isfinite(best) and 0 < i < len(omegas) - 1:
        lo, hi = np.log10(omegas[i - 1]), np.log10(omegas[i + 1])
        from scipy.optimize import minimize_scalar  # ~0.5 s to import: only when used

        opt = minimize_scalar(
            lambda lw: -float(_rho_G(dlrp, np.array([10.0**lw]))[0]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-6},
        )
        if -opt.fun > best + _TIE:
            best, w_best = float(-opt.fun), float(10.0**opt.x)
    if rho0 >= best - _TIE:
        best, w_best = max(best, rho0), 0.0
    if rho_D0 > best + _TIE:
        best, w_best = rho_D0, np.inf
    return FrequencyTest(rho_D0, state_max_real, best, w_best, G0)


# ---------------------------------------------------------------------------------------
# Analysis LMI: V = eta' P1 eta + e' P2 e decreases along the pass for every DLRP j iff
#   [[A'P1 + P1 A, P1 B0], [B0'P1, -P2]] + [C, D0]' P2 [C, D0] < 0; in Schur form
#   X_j = [[A'P1 + P1 A, P1 B0, C'P2], [B0'P1, -P2, D0'P2], [P2 C, P2 D0, -P2]] <= -t I,
#   t I <= P1 <= I, t I <= P2 <= I  (normalisation), maximise t.


@functools.cache
def _analysis_basis(n: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates of P1 (n x n) and P2 (p x p): orthonormal bases of the symmetric
    matrices (ilc.conic.sym_basis)."""
    return conic.sym_basis(n), conic.sym_basis(p)


def _analysis_matrix(d: DLRP, P1: np.ndarray, P2: np.ndarray) -> np.ndarray:
    """The (non-Schur) Lyapunov matrix at P1, P2: negative definite iff V decreases."""
    CD = np.hstack([d.C, d.D0])
    Q = np.block([[d.A.T @ P1 + P1 @ d.A, P1 @ d.B0], [d.B0.T @ P1, -P2]]) + CD.T @ P2 @ CD
    return (Q + Q.T) / 2


@dataclass(frozen=True)
class LyapunovAnalysis:
    """Best t of the analysis LMI (normalisation t I <= P1, P2 <= I), the largest eigenvalue
    of the LMI matrices at the solver's point (numpy re-check), solver and status."""

    margin: float
    max_eig: float
    solver: str
    status: str

    @property
    def certified(self) -> bool:
        return bool(self.margin > LYAP_TOL and self.max_eig < 0.0)


def lyapunov_analysis(dlrps: Sequence[DLRP], solver: str | None = None) -> LyapunovAnalysis:
    """Common-Lyapunov analysis LMI over the given closed-loop DLRPs (e.g. a heading grid).

    Decision vector: the coordinates of P1, P2 (sym_basis) and t; every block is linear in
    them, so the SDP goes to the solver as data (ilc.conic)."""
    if not dlrps:
        raise JetracerError("lyapunov_analysis needs at least one DLRP")
    n, p = dlrps[0].A.shape[0], dlrps[0].D0.shape[0]
    E1, E2 = _analysis_basis(n, p)
    k1, k2 = len(E1), len(E2)
    nv = k1 + k2 + 1
    zero_n, zero_p = np.zeros((n, n)), np.zeros((p, p))

    def at(P1: np.ndarray, P2: np.ndarray, d: DLRP) -> np.ndarray:
        """The block matrix of the LMI, linear in (P1, P2)."""
        X = np.block(
            [
                [d.A.T @ P1 + P1 @ d.A, P1 @ d.B0, d.C.T @ P2],
                [d.B0.T @ P1, -P2, d.D0.T @ P2],
                [P2 @ d.C, P2 @ d.D0, -P2],
            ]
        )
        return (X + X.T) / 2

    cones = []
    m = n + 2 * p
    for d in dlrps:  # -X - t I >= 0
        F = np.zeros((nv, m, m))
        F[:k1] = [-at(E, zero_p, d) for E in E1]
        F[k1 : k1 + k2] = [-at(zero_n, E, d) for E in E2]
        F[-1] = -np.eye(m)
        cones.append(conic.psd_cone(np.zeros((m, m)), F))
    for size, sl, E in ((n, slice(0, k1), E1), (p, slice(k1, k1 + k2), E2)):
        F = np.zeros((nv, size, size))
        F[sl] = E
        lower = F.copy()
        lower[-1] = -np.eye(size)
        cones.append(conic.psd_cone(np.zeros((size, size)), lower))  # P - t I >= 0
        cones.append(conic.psd_cone(np.eye(size), -F))  # I - P >= 0
    c = np.zeros(nv)
    c[-1] = -1.0
    names = [solver.upper()] if solver else ["CLARABEL", "SCS"]
    status = "not solved"
    for name in names:
        try:
            sol = conic.solve(c, cones, name)
        except conic.SolverFailed:
            continue
        status = sol.status
        if status in conic.OK:
            P1v = np.tensordot(sol.x[:k1], E1, axes=1)
            P2v = np.tensordot(sol.x[k1 : k1 + k2], E2, axes=1)
            worst = max(np.linalg.eigvalsh(_analysis_matrix(d, P1v, P2v)).max() for d in dlrps)
            return LyapunovAnalysis(float(sol.x[-1]), float(worst), name, status)
    raise JetracerError(f"the analysis LMI could not be solved ({status}); try solver='SCS'")


# ---------------------------------------------------------------------------------------


def _left_null(M: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis (rows) of {w : w' M = 0}, each with its largest entry positive."""
    u, s, _ = np.linalg.svd(M)
    rank = int(np.sum(s > tol * max(1.0, s[0] if s.size else 1.0)))
    W = u[:, rank:].T
    for k in range(W.shape[0]):
        if W[k, np.argmax(np.abs(W[k]))] < 0:
            W[k] = -W[k]
    return W


@dataclass(frozen=True)
class Certificate:
    """What the gains K1, K2 (2, 3) guarantee for one ILC process (one heading theta, rad).

    rank_condition: eq. (15)-(16) holds (rank Ct Bt = p). unlearnable: rows w with
    w' Ct Bt = 0 (w' e is never changed by learning). rho_learning: rho(I - Ct Bt K2).
    learning_eigenvalues / state_eigenvalues: spectra of I - Ct Bt K2 and At + Bt K1 (1/s).
    frequency: Lemma 1's test. lyapunov: the analysis LMI (None when not run).
    stable_along_pass: Lemma 1 holds. explanation: plain language, which guarantees hold.
    """

    theta: float | None
    K1: np.ndarray
    K2: np.ndarray
    rank_CB: int
    n_outputs: int
    unlearnable: np.ndarray
    learning_eigenvalues: np.ndarray
    state_eigenvalues: np.ndarray
    frequency: FrequencyTest
    lyapunov: LyapunovAnalysis | None
    explanation: str

    @property
    def rank_condition(self) -> bool:
        return self.rank_CB == self.n_outputs

    @property
    def rho_learning(self) -> float:
        return float(np.abs(self.learning_eigenvalues).max())

    @property
    def state_hurwitz(self) -> bool:
        return bool(self.state_eigenvalues.real.max() < -TOL)

    @property
    def stable_along_pass(self) -> bool:
        return self.frequency.passes

    def to_dict(self) -> dict:
        f = self.frequency
        return {
            "theta": self.theta,
            "rank_condition": self.rank_condition,
            "rank_CB": self.rank_CB,
            "n_outputs": self.n_outputs,
            "unlearnable_directions": self.unlearnable.tolist(),
            "rho_learning": self.rho_learning,
            "learning_eigenvalues": [_c(z) for z in self.learning_eigenvalues],
            "state_eigenvalues": [_c(z) for z in self.state_eigenvalues],
            "state_hurwitz": self.state_hurwitz,
            "rho_D0": f.rho_D0,
            "max_rho_G": f.max_rho_G,
            "omega_at_max_rho_G": f.omega_at_max if np.isfinite(f.omega_at_max) else "inf",
            "G0": None if f.G0 is None else f.G0.tolist(),
            "lyapunov_margin": None if self.lyapunov is None else self.lyapunov.margin,
            "lyapunov_certified": None if self.lyapunov is None else self.lyapunov.certified,
            "stable_along_pass": self.stable_along_pass,
            "explanation": self.explanation,
        }


def _clean(x: float) -> float:
    """Rounding noise below 1e-12 shown as 0."""
    return 0.0 if abs(x) < 1e-12 else x


def _margin_txt(lyap: LyapunovAnalysis) -> str:
    if abs(lyap.margin) <= LYAP_TOL:
        return "margin 0 to solver accuracy"
    return f"margin {lyap.margin:.3g}"


def _fmt(v: np.ndarray) -> str:
    return "[" + ", ".join(f"{_clean(x) + 0.0:+.3f}" for x in np.asarray(v, float)) + "]"


def _explain(c: Certificate) -> str:
    f = c.frequency
    parts = []
    if c.rank_condition:
        parts.append(f"rank condition (15)-(16) holds: rank(Ct Bt) = {c.rank_CB} = p")
    else:
        dirs = "; ".join(_fmt(w) for w in c.unlearnable)
        parts.append(
            f"rank condition (15)-(16) fails: rank(Ct Bt) = {c.rank_CB} < {c.n_outputs}; "
            f"the error direction {dirs} cannot be learned by the D-type term "
            "(w'(I - Ct Bt K2) = w' for every K2)"
            + (
                " - it is the normal to the heading [-sin th, cos th, 0]"
                if c.theta is not None
                else ""
            )
        )
    if c.rho_learning < 1.0 - TOL:
        parts.append(f"rho(I - Ct Bt K2) = {c.rho_learning:.6f} < 1: the learning map contracts")
    else:
        parts.append(
            f"rho(I - Ct Bt K2) = {c.rho_learning:.6f}: the trial-to-trial error map is not a "
            "contraction"
        )
    mr = _clean(float(c.state_eigenvalues.real.max()))
    if c.state_hurwitz:
        parts.append(f"A + B K1 is Hurwitz (largest real part {mr:.4g} 1/s)")
    else:
        zero = np.abs(c.state_eigenvalues).min() < 1e-9
        parts.append(
            f"A + B K1 is not Hurwitz (largest real part {mr:.4g} 1/s"
            + ("; an eigenvalue at 0" if zero else "")
            + ")"
        )
    if f.G0 is None:
        parts.append("G(s) has a pole at s = 0")
    elif np.allclose(f.G0, np.eye(f.G0.shape[0]), atol=1e-9):
        parts.append("G(0) = I (the D-type scheme cannot act on constant errors)")
    w = (
        "0"
        if f.omega_at_max == 0
        else ("inf" if not np.isfinite(f.omega_at_max) else f"{f.omega_at_max:.4g} rad/s")
    )
    parts.append(f"max rho G(iw) = {f.max_rho_G:.6f} at w = {w}")
    if c.lyapunov is not None:
        if c.lyapunov.certified:
            parts.append(f"the analysis LMI holds (margin {c.lyapunov.margin:.3g})")
        else:
            parts.append(f"the analysis LMI has no strict solution ({_margin_txt(c.lyapunov)})")
    if c.stable_along_pass:
        parts.append("stability along the pass IS certified (Lemma 1)")
    else:
        parts.append(
            "stability along the pass is NOT certified; convergence seen in simulation comes "
            "from the finite pass with e_k(0) = 0 and the nonlinear coupling theta -> (x, y), "
            "not from this linear certificate"
        )
    return "; ".join(parts) + "."


def certify_process(
    K1: np.ndarray,
    K2: np.ndarray,
    At: np.ndarray,
    Bt: np.ndarray,
    Ct: np.ndarray,
    *,
    theta: float | None = None,
    lyapunov: bool = True,
    solver: str | None = None,
) -> Certificate:
    """Certificate of gains K1 (m, n), K2 (m, p) for the ILC process (At, Bt, Ct) of eq. (10).

    lyapunov=False skips the analysis LMI (one small SDP).
    """
    K1, K2 = np.asarray(K1, float), np.asarray(K2, float)
    At, Bt, Ct = np.asarray(At, float), np.asarray(Bt, float), np.asarray(Ct, float)
    if K1.shape != (Bt.shape[1], At.shape[0]) or K2.shape != (Bt.shape[1], Ct.shape[0]):
        raise JetracerError(
            f"gains of shape {K1.shape}, {K2.shape} do not fit At {At.shape}, Bt {Bt.shape}, "
            f"Ct {Ct.shape}; expected K1 (m, n) and K2 (m, p)"
        )
    if not (np.all(np.isfinite(K1)) and np.all(np.isfinite(K2))):
        raise JetracerError("gains must be finite")
    dlrp = closed_loop_process(K1, K2, At=At, Bt=Bt, Ct=Ct)
    CB = Ct @ Bt
    p = Ct.shape[0]
    rank = int(np.linalg.matrix_rank(CB, tol=1e-9 * max(1.0, np.abs(CB).max())))
    cert = Certificate(
        theta=theta,
        K1=K1,
        K2=K2,
        rank_CB=rank,
        n_outputs=p,
        unlearnable=_left_null(CB),
        learning_eigenvalues=np.linalg.eigvals(dlrp.D0),
        state_eigenvalues=np.linalg.eigvals(dlrp.A),
        frequency=frequency_test(dlrp),
        lyapunov=lyapunov_analysis([dlrp], solver) if lyapunov else None,
        explanation="",
    )
    return _with_explanation(cert)


def _with_explanation(cert: Certificate) -> Certificate:
    return replace(cert, explanation=_explain(cert))


def certify(
    K1: np.ndarray,
    K2: np.ndarray,
    theta: float,
    *,
    lyapunov: bool = True,
    solver: str | None = None,
) -> Certificate:
    """Certificate of gains K1, K2 (2, 3) for the paper's plant frozen at heading theta (rad)."""
    th = float(theta)
    p = open_loop_process(th)
    cert = certify_process(K1, K2, p.At, p.Bt, p.Ct, theta=th, lyapunov=lyapunov, solver=solver)
    # orient the unlearnable direction along the heading normal [-sin th, cos th, 0]
    normal = np.array([-np.sin(th), np.cos(th), 0.0])
    W = cert.unlearnable * np.where(cert.unlearnable @ normal < 0.0, -1.0, 1.0)[:, None]
    return _with_explanation(replace(cert, unlearnable=W + 0.0))


@dataclass(frozen=True)
class SectorCertificate:
    """Certificate of one gain pair over a heading sector [lo, hi) (rad): every polytope
    vertex and SECTOR_GRID evenly spaced headings lo..hi (hi included as a limit).

    rank_condition: holds at every heading. rho_learning, max_rho_G: worst over headings.
    lyapunov: one common-Lyapunov analysis LMI over all headings.
    """

    lo: float
    hi: float
    headings: tuple[float, ...]
    certificates: tuple[Certificate, ...]
    lyapunov: LyapunovAnalysis
    explanation: str

    @property
    def rank_condition(self) -> bool:
        return all(c.rank_condition for c in self.certificates)

    @property
    def rho_learning(self) -> float:
        return max(c.rho_learning for c in self.certificates)

    @property
    def max_rho_G(self) -> float:
        return max(c.frequency.max_rho_G for c in self.certificates)

    @property
    def state_hurwitz(self) -> bool:
        return all(c.state_hurwitz for c in self.certificates)

    @property
    def stable_along_pass(self) -> bool:
        return all(c.stable_along_pass for c in self.certificates)

    def to_dict(self) -> dict:
        return {
            "rank_condition": self.rank_condition,
            "rho_learning": self.rho_learning,
            "max_rho_G": self.max_rho_G,
            "state_hurwitz": self.state_hurwitz,
            "stable_along_pass": self.stable_along_pass,
            "lyapunov_margin": self.lyapunov.margin,
            "lyapunov_certified": self.lyapunov.certified,
            "headings": list(self.headings),
            "explanation": self.explanation,
        }


def certify_sector(
    K1: np.ndarray,
    K2: np.ndarray,
    lo: float,
    hi: float,
    vertices: Sequence[float] = (),
    *,
    n_grid: int = SECTOR_GRID,
    solver: str | None = None,
) -> SectorCertificate:
    """Sector-level certificate of K1, K2 for the paper's plant over headings [lo, hi] (rad)."""
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise JetracerError(f"sector bounds must satisfy lo < hi, got [{lo}, {hi})")
    headings = tuple(sorted({*map(float, vertices), *np.linspace(lo, hi, n_grid).tolist()}))
    certs = tuple(certify(K1, K2, th, lyapunov=False) for th in headings)
    dlrps = [closed_loop_process(K1, K2, th) for th in headings]
    lyap = lyapunov_analysis(dlrps, solver)
    # worst heading by values rounded to 1e-9 (first one on ties: noise-free choice)
    worst = max(
        certs,
        key=lambda c: (round(c.frequency.max_rho_G, 9), round(c.rho_learning, 9)),
    )
    head = (
        f"over headings {lo:.4f}..{hi:.4f} rad ({len(headings)} checked, worst at "
        f"{worst.theta:.4f} rad): "
    )
    body = worst.explanation
    lyap_txt = " Common Lyapunov analysis LMI over the sector: " + (
        f"certified, margin {lyap.margin:.3g}."
        if lyap.certified
        else f"no strict solution ({_margin_txt(lyap)})."
    )
    return SectorCertificate(
        lo=float(lo),
        hi=float(hi),
        headings=headings,
        certificates=certs,
        lyapunov=lyap,
        explanation=head + body + lyap_txt,
    )
