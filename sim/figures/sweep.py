"""Figures of `jetracer-ilc sweep` (matplotlib, Agg backend; no other sweep module draws)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

from typing import TYPE_CHECKING  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

if TYPE_CHECKING:  # the figure draws the table's cells; it computes nothing of the sweep
    from sim.sweeps.sweep_table import HeatmapCells


def _label(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def plot_heatmap(
    path: Path,
    cells: HeatmapCells,
    *,
    x_label: str,
    y_label: str,
    metric_label: str,
    log: bool = True,
    threshold: float | None = 1e-2,
) -> Path:
    """One cell per (x, y) pair of axis values, coloured by the aggregated metric; cells
    holding bad runs (failed or diverged) are hatched and say so, as do cells with infeasible
    references; a white frame marks the cells at or below `threshold`. Writes a PNG."""
    xs, ys, value, bad, count = cells.xs, cells.ys, cells.value, cells.bad, cells.count
    ny, nx = value.shape
    finite = value[np.isfinite(value)]
    positive = finite[finite > 0]
    if log and positive.size:
        norm = LogNorm(vmin=positive.min(), vmax=max(positive.max(), positive.min() * 1.01))
    else:
        lo, hi = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
        norm = Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1)
    shown = np.where(np.isfinite(value) & ((value > 0) | (not log)), value, np.nan)
    fig, ax = plt.subplots(figsize=(1.3 * nx + 2.8, 0.9 * ny + 1.8), constrained_layout=True)
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")
    im = ax.imshow(np.ma.masked_invalid(shown), origin="lower", cmap=cmap, norm=norm, aspect="auto")
    for i in range(ny):
        for j in range(nx):
            if count[i, j] == 0:
                continue
            v = value[i, j]
            text = f"{v:.1e}" if np.isfinite(v) else "no value"
            of = "" if count[i, j] == 1 else "{}/" + str(count[i, j]) + " "
            if cells.infeasible[i, j]:
                text += "\n" + of.format(cells.infeasible[i, j]) + "infeasible"
            if bad[i, j]:
                text += "\n" + of.format(bad[i, j]) + "bad"
                ax.add_patch(
                    plt.Rectangle(
                        (j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", ec="tab:red", lw=0
                    )
                )
            if threshold is not None and np.isfinite(v) and v <= threshold and not bad[i, j]:
                ax.add_patch(
                    plt.Rectangle((j - 0.47, i - 0.47), 0.94, 0.94, fill=False, ec="w", lw=2)
                )
            dark = not np.isfinite(v) or norm(v) > 0.6
            ax.text(j, i, text, ha="center", va="center", fontsize=8, color="k" if dark else "w")
    ax.set_xticks(range(nx), [_label(v) for v in xs])
    ax.set_yticks(range(ny), [_label(v) for v in ys])
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    title = metric_label
    if threshold is not None:
        title += f"\nwhite frame: <= {threshold:g}; hatched: failed or diverged runs"
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, label=metric_label.split(",")[0])
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_final_errors(
    path: Path, final: np.ndarray, status: Sequence[str], *, tolerance: float | None = 1e-2
) -> Path:
    """Histogram of the last trial's rms_error (log bins), stacked by run status, with the
    tolerance as a line; runs without a finite value are counted in the legend."""
    final = np.asarray(final, float)
    status = np.asarray(status, dtype=object)
    ok = np.isfinite(final) & (final > 0)
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    colors = {
        "converged": "tab:green",
        "stalled": "tab:orange",
        "diverged": "tab:red",
        "failed": "0.4",
    }
    if ok.any():
        lo, hi = np.log10(final[ok].min()), np.log10(final[ok].max())
        edges = np.logspace(lo - 0.05, hi + 0.05, max(8, min(40, int(ok.sum() ** 0.5) + 5)))
        groups = [s for s in colors if np.any(ok & (status == s))]
        ax.hist(
            [final[ok & (status == s)] for s in groups],
            bins=edges,
            stacked=True,
            color=[colors[s] for s in groups],
            label=[f"{s} ({int(np.sum(ok & (status == s)))})" for s in groups],
        )
        ax.set_xscale("log")
    missing = int(np.sum(~ok))
    if missing:
        ax.plot([], [], " ", label=f"no finite value: {missing}")
    if tolerance is not None:
        ax.axvline(tolerance, color="k", ls="--", lw=1, label=f"tolerance {tolerance:g}")
    ax.set_xlabel("rms_error of the last trial (m and rad, eq. 3 norm)")
    ax.set_ylabel("runs")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
