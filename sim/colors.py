"""Trial colours, written once: the rerun recording and the matplotlib figures both grade
trials from first to last with this map, so trial k has one colour everywhere.

The map is viridis (purple -> green -> yellow; perceptually uniform, readable in grey
scale), given by its values at 0, 1/8, ..., 1 (matplotlib's viridis, rounded to 6 digits)
and interpolated linearly in RGB between them; plain numpy, so the recorder needs no
matplotlib. Only the part [GRADE_LO, GRADE_HI] is used: the darkest purple is invisible on
the viewer's dark background and the last yellow on the figures' white one.
"""

from __future__ import annotations

import numpy as np

# viridis at 0, 0.125, ..., 1: RGB in [0, 1] (matplotlib.colormaps["viridis"]).
_VIRIDIS = np.array(
    [
        [0.267004, 0.004874, 0.329415],
        [0.278826, 0.175490, 0.483397],
        [0.229739, 0.322361, 0.545706],
        [0.172719, 0.448791, 0.557885],
        [0.127568, 0.566949, 0.550556],
        [0.157851, 0.683765, 0.501686],
        [0.369214, 0.788888, 0.382914],
        [0.678489, 0.863742, 0.189503],
        [0.993248, 0.906157, 0.143936],
    ]
)
_STOPS = np.linspace(0.0, 1.0, len(_VIRIDIS))

GRADE_LO = 0.08  # viridis position of the first trial
GRADE_HI = 0.92  # viridis position of the last trial

REFERENCE_RGB = (0.55, 0.55, 0.55)  # grey: the reference path, in both outputs


def grade(s: np.ndarray | float) -> np.ndarray:
    """Colour(s) RGB in [0, 1], shape (..., 3), at grade s in [0, 1] (0 = first trial)."""
    s = np.clip(np.asarray(s, float), 0.0, 1.0)
    pos = GRADE_LO + (GRADE_HI - GRADE_LO) * s
    return np.stack([np.interp(pos, _STOPS, _VIRIDIS[:, c]) for c in range(3)], axis=-1)


def trial_grade(k: int | np.ndarray, n_trials: int) -> np.ndarray:
    """Grade in [0, 1] of 1-based trial k of n_trials (0.0 for a single-trial run)."""
    k = np.asarray(k, float)
    return (k - 1.0) / (n_trials - 1.0) if n_trials > 1 else np.zeros_like(k)


def trial_rgb(k: int, n_trials: int) -> tuple[float, float, float]:
    """Colour of trial k (1-based) of n_trials, RGB floats in [0, 1] (for matplotlib)."""
    r, g, b = grade(trial_grade(k, n_trials))
    return float(r), float(g), float(b)


def trial_rgb8(k: int, n_trials: int) -> tuple[int, int, int]:
    """Colour of trial k (1-based) of n_trials, RGB 0..255 (for rerun)."""
    return to_rgb8(trial_rgb(k, n_trials))


def to_rgb8(rgb: tuple[float, float, float] | np.ndarray) -> tuple[int, int, int]:
    """RGB floats in [0, 1] -> RGB 0..255, rounded."""
    r, g, b = np.clip(np.round(np.asarray(rgb, float) * 255.0), 0, 255).astype(int)
    return int(r), int(g), int(b)
