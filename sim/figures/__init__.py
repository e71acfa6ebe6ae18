"""All matplotlib calls of the project live in this package: the paper's run figures (Sec. 5,
Figs. 4-11) and the comparison figure here, model validation in `sim.figures.validate`,
sweeps in `sim.figures.sweep`.

Headless: figures are matplotlib `Figure` objects saved by the Agg canvas, never pyplot, so
no global backend is touched. Trial colours come from sim/colors.py, as in the recording.

- fig04_08_trajectories.png   x-y path of every trial, reference dashed, start square
- fig05_09_switching.png      active sector (controller) over time in the final trial
- fig06_10_error_surfaces.png e_x, e_y, e_theta over time x trial (3D surfaces)
- fig07_11_error_norm.png     error norm per trial, log scale
- inputs.png                  v and delta per trial, learned (dashed) and applied (solid),
                              the car's limits and the saturated samples marked (not in
                              the paper: the inputs are what the learning changes)
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import BoundaryNorm, ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from ilc.trial import TrialData
from sim.colors import REFERENCE_RGB, grade, trial_rgb
from sim.robots.vehicle import VehicleParams, steering_from_omega

if TYPE_CHECKING:  # figures draw samples; they compute nothing of sim.scenario.references
    from sim.scenario.references import ReferenceSamples

DPI = 150
SURFACE_MAX_COLUMNS = 200  # time samples per surface row (picked evenly): keeps files small
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.4}


def _trial_cmap(n_trials: int) -> tuple[ListedColormap, Normalize]:
    """A colour bar that matches sim.colors: trial 1..n graded."""
    if n_trials <= 12:
        colors = [trial_rgb(k, n_trials) for k in range(1, n_trials + 1)]
        cmap = ListedColormap(colors)
        norm = BoundaryNorm(np.arange(0.5, n_trials + 1.5), cmap.N)
        return cmap, norm
    cmap = ListedColormap(grade(np.linspace(0.0, 1.0, 256)))
    return cmap, Normalize(1, n_trials)


def _colorbar(fig: Figure, ax, n_trials: int) -> None:
    cmap, norm = _trial_cmap(n_trials)
    sm = ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, ax=ax, pad=0.02, fraction=0.05)
    cb.set_label("trial k")
    if n_trials <= 12:
        cb.set_ticks(np.arange(1, n_trials + 1))


#: zlib level of the PNGs: level 1 encodes the 2250 x 720 px surfaces in about half the
#: time of PIL's default 6 for files ~6 % larger (issue 27)
PNG_COMPRESS_LEVEL = 1


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return path


def trajectories_figure(reference: ReferenceSamples, trials: Sequence[TrialData]) -> Figure:
    """Figs. 4 and 8: the x-y path of every trial, colour-graded first -> last, over the
    dashed reference; the common start s_ref(0) marked with a square.

    The trials are one LineCollection (one artist, whatever the number of trials; segment
    k-1 is trial k, the last drawn thicker), rasterised: a vector path of 50 trials x 467
    samples buys nothing in a PNG and costs drawing time."""
    n = len(trials)
    # fixed margins here and in the other run figures: the constrained layout draws a
    # figure once more to measure it, about a quarter of its cost (issue 27)
    fig = Figure(figsize=(7.0, 5.6))
    fig.subplots_adjust(left=0.1, right=0.93, bottom=0.08, top=0.95)
    ax = fig.add_subplot()
    paths = []
    for tr in trials:
        ok = np.all(np.isfinite(tr.state[:, :2]), axis=1)
        paths.append(tr.state[ok, :2])
    colors = [trial_rgb(k, n) for k in range(1, n + 1)]
    widths = [1.6 if k == n else 0.9 for k in range(1, n + 1)]
    lc = LineCollection(paths, colors=colors, linewidths=widths, gid="trials", rasterized=True)
    ax.add_collection(lc)
    ax.autoscale_view()
    # legend entries of the first and the last trial (the collection has no per-trial label)
    handles = [Line2D([], [], color=colors[0], lw=widths[0], label="trial 1")]
    if n > 1:
        handles.append(Line2D([], [], color=colors[-1], lw=widths[-1], label=f"trial {n}"))
    ref = reference.state
    handles += ax.plot(ref[:, 0], ref[:, 1], label="reference", **REFERENCE_STYLE)
    handles += ax.plot(
        ref[0, 0], ref[0, 1], "s", ms=9, mfc="none", mec="black", mew=1.6, label="start"
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, loc="best", fontsize=8)
    ax.set_title(f"Trajectories, trials 1-{n} (cf. paper Figs. 4 and 8)")
    _colorbar(fig, ax, n)
    return fig


def switching_figure(
    reference: ReferenceSamples, trial: TrialData, k: int, n_sectors: int
) -> Figure | None:
    """Figs. 5 and 9: which controller (heading sector) is active over time in trial k,
    with the heading that schedules it. None when the trial has no sector record and the
    law has more than one sector."""
    sector = trial.extras.get("sector")
    if sector is None:
        if n_sectors > 1:
            return None
        sector = np.zeros(len(trial.time))
    sector = np.asarray(sector, float)
    fig = Figure(figsize=(7.5, 5.0))
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.1, top=0.94, hspace=0.08)
    ax, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[1.2, 1.0])
    color = (0.15, 0.3, 0.7)
    ax.step(trial.time, sector, where="post", color=color, lw=1.5)
    ax.set_yticks(np.arange(n_sectors))
    ax.set_ylim(-0.5, n_sectors - 0.5)
    ax.set_ylabel("active sector i\n(gains K1[i], K2[i])")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"Controller switching in trial {k} (cf. paper Figs. 5 and 9)")
    width = 360.0 / n_sectors
    heading = np.rad2deg(np.mod(trial.state[:, 2], 2 * np.pi))
    ref_heading = np.rad2deg(np.mod(reference.state[:, 2], 2 * np.pi))
    # break the lines where the heading wraps 360 -> 0
    for time, h, style, label in (
        (trial.time, heading, {"color": color, "lw": 1.4}, f"theta, trial {k}"),
        (reference.time, ref_heading, {"color": "black", "ls": "--", "lw": 1.1}, "theta_ref"),
    ):
        h = h.copy()
        h[1:][np.abs(np.diff(h)) > 180.0] = np.nan
        ax2.plot(time, h, label=label, **style)
    for b in np.arange(1, n_sectors) * width:
        ax2.axhline(b, color=REFERENCE_RGB, lw=0.8, ls=":")
    ax2.set_ylim(0, 360)
    ax2.set_yticks(np.arange(0, 361, min(90.0, width)))
    ax2.set_ylabel("heading mod 360 (deg)")
    ax2.set_xlabel("time t (s)")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="upper left", fontsize=8)
    return fig


def error_surfaces_figure(trials: Sequence[TrialData]) -> Figure:
    """Figs. 6 and 10: e_x, e_y, e_theta of every trial over time, as surfaces over the
    (time, trial) plane. Time is thinned to SURFACE_MAX_COLUMNS samples."""
    n = len(trials)
    lengths = {len(t.time) for t in trials}
    m = min(lengths)
    idx = np.unique(np.round(np.linspace(0, m - 1, min(m, SURFACE_MAX_COLUMNS))).astype(int))
    t = trials[0].time[idx]
    err = np.stack([tr.error[idx] for tr in trials])  # (trial, time, channel)
    T, K = np.meshgrid(t, np.arange(1, n + 1))
    # fixed margins: the constrained layout measures 3D axes by drawing their surfaces,
    # which doubled the figure's cost (0.3 s of 0.6 s at 50 trials)
    fig = Figure(figsize=(15.0, 4.8))
    fig.subplots_adjust(left=0.01, right=0.97, bottom=0.04, top=0.86, wspace=0.12)
    titles = (("e_x", "m"), ("e_y", "m"), ("e_theta", "rad"))
    for c, (name, unit) in enumerate(titles):
        ax = fig.add_subplot(1, 3, c + 1, projection="3d")
        Z = err[:, :, c]
        if n > 1:
            ax.plot_surface(
                T, K, Z, cmap="viridis", linewidth=0, antialiased=True, rstride=1, cstride=1,
                rasterized=True,
            )  # fmt: skip
        else:
            ax.plot(t, np.ones_like(t), Z[0], color=trial_rgb(1, 1))
        ax.set_xlabel("time t (s)")
        ax.set_ylabel("trial k")
        ax.set_zlabel(f"{name} ({unit})", labelpad=6)
        ax.set_box_aspect(None, zoom=0.88)  # room for the z label inside the panel
        ax.yaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))
        if n > 1:
            ax.set_ylim(1, n)
        ax.set_title(f"{name}(t) over trials")
        ax.view_init(elev=28, azim=-125)
    fig.suptitle("Tracking error over time and trials (cf. paper Figs. 6 and 10)")
    return fig


def error_norm_figure(metrics: Sequence[dict]) -> Figure:
    """Figs. 7 and 11: the error norm of each trial on a log scale: RMS over time of
    ||[e_x, e_y, e_theta]|| and its maximum."""
    n = len(metrics)
    k = np.array([m.get("trial", i + 1) for i, m in enumerate(metrics)], float)
    rms = np.array([m.get("rms_error", np.nan) for m in metrics], float)
    peak = np.array([m.get("max_error", np.nan) for m in metrics], float)
    fig = Figure(figsize=(7.0, 4.6))
    fig.subplots_adjust(left=0.11, right=0.98, bottom=0.11, top=0.93)
    ax = fig.add_subplot()
    ax.semilogy(k, peak, color="0.6", lw=1.0, marker="^", ms=4, label="max over t of ||e||")
    ax.semilogy(k, rms, color="0.25", lw=1.2, label="rms over t of ||e||")
    ax.scatter(
        k,
        rms,
        c=[trial_rgb(int(i), n) for i in k],
        s=28,
        zorder=3,
        edgecolors="0.2",
        linewidths=0.5,
    )
    ax.set_xlabel("trial k")
    ax.set_ylabel("error norm ||e_k|| (m, rad)")
    ax.grid(True, which="both", alpha=0.3)
    if n <= 20:
        ax.set_xticks(k)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Error norm per trial (cf. paper Figs. 7 and 11)")
    return fig


INPUT_TRIALS_SHOWN = 6  # trials drawn in the inputs figure: first, last, evenly between
LIMIT_STYLE = {"color": "tab:red", "linestyle": ":", "linewidth": 1.2}


def shown_trials(n: int, most: int = INPUT_TRIALS_SHOWN) -> list[int]:
    """1-based trials a per-trial figure draws: all up to `most`, else first, last and
    evenly spaced ones between."""
    if n <= most:
        return list(range(1, n + 1))
    return sorted({int(round(k)) for k in np.linspace(1, n, most)})


def inputs_figure(
    trials: Sequence[TrialData],
    vehicle: VehicleParams,
    wheels: tuple[float, float, float] | None = None,
) -> Figure:
    """Speed v and bicycle steering angle delta = arctan(omega L / v) (eq. 25) over time:
    per trial the input the law gave (learned, dashed) and the one the car got after its
    limits (applied, solid); the limits v_min, v_max, +-delta_max dotted red; the samples
    where a limit clipped the input marked under each panel (last trial drawn).

    wheels (track b, wheel radius r, wheel-speed limit w_max) of a robot steered by its
    wheel speeds: the second panel is the yaw rate omega itself, and the limits are the
    wheels': |v| <= w_max r, and |omega| <= 2 (w_max r - |v|) / b at the last trial's
    applied speed (one wheel at w_max)."""
    n = len(trials)
    L = vehicle.wheelbase
    fig = Figure(figsize=(8.0, 5.8))
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.08, top=0.95, hspace=0.08)
    ax_v, ax_d = fig.subplots(2, 1, sharex=True)
    last = trials[-1]
    for k in shown_trials(n):
        tr = trials[k - 1]
        color = trial_rgb(k, n)
        applied = tr.extras.get("applied_input", tr.input)
        for u, style, kind in ((tr.input, "--", "learned"), (applied, "-", "applied")):
            label = f"trial {k} {kind}" if k in (1, n) else None
            if wheels is None:
                second = np.degrees(steering_from_omega(u[:, 0], u[:, 1], L))
            else:
                second = u[:, 1]
            lw = 1.5 if k == n else 0.9
            ax_v.plot(tr.time, u[:, 0], style, color=color, lw=lw, label=label, gid=f"{kind} {k}")
            ax_d.plot(tr.time, second, style, color=color, lw=lw, label=label, gid=f"{kind} {k}")
    if wheels is None:
        for y in (vehicle.v_min, vehicle.v_max):
            ax_v.axhline(y, gid="limit", **LIMIT_STYLE)
        for y in (-np.degrees(vehicle.delta_max), np.degrees(vehicle.delta_max)):
            ax_d.axhline(y, gid="limit", **LIMIT_STYLE)
    else:
        track, radius, w_max = wheels
        for y in (-w_max * radius, w_max * radius):
            ax_v.axhline(y, gid="limit", **LIMIT_STYLE)
        v_last = np.abs(last.extras.get("applied_input", last.input)[:, 0])
        reach = 2.0 * np.maximum(w_max * radius - v_last, 0.0) / track
        for sign in (-1.0, 1.0):
            ax_d.plot(last.time, sign * reach, gid="limit", **LIMIT_STYLE)
    sat = np.asarray(last.extras.get("saturated", np.zeros(len(last.time))), float) > 0
    for ax in (ax_v, ax_d):
        if sat.any():
            lo = ax.get_ylim()[0]
            ax.plot(last.time[sat], np.full(sat.sum(), lo), "|", color="tab:red", ms=8,
                    label=f"trial {n}: clipped ({sat.sum()} samples)", gid="saturated")  # fmt: skip
        ax.grid(True, alpha=0.3)
    ax_v.set_ylabel("v (m/s)")
    ax_d.set_ylabel("delta (deg)" if wheels is None else "omega (rad/s)")
    ax_d.set_xlabel("t (s)")
    ax_v.legend(loc="best", fontsize=7, ncol=2)
    ax_v.set_title("Inputs per trial: learned (dashed) and applied (solid); limits dotted red")
    return fig


#: the run's figures, in the order render_figures writes them (sim.run.figure_workers shares
#: them among its processes by these names).
FIGURE_NAMES = (
    "fig04_08_trajectories.png",
    "fig05_09_switching.png",
    "fig06_10_error_surfaces.png",
    "fig07_11_error_norm.png",
    "inputs.png",
)


def warm_up() -> None:
    """Draw a throw-away 3D figure: fonts and mplot3d loaded (sim/run/figure_workers.py does
    this while the trials run)."""
    fig = Figure(figsize=(1.0, 1.0), layout="constrained")
    fig.add_subplot(projection="3d").set_title("warm-up")
    FigureCanvasAgg(fig).draw()


def render_figures(
    out_dir: Path,
    reference: ReferenceSamples,
    trials: Sequence[TrialData],
    metrics: Sequence[dict],
    n_sectors: int,
    vehicle: VehicleParams | None = None,
    only: Sequence[str] | None = None,
    wheels: tuple[float, float, float] | None = None,
) -> list[Path]:
    """Write the paper's figures for a run into out_dir (created, unless there is no
    trial to draw: then nothing is written), and with `vehicle`
    (the car's limits; with `wheels` a robot steered by its wheel speeds, inputs_figure) the
    inputs figure; returns the PNG paths. only: the names (of
    FIGURE_NAMES) to draw, default all (sim.run.figure_workers draws shares of them).

    The switching figure is left out when the final trial has no sector record and the
    law has more than one sector.
    """
    if not trials:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    makers = {
        "fig04_08_trajectories.png": lambda: trajectories_figure(reference, trials),
        "fig05_09_switching.png": lambda: switching_figure(
            reference, trials[-1], len(trials), max(int(n_sectors), 1)
        ),
        "fig06_10_error_surfaces.png": lambda: error_surfaces_figure(trials),
        "fig07_11_error_norm.png": lambda: error_norm_figure(metrics),
        "inputs.png": lambda: None if vehicle is None else inputs_figure(trials, vehicle, wheels),
    }
    paths = []
    for name in FIGURE_NAMES:
        if only is not None and name not in only:
            continue
        fig = makers[name]()
        if fig is not None:
            paths.append(_save(fig, out / name))
    return paths


def comparison_figure(rows: Sequence[dict]) -> Figure:
    """Error per trial of several runs (rows of sim.run.compare.row): rms_error and RMS position
    error on log scales, one line per run."""
    fig = Figure(figsize=(10.0, 4.4), layout="constrained")
    axes = fig.subplots(1, 2)
    for key, ax, label in (
        ("rms_error", axes[0], "rms over t of ||e|| (m, rad)"),
        ("rms_position_error", axes[1], "RMS position error (m)"),
    ):
        for r in rows:
            v = np.array([np.nan if x is None else x for x in r[key]], float)
            ax.semilogy(np.arange(1, len(v) + 1), v, marker="o", ms=3, lw=1.2, label=r["run"])
        ax.set_xlabel("trial k")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[1].axhline(0.05, color="0.5", ls="--", lw=0.8)
    axes[1].axhline(0.01, color="0.5", ls=":", lw=0.8)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle("Error per trial, runs compared (dashed 5 cm, dotted 1 cm)")
    return fig


def render_comparison(path: Path, rows: Sequence[dict]) -> Path:
    """Write the comparison figure to `path` (PNG)."""
    return _save(comparison_figure(rows), Path(path))
