"""The run figures (paper Figs. 4-11): files written, real PNGs of the size asked for, the
trial colours those of the recording, and robustness to one trial, failed trials and a law
without sectors."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from conftest import paper_ellipse_experiment
from matplotlib.backends.backend_agg import FigureCanvasAgg

from ilc.trial import TrialData
from sim.colors import to_rgb8, trial_rgb, trial_rgb8
from sim.figures import (
    DPI,
    SURFACE_MAX_COLUMNS,
    error_norm_figure,
    error_surfaces_figure,
    render_figures,
    switching_figure,
    trajectories_figure,
)

DT = 0.05  # s
N_TRIALS = 3
NAMES = [
    "fig04_08_trajectories.png",
    "fig05_09_switching.png",
    "fig06_10_error_surfaces.png",
    "fig07_11_error_norm.png",
]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run():
    return paper_ellipse_experiment(N_TRIALS, DT)


def _png_size(path: Path) -> tuple[int, int]:
    """Width, height from the IHDR chunk (PNG spec: signature, then IHDR first)."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    assert head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def test_render_figures_writes_four_pngs(run, tmp_path):
    samples, result = run
    paths = render_figures(tmp_path / "figures", samples, result.trials, result.metrics, 4)
    assert [p.name for p in paths] == NAMES
    for p in paths:
        assert p.is_file()
        size = p.stat().st_size
        assert 20_000 < size < 3_000_000, (p.name, size)
        w, h = _png_size(p)
        # every figure at least 6 x 4 inches at DPI, none absurdly large
        assert 6 * DPI <= w <= 16 * DPI and 4 * DPI <= h <= 8 * DPI, (p.name, w, h)


def test_trajectory_colours_match_recording(run):
    samples, result = run
    fig = trajectories_figure(samples, result.trials)
    ax = fig.axes[0]
    (trials,) = ax.collections[:1]  # every trial in one artist (issue 27)
    colors = trials.get_colors()
    for k in range(1, N_TRIALS + 1):
        # the recording's colour of trial k (sim.colors) is the figure's colour of trial k
        assert to_rgb8(colors[k - 1][:3]) == trial_rgb8(k, N_TRIALS)
    lines = ax.get_lines()
    assert lines[0].get_linestyle() == "--"  # the reference, dashed
    assert lines[1].get_marker() == "s"  # the start, a square
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert "Figs. 4 and 8" in ax.get_title()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["trial 1", f"trial {N_TRIALS}", "reference", "start"]


