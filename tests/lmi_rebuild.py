"""LMI (17) of Lemma 2 and the extended LMI of Lemma 3 rebuilt in plain numpy, block by
block, from docs/theory.md §3-§4 (the paper's eqs. 13, 17-20), for any ILC process
(At, Bt, Ct): At may be non-zero, Ct need not be I (nor square).

Written from the equations, not from the synthesis: nothing here imports ilc.lmi (its
`lemma2_matrix`, `lemma3_matrix`, `DLRPPlant.closed_loop` build the matrices the solver
uses; a recheck with them would share their mistakes). Used by tests/test_theory_rebuild.py,
tests/test_theory_direct.py and tests/test_lmi.py."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClosedLoop:
    """eq. (13): A_c = At + Bt K1, B0_c = Bt K2, C_c = -Ct (At + Bt K1), D0_c = I - Ct Bt K2."""

    A: np.ndarray
    B0: np.ndarray
    C: np.ndarray
    D0: np.ndarray


def closed_loop_13(At, Bt, Ct, K1, K2) -> ClosedLoop:
    """The closed-loop DLRP of eq. (13) (docs/theory.md §3)."""
    Ac = At + Bt @ K1
    return ClosedLoop(Ac, Bt @ K2, -Ct @ Ac, np.eye(Ct.shape[0]) - Ct @ Bt @ K2)


def eq17(At, Bt, Ct, Y, Z, N, M) -> np.ndarray:
    """LMI (17) as docs/theory.md §4 (Lemma 2) writes it; blocks (n, p, p); must be < 0:

    [ Y At' + At Y + N' Bt' + Bt N    Bt M            -(Ct At Y + Ct Bt N)' ]
    [ M' Bt'                          -Z              (Z - Ct Bt M)'        ]
    [ -(Ct At Y + Ct Bt N)            Z - Ct Bt M     -Z                    ]
    """
    c31 = -(Ct @ At @ Y + Ct @ Bt @ N)
    c32 = Z - Ct @ Bt @ M
    return np.block(
        [
            [Y @ At.T + At @ Y + N.T @ Bt.T + Bt @ N, Bt @ M, c31.T],
            [M.T @ Bt.T, -Z, c32.T],
            [c31, c32, -Z],
        ]
    )


def lemma3_psi(At, Bt, Ct, Y, Z, GY, GZ, N, M, eps) -> np.ndarray:
    """The extended LMI of Lemma 3 as docs/theory.md §4 writes it; blocks (n, p, n, p); must
    be < 0. AG = At G_Y + Bt N, CG = -(Ct At G_Y + Ct Bt N), BG = Bt M, DG = G_Z - Ct Bt M:

    [ eps (AG + AG')   eps CG'    Y - eps G_Y' + AG    BG              ]
    [ eps CG           -Z         CG                   DG              ]
    [ *                *          -(G_Y + G_Y')        0               ]
    [ *                *          *                    Z - G_Z - G_Z'  ]
    """
    n, p = At.shape[0], Ct.shape[0]
    AG = At @ GY + Bt @ N
    CG = -(Ct @ At @ GY + Ct @ Bt @ N)
    BG = Bt @ M
    DG = GZ - Ct @ Bt @ M
    X13 = Y - eps * GY.T + AG
    return np.block(
        [
            [eps * (AG + AG.T), eps * CG.T, X13, BG],
            [eps * CG, -Z, CG, DG],
            [X13.T, CG.T, -(GY + GY.T), np.zeros((n, p))],
            [BG.T, DG.T, np.zeros((p, n)), Z - GZ - GZ.T],
        ]
    )


def dlrp_lyapunov(c: ClosedLoop, P1, P2) -> np.ndarray:
    """The standard Lyapunov matrix of a DLRP (docs/theory.md §4; Rogers, Galkowski, Owens
    2007): [[A' P1 + P1 A, P1 B0], [B0' P1, -P2]] + [C, D0]' P2 [C, D0]; <= 0 with P1, P2 > 0
    gives |G(i w)|_{P2} <= 1 for every w."""
    top = np.hstack([c.A.T @ P1 + P1 @ c.A, P1 @ c.B0])
    bot = np.hstack([c.B0.T @ P1, -P2])
    CD = np.hstack([c.C, c.D0])
    return np.vstack([top, bot]) + CD.T @ P2 @ CD


def dual_lyapunov(c: ClosedLoop, Y, Z) -> np.ndarray:
    """The Lyapunov matrix of the dual process (A_c', C_c', B0_c', D0_c') with P1 = Y,
    P2 = Z (docs/theory.md §4, Lemma 3): [[A Y + Y A' + B0 Z B0', Y C' + B0 Z D0'],
    [*, D0 Z D0' - Z]]."""
    top = np.hstack([c.A @ Y + Y @ c.A.T + c.B0 @ Z @ c.B0.T, Y @ c.C.T + c.B0 @ Z @ c.D0.T])
    bot = np.hstack([(Y @ c.C.T + c.B0 @ Z @ c.D0.T).T, c.D0 @ Z @ c.D0.T - Z])
    return np.vstack([top, bot])


def lemma3_projector(c: ClosedLoop) -> np.ndarray:
    """[[I, 0], [0, I], [A_c', C_c'], [B0_c', D0_c']]: the basis of ker U' by which Lemma 3's
    matrix projects onto the dual Lyapunov matrix (docs/theory.md §4)."""
    n, p = c.A.shape[0], c.D0.shape[0]
    return np.vstack(
        [
            np.hstack([np.eye(n), np.zeros((n, p))]),
            np.hstack([np.zeros((p, n)), np.eye(p)]),
            np.hstack([c.A.T, c.C.T]),
            np.hstack([c.B0.T, c.D0.T]),
        ]
    )


def standstills(c: ClosedLoop) -> np.ndarray:
    """Orthonormal basis (columns) of the standstills of eq. (13): (eta, e) with
    A_c eta + B0_c e = 0, so eta' = 0 and e_{k+1} = C_c eta + D0_c e = e
    (docs/theory.md §5 item 6)."""
    K = np.hstack([c.A, c.B0])
    _, s, vt = np.linalg.svd(K)
    rank = int(np.sum(s > 1e-10 * max(s[0], 1e-300)))
    return vt[rank:].T


def eq17_kernel(c: ClosedLoop, Y, Z) -> np.ndarray:
    """Where (17) is singular for every feasible point: (Y^-1 eta, Z^-1 e, Z^-1 e) for every
    standstill (eta, e) (docs/theory.md §5 item 6)."""
    n = c.A.shape[0]
    S = standstills(c)
    eta, e = S[:n], S[n:]
    a, b = np.linalg.solve(Y, eta), np.linalg.solve(Z, e)
    return np.vstack([a, b, b])


def lemma3_kernel(Ct) -> np.ndarray:
    """Where Lemma 3's matrix is singular for every feasible point: (Ct' e, e, 0, e) for
    every e (the standstills (Ct' e, e) of the dual process; docs/theory.md §5 item 6)."""
    p, n = Ct.shape
    return np.vstack([Ct.T, np.eye(p), np.zeros((n, p)), np.eye(p)])


def rel_max_eig(L: np.ndarray) -> float:
    """Largest eigenvalue of the symmetric part of L over L's largest entry (the scale the
    synthesis reports its re-check in, ilc.lmi.LMIResult.lmi_max_eig)."""
    return float(np.linalg.eigvalsh((L + L.T) / 2).max() / np.abs(L).max())


def rel_max_eig_off(L: np.ndarray, V: np.ndarray) -> float:
    """rel_max_eig of L restricted to the orthogonal complement of range(V)."""
    u, s, _ = np.linalg.svd(V, full_matrices=True)
    rank = int(np.sum(s > 1e-10 * max(s[0], 1e-300)))
    U = u[:, rank:]
    S = (L + L.T) / 2
    return float(np.linalg.eigvalsh(U.T @ S @ U).max() / np.abs(L).max())


def max_weighted_gain(c: ClosedLoop, P2, omegas) -> float:
    """max over omegas of || P2^(1/2) G(i w) P2^(-1/2) ||_2, G(s) = C (sI - A)^-1 B0 + D0
    (docs/theory.md §4 Lemma 1)."""
    w, V = np.linalg.eigh(P2)
    R = V @ np.diag(np.sqrt(w)) @ V.T
    Ri = V @ np.diag(1.0 / np.sqrt(w)) @ V.T
    n = c.A.shape[0]
    out = 0.0
    for om in omegas:
        G = c.C @ np.linalg.solve(1j * om * np.eye(n) - c.A, c.B0) + c.D0
        out = max(out, float(np.linalg.norm(R @ G @ Ri, 2)))
    return out
