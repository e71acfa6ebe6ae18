"""The LPV bicycle model (eq. 26-27) and the ILC scheme as a DLRP (eq. 10, 13).

xdot = A x + B(theta) u, y = C x with A = 0, B(theta) = [[cos, 0], [sin, 0], [0, 1]], C = I3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_STATES = 3
N_INPUTS = 2
A_LPV = np.zeros((N_STATES, N_STATES))
C_LPV = np.eye(N_STATES)


def b_matrix(theta: float) -> np.ndarray:
    """Input matrix B(theta) of eq. (27), shape (3, 2)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])


def b_matrices(theta: np.ndarray) -> np.ndarray:
    """B(theta) for many headings at once, shape (..., 3, 2)."""
    theta = np.asarray(theta, dtype=float)
    out = np.zeros((*theta.shape, N_STATES, N_INPUTS))
    out[..., 0, 0] = np.cos(theta)
    out[..., 1, 0] = np.sin(theta)
    out[..., 2, 1] = 1.0
    return out


def unicycle_rhs(t: float, x: np.ndarray, u: np.ndarray, params: object = None) -> np.ndarray:
    """Kinematics (eq. 23) with omega as the second input: xdot = B(theta) u."""
    del t, params
    return np.array([u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[1]])


@dataclass(frozen=True)
class DLRP:
    """A differential linear repetitive process in generic form (Rogers et al. 2007).

    d/dt eta_{k+1} = A eta_{k+1} + B0 y_k,  y_{k+1} = C eta_{k+1} + D0 y_k.
    For the ILC scheme eta is the integrated state difference (eq. 5) and y the error e.
    """

    A: np.ndarray
    B0: np.ndarray
    C: np.ndarray
    D0: np.ndarray


@dataclass(frozen=True)
class ILCProcessOpenLoop:
    """Matrices of eq. (7)-(10): At, Bt, Ct of the ILC process before the control law."""

    At: np.ndarray
    Bt: np.ndarray
    Ct: np.ndarray


def open_loop_process(theta: float) -> ILCProcessOpenLoop:
    """The ILC process (eq. 10) at a frozen heading: At = A, Bt = B(theta), Ct = C."""
    return ILCProcessOpenLoop(A_LPV.copy(), b_matrix(theta), C_LPV.copy())


def closed_loop_process(
    K1: np.ndarray, K2: np.ndarray, theta: float | None = None, *, At=None, Bt=None, Ct=None
) -> DLRP:
    """Closed-loop DLRP (eq. 13) for gains K1, K2 at heading theta, or for given At, Bt, Ct.

    A_c = At + Bt K1, B0_c = Bt K2, C_c = -Ct (At + Bt K1), D0_c = I - Ct Bt K2.
    """
    if theta is not None:
        p = open_loop_process(theta)
        At, Bt, Ct = p.At, p.Bt, p.Ct
    At, Bt, Ct = np.asarray(At, float), np.asarray(Bt, float), np.asarray(Ct, float)
    K1, K2 = np.asarray(K1, float), np.asarray(K2, float)
    Ac = At + Bt @ K1
    return DLRP(A=Ac, B0=Bt @ K2, C=-Ct @ Ac, D0=np.eye(Ct.shape[0]) - Ct @ Bt @ K2)
