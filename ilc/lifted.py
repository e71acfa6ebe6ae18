"""Lifted (supervector) models of one trial: the trial-to-trial map e_{k+1} = e_k - G du.

A trial of N control periods is a discrete linear time-varying (LTV) deviation model

    x_{j+1} = A_j x_j + B_j u_j,   y_j = C x_j,   x_0 = 0,   j = 0..N-1,

with inputs u_0..u_{N-1} (each held over one period, as on the robot) and outputs
y_1..y_N (y_0 = 0: every trial starts on the reference). Stacked sample-major,
U = [u_0; ...; u_{N-1}] (N m,) and Y = [y_1; ...; y_N] (N p,), so Y = G U with

    G[block j-1, block i] = C Phi(j, i+1) B_i  for i < j, else 0,
    Phi(j, l) = A_{j-1} ... A_l  (Phi(j, j) = I).

G is block lower triangular (relative degree one). With e = y_ref - y the tracking error
of the plant the model linearises, e_{k+1} = e_k - G (u_{k+1} - u_k) to first order.

For the unicycle (eq. 23) the model here is the exact Jacobian of the exact zero-order-hold
step (the circular arc of `sim.robots.kinematic.arc_step`) at a trajectory (x_j, u_j), so it is
exact to first order for the "fixed" kinematic plant. Its A_j = I + N_j with N_j nonzero
only in rows x, y of column theta; N_a N_b = 0 for all a, b, hence Phi(j, l) =
I + sum_{l <= r < j} N_r, a cumulative sum, and G is built without a loop over samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LTVModel:
    """Discrete LTV deviation model of one trial: A (N, n, n), B (N, n, m), C (p, n).

    Step j maps (x_j, u_j) to x_{j+1}; the sample period is implicit in A and B.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def __post_init__(self) -> None:
        A, B, C = (np.asarray(M, float) for M in (self.A, self.B, self.C))
        if A.ndim != 3 or A.shape[1] != A.shape[2]:
            raise ValueError(f"A must be (N, n, n), got {A.shape}")
        if B.ndim != 3 or B.shape[:2] != A.shape[:2]:
            raise ValueError(f"B must be (N, n, m) with A (N, n, n) = {A.shape}, got {B.shape}")
        if C.ndim != 2 or C.shape[1] != A.shape[1]:
            raise ValueError(f"C must be (p, n) with n = {A.shape[1]}, got {C.shape}")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)

    @property
    def n_steps(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_states(self) -> int:
        return int(self.A.shape[1])

    @property
    def n_inputs(self) -> int:
        return int(self.B.shape[2])

    @property
    def n_outputs(self) -> int:
        return int(self.C.shape[0])

    def lifted(self) -> np.ndarray:
        """G of the module docstring, shape (N p, N m)."""
        return lifted_matrix(self)

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Outputs y_1..y_N (N, p) for inputs u_0..u_{N-1} (N, m) from x_0 = 0."""
        u = np.asarray(u, float).reshape(self.n_steps, self.n_inputs)
        x = np.zeros(self.n_states)
        y = np.empty((self.n_steps, self.n_outputs))
        for j in range(self.n_steps):  # causality: one step after the other
            x = self.A[j] @ x + self.B[j] @ u[j]
            y[j] = self.C @ x
        return y


def lti_model(A: np.ndarray, B: np.ndarray, C: np.ndarray, n_steps: int) -> LTVModel:
    """A time-invariant model x_{j+1} = A x_j + B u_j, y = C x over n_steps periods."""
    A, B = np.asarray(A, float), np.asarray(B, float)
    return LTVModel(
        np.broadcast_to(A, (n_steps, *A.shape)).copy(),
        np.broadcast_to(B, (n_steps, *B.shape)).copy(),
        np.asarray(C, float),
    )


def lifted_matrix(model: LTVModel) -> np.ndarray:
    """G (N p, N m) of a generic LTV model: block row j holds C Phi(j+1, i+1) B_i, i <= j.

    One recursion over samples (the state response to every input at once), each step a
    vectorized product: O(N^2 n^2 m) work.
    """
    N, n, m, p = model.n_steps, model.n_states, model.n_inputs, model.n_outputs
    G = np.zeros((N, p, N, m))
    M = np.zeros((n, N, m))  # x_{j} as a linear function of all inputs
    for j in range(N):
        M = np.einsum("ab,bim->aim", model.A[j], M)
        M[:, j, :] = model.B[j]
        G[j] = np.einsum("pa,aim->pim", model.C, M)
    return G.reshape(N * p, N * m)


def _sinc_half(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s(a) = sin(a)/a and s'(a) = (a cos a - sin a)/a^2, with series near a = 0."""
    s = np.sinc(a / np.pi)
    small = np.abs(a) < 1e-3
    safe = np.where(small, 1.0, a)
    ds = np.where(small, -a / 3.0 + a**3 / 30.0, (safe * np.cos(safe) - np.sin(safe)) / safe**2)
    return s, ds


def unicycle_arc_jacobians(
    state: np.ndarray, inputs: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of the exact ZOH step of eq. (23) at (x_j, u_j), j = 0..N-1.

    Over one period dt with constant (v, omega) the car moves along an arc:
        d = v dt s(a) [cos m, sin m],  a = omega dt / 2,  m = theta + a,  s(a) = sin a / a,
        theta_{j+1} = theta_j + omega dt.
    Hence A_j = I + [[0, 0, -d_y], [0, 0, d_x], [0, 0, 0]] and
        B_j = [[dt s cos m, v dt^2/2 (s' cos m - s sin m)],
               [dt s sin m, v dt^2/2 (s' sin m + s cos m)],
               [0,          dt                           ]].
    For omega dt -> 0 this is the ZOH of the frozen linearisation (I + A dt, B dt + A B dt^2/2)
    with A(t) = [[0, 0, -v sin th], [0, 0, v cos th], [0, 0, 0]], B(t) = B(th).

    state (N, 3) [x, y, theta], inputs (N, 2) [v, omega]; returns A (N, 3, 3), B (N, 3, 2).
    """
    th = np.asarray(state, float)[:, 2]
    v, w = np.asarray(inputs, float).T
    a = 0.5 * w * dt
    m = th + a
    s, ds = _sinc_half(a)
    cm, sm = np.cos(m), np.sin(m)
    dx, dy = v * dt * s * cm, v * dt * s * sm
    N = len(th)
    A = np.broadcast_to(np.eye(3), (N, 3, 3)).copy()
    A[:, 0, 2] = -dy
    A[:, 1, 2] = dx
    B = np.zeros((N, 3, 2))
    half = 0.5 * v * dt**2
    B[:, 0, 0] = dt * s * cm
    B[:, 1, 0] = dt * s * sm
    B[:, 0, 1] = half * (ds * cm - s * sm)
    B[:, 1, 1] = half * (ds * sm + s * cm)
    B[:, 2, 1] = dt
    return A, B


def unicycle_model(state: np.ndarray, inputs: np.ndarray, dt: float) -> LTVModel:
    """The LTV deviation model of eq. (23) along (x_j, u_j), C = I3 (eq. 26-27)."""
    A, B = unicycle_arc_jacobians(state, inputs, dt)
    return LTVModel(A, B, np.eye(3))


def lifted_unicycle(state: np.ndarray, inputs: np.ndarray, dt: float) -> np.ndarray:
    """G (3N, 2N) of `unicycle_model(state, inputs, dt)` without a loop over samples.

    With n_r = [-d_y, d_x, 0] the theta column of N_r and c_j = sum_{r < j} n_r,
        G[block j-1, block i] = B_i + (c_j - c_{i+1}) e_theta' B_i   (i < j),
    and e_theta' B_i = [0, dt]: only the omega column gains the term (c_j - c_{i+1}) dt,
    the later position change caused by the heading change dt du_omega.
    """
    A, B = unicycle_arc_jacobians(state, inputs, dt)
    N = B.shape[0]
    c = np.zeros((N + 1, 2))
    c[1:] = np.cumsum(A[:, :2, 2], axis=0)
    # Output sample j (= block row j-1, j = 1..N), input sample i (block column i).
    G = np.empty((N, 3, N, 2))
    G[:] = B.transpose(1, 0, 2)[None]
    shift = c[1:, None, :] - c[None, 1:, :]  # (row, i, xy): c_{row+1} - c_{i+1}
    G[:, :2, :, 1] += shift.transpose(0, 2, 1) * dt
    G *= np.tri(N)[:, None, :, None]  # keep i <= row (i < j): causality
    return G.reshape(3 * N, 2 * N)
