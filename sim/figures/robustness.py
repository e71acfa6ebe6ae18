"""The figure of `jetracer-ilc robustness` (matplotlib, Agg canvas; nothing else draws it):
the distribution of the schedule's error over the cars, and the error against each key."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

DPI = 120


def plot_robustness(
    path: Path, keys: Sequence[str], values: np.ndarray, error: np.ndarray, within: float
) -> Path:
    """Left: the empirical distribution of the RMS position error (cm) over the cars, the
    `within` level dashed; then one panel per key, error against the key's drawn value.
    Failed cars (error inf) are drawn at the top edge as red crosses. Writes a PNG."""
    n = len(keys)
    cols = min(3, n + 1)
    rows = math.ceil((n + 1) / cols)
    fig = Figure(figsize=(4.0 * cols, 3.2 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    ok = np.isfinite(error)
    e_cm = 100 * error
    top = 1.05 * (e_cm[ok].max() if ok.any() else 1.0)
    ax = fig.add_subplot(rows, cols, 1)
    srt = np.sort(e_cm[ok])
    ax.step(srt, np.arange(1, srt.size + 1) / error.size, where="post", color="tab:blue")
    ax.axvline(100 * within, color="k", linestyle="--", linewidth=1)
    ax.set_xlabel("RMS position error (cm)")
    ax.set_ylabel("share of cars at or below")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"{error.size} cars, {int((~ok).sum())} failed")
    for j, key in enumerate(keys):
        ax = fig.add_subplot(rows, cols, j + 2)
        x = values[:, j]
        ax.scatter(x[ok], e_cm[ok], s=10, color="tab:blue")
        if (~ok).any():
            ax.scatter(x[~ok], np.full((~ok).sum(), top), marker="x", color="tab:red")
        ax.axhline(100 * within, color="k", linestyle="--", linewidth=1)
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
        ax.set_xlabel(key)
        ax.set_ylabel("error (cm)")
        ax.set_ylim(0, top * 1.05)
    fig.savefig(path, dpi=DPI)
    return Path(path)
