"""One trial's signals and the quantities the update law derives from them.

All arrays are (sample, channel) on a uniform time grid t_j = j * dt, j = 0..S-1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STATE_NAMES = ("x", "y", "theta")
INPUT_NAMES = ("v", "omega")


@dataclass(frozen=True)
class TrialData:
    """Signals of trial k: time (S,) s, state (S, 3), input (S, 2), error (S, 3).

    `input` is the input the learning law produced (u_k of eq. 4); what the plant applied
    after its limits is in `extras["applied_input"]` when it differs. `extras` holds the
    per-sample channels a plant reports (slip, wheel angles, ...), each (S, ...).
    """

    time: np.ndarray
    state: np.ndarray
    input: np.ndarray
    error: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    failed: str | None = None

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0])


def tracking_error(reference: np.ndarray, state: np.ndarray) -> np.ndarray:
    """e_k = y_ref - y_k (eq. 3), both (S, 3) with theta unwrapped (continuous), so e_theta
    counts whole extra turns instead of wrapping them away."""
    return np.asarray(reference, float) - np.asarray(state, float)


def error_derivative(error: np.ndarray, time: np.ndarray) -> np.ndarray:
    """edot_k by second-order finite differences: central inside, one-sided second order at
    the two ends (numpy.gradient, edge_order=2). Exact for quadratics; the error is
    O(dt^2 * e''')."""
    if len(time) < 3:
        return np.zeros_like(error)
    return np.gradient(error, time, axis=0, edge_order=2)


def trial_metrics(trial: TrialData) -> dict[str, float]:
    """Per-trial metrics: RMS over time of ||[e_x, e_y, e_theta]|| (theta in rad), its max,
    the RMS position error (x, y only, m) and the error norm at the final sample."""
    e = trial.error
    norm = np.linalg.norm(e, axis=1)
    pos = np.linalg.norm(e[:, :2], axis=1)
    return {
        "rms_error": float(np.sqrt(np.mean(norm**2))),
        "max_error": float(np.max(norm)),
        "rms_position_error": float(np.sqrt(np.mean(pos**2))),
        "final_error": float(norm[-1]),
    }