def test_trajectories_content_as_one_line_per_trial_drew_it(run):
    """The figure before issue 27 drew one Line2D per trial (width 0.9, the last 1.6) over
    the dashed reference and the start square. The collection holds the same: one segment
    per trial with its finite x-y samples, colour and width; the same data limits (the
    bounding box of every trial and the reference); two lines besides."""
    samples, result = run
    ax = trajectories_figure(samples, result.trials).axes[0]
    assert len(ax.collections) == 1 and len(ax.get_lines()) == 2
    lc = ax.collections[0]
    assert lc.get_rasterized()
    segs = lc.get_segments()
    assert len(segs) == N_TRIALS
    for seg, tr in zip(segs, result.trials, strict=True):
        np.testing.assert_array_equal(seg, tr.state[:, :2])
    widths = list(lc.get_linewidths())
    assert widths == [0.9] * (N_TRIALS - 1) + [1.6]
    xy = np.vstack([tr.state[:, :2] for tr in result.trials] + [samples.state[:, :2]])
    np.testing.assert_allclose(ax.dataLim.min, xy.min(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ax.dataLim.max, xy.max(axis=0), rtol=0, atol=1e-12)


def test_error_surfaces_one_surface_per_channel_rasterised(run):
    """Figs. 6 and 10: per channel one surface over (time, trial) of e_c, rasterised; its z
    range that of the error (the thinned columns include both ends of the trial)."""
    _, result = run
    fig = error_surfaces_figure(result.trials)
    FigureCanvasAgg(fig).draw()  # a 3D collection makes its 2D paths when drawn
    err = np.stack([tr.error for tr in result.trials])
    for c, ax in enumerate(fig.axes):
        (surf,) = ax.collections
        assert surf.get_rasterized()
        m = len(result.trials[0].time)
        cols = min(m, SURFACE_MAX_COLUMNS)
        assert len(surf.get_paths()) == (N_TRIALS - 1) * (cols - 1)
        z_lo, z_hi = ax.get_zlim()
        assert z_lo <= err[:, :, c].min() and err[:, :, c].max() <= z_hi


def test_switching_shows_sector_of_final_trial(run):
    samples, result = run
    trial = result.trials[-1]
    fig = switching_figure(samples, trial, N_TRIALS, 4)
    step = fig.axes[0].get_lines()[0]
    np.testing.assert_array_equal(step.get_ydata(), trial.extras["sector"])
    assert "Figs. 5 and 9" in fig.axes[0].get_title()
    assert fig.axes[1].get_xlabel() == "time t (s)"


def test_no_sector_record(run, tmp_path):
    samples, result = run
    bare = [
        TrialData(t.time, t.state, t.input, t.error, {"delta": t.extras["delta"]})
        for t in result.trials
    ]
    # a switched law whose trials carry no sector record: no switching figure (there is no
    # record to draw), the other three written as real PNGs
    paths = render_figures(tmp_path / "a", samples, bare, result.metrics, 4)
    assert [p.name for p in paths] == [n for n in NAMES if "switching" not in n]
    assert all(_png_size(p)[0] >= 6 * DPI for p in paths)
    assert sorted(q.name for q in (tmp_path / "a").iterdir()) == sorted(p.name for p in paths)
    # a single-sector law: the switching figure shows sector 0 at every sample of the last
    # trial, on a one-tick axis
    paths = render_figures(tmp_path / "b", samples, bare, result.metrics, 1)
    assert [p.name for p in paths] == NAMES
    fig = switching_figure(samples, bare[-1], N_TRIALS, 1)
    step = fig.axes[0].get_lines()[0]
    np.testing.assert_array_equal(step.get_xdata(), bare[-1].time)
    np.testing.assert_array_equal(step.get_ydata(), np.zeros(len(bare[-1].time)))
    assert list(fig.axes[0].get_yticks()) == [0.0]


def test_one_trial_and_failed_trial(run, tmp_path):
    samples, result = run
    failed = result.trials[1]
    state = failed.state.copy()
    state[60:] = np.nan  # the trial stopped at sample 60
    err = failed.error.copy()
    err[60:] = np.nan
    broken = TrialData(failed.time, state, failed.input, err, failed.extras, "flipped")
    metrics = [*result.metrics[:1], {"trial": 2, "rms_error": float("nan")}]
    paths = render_figures(tmp_path / "f", samples, [result.trials[0], broken], metrics, 4)
    assert [p.name for p in paths] == NAMES
    # the failed trial is drawn up to where it stopped: its 60 finite samples, exactly
    segs = trajectories_figure(samples, [result.trials[0], broken]).axes[0].collections[0]
    segs = segs.get_segments()  # one segment per trial (one LineCollection)
    np.testing.assert_array_equal(segs[0], result.trials[0].state[:, :2])
    np.testing.assert_array_equal(segs[1], state[:60, :2])
    # and the error norm shows trial 1's rms and a gap (nan) for trial 2
    rms_line = error_norm_figure(metrics).axes[0].get_lines()[1]
    np.testing.assert_array_equal(rms_line.get_xdata(), [1.0, 2.0])
    np.testing.assert_array_equal(rms_line.get_ydata(), [result.metrics[0]["rms_error"], np.nan])
    # one trial: every figure written; the surfaces are single lines of that trial's error
    one = result.trials[:1]
    paths = render_figures(tmp_path / "one", samples, one, result.metrics[:1], 4)
    assert [p.name for p in paths] == NAMES
    surfaces = error_surfaces_figure(one)
    for c, ax in enumerate(surfaces.axes):
        (line,) = ax.get_lines()
        z = np.asarray(line.get_data_3d()[2])
        np.testing.assert_array_equal(z, one[0].error[:, c])  # every sample (S < thinning)
    assert trial_rgb(1, 1) == trial_rgb(1, 30)  # the first trial's colour never depends on n


def test_no_trials_writes_nothing(run, tmp_path):
    samples, _ = run
    out = tmp_path / "none"
    assert render_figures(out, samples, [], [], 4) == []
    assert not out.exists()  # not even an empty figures folder
    from sim.run.figure_workers import FigureWorkers

    workers = FigureWorkers()
    assert workers.render(out, samples, [], [], 4) == []
    assert not out.exists() and workers.procs == []  # and the workers were ended


def test_worker_processes_draw_the_same_files(run, tmp_path):
    """sim.run.figure_workers: the figures shared among worker processes are the same PNGs,
    byte for byte, as drawn in the run's process, returned in the same order."""
    from sim import figures
    from sim.robots.vehicle import VehicleParams
    from sim.run import figure_workers
    from sim.run.figure_workers import FigureWorkers

    assert figure_workers.FIGURE_NAMES == figures.FIGURE_NAMES
    assert sorted(n for share in figure_workers.SHARES for n in share) == sorted(
        figures.FIGURE_NAMES
    )
    samples, result = run
    args = (samples, result.trials, result.metrics, 4)
    here = render_figures(tmp_path / "here", *args, vehicle=VehicleParams())
    there = FigureWorkers().render(tmp_path / "there", *args, vehicle=VehicleParams())
    assert [p.name for p in there] == [p.name for p in here] == [*NAMES, "inputs.png"]
    for a, b in zip(here, there, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name
