"""The error surface drawn with its scales: log10 ||e|| over (trial, time) as a colour-mapped
image in a 2D view, with time in seconds across, trials down, and a colour bar.

A 2D view has no axes of its own, so the scales are drawn: the image is stretched to span
x in [0, T] s (its C columns evenly over the trial) and y in [0, H] with one row of height
H / n_trials per trial (trial 1 at the top); tick labels are points with text; the colour
bar is a second depth image with the same colour map, its values running from 1 at the top
to 0 over the range [0, 1], logged once: a colour map depends only on where a value lies in
its range, so a colour of the bar at height y means the log10 ||e|| that its tick labels,
placed by the surface's current range, give there.
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr

from sim.recording.arrow import (
    depth_image_arrow,
    depth_image_constant,
    labelled_points_arrow,
    points_constant,
)

COLORMAP = "Viridis"
ASPECT = 0.5  # H / T of the drawn surface
BAR_ROWS = 64  # resolution of the colour bar
TICK_RGBA = (220, 220, 220, 255)


def nice_ticks(lo: float, hi: float, most: int = 7) -> np.ndarray:
    """Round tick values in [lo, hi]: steps of 1, 2 or 5 x 10^k, at most `most` of them."""
    span = max(hi - lo, 1e-12)
    for k in range(int(math.floor(math.log10(span / most))), 20):
        for m in (1.0, 2.0, 5.0):
            step = m * 10.0**k
            if span / step <= most:
                first = math.ceil(lo / step - 1e-9) * step
                return np.arange(first, hi + 1e-9 * step, step)
    return np.array([lo, hi])


class SurfaceLayout:
    """Where the surface, its colour bar and its labels go (units: s across, rows down)."""

    def __init__(self, duration: float, n_columns: int, n_trials: int) -> None:
        self.width = max(float(duration), 1e-6)  # T, s
        self.height = ASPECT * self.width  # H, drawn units
        self.n_columns = max(int(n_columns), 1)
        self.n_trials = max(int(n_trials), 1)
        self.row = self.height / self.n_trials
        self.bar_x = 1.06 * self.width  # left edge of the colour bar
        self.bar_w = 0.04 * self.width
        self._depth: dict | None = None  # constant components, built on first use
        self._ticks: dict = {}
        self._trial_labels: list[str] | None = None  # the trial ticks last returned

    def bounds(self) -> tuple[float, float, float, float]:
        """x_min, x_max, y_min, y_max of the 2D view (labels included)."""
        return (-0.16 * self.width, 1.3 * self.width, -0.12 * self.height, 1.18 * self.height)

    def static_entities(self) -> dict[str, list]:
        """Entity -> archetypes logged once: the image and bar placements, the time axis."""
        t = nice_ticks(0.0, self.width)
        y = np.full(len(t), 1.04 * self.height)
        return {
            "/error_surface/log10_norm": [
                rr.Transform3D(scale=[self.width / self.n_columns, self.row, 1.0])
            ],
            "/error_surface/colorbar": [
                rr.Transform3D(
                    translation=[self.bar_x, 0.0, 0.0],
                    scale=[self.bar_w, self.height / BAR_ROWS, 1.0],
                ),
            ],
            "/error_surface/time_axis": [
                rr.Points2D(
                    np.column_stack([t, y]),
                    labels=[f"{v:g} s" for v in t],
                    radii=[0.004 * self.width],
                    colors=[TICK_RGBA],
                    show_labels=True,
                ),
                rr.LineStrips2D(
                    [[[0.0, 1.005 * self.height], [self.width, 1.005 * self.height]]],
                    colors=[TICK_RGBA],
                    radii=[0.002 * self.width],
                ),
            ],
            "/error_surface/titles": [
                rr.Points2D(
                    [[self.bar_x, -0.07 * self.height], [0.5 * self.width, 1.12 * self.height]],
                    labels=["log10 ||e||", "time (s)"],
                    radii=[0.004 * self.width],
                    colors=[TICK_RGBA],
                    show_labels=True,
                )
            ],
        }

    def colorbar(self) -> dict:
        """The colour bar's image, logged once: rr.DepthImage(values 1 at the top to 0 at
        the bottom (BAR_ROWS, 1), meter=1, colormap=COLORMAP, depth_range=[0, 1]) as Arrow
        arrays (descriptor -> array, for a static log)."""
        bar = np.linspace(1.0, 0.0, BAR_ROWS, dtype=np.float32)[:, None]
        return depth_image_arrow(bar, (0.0, 1.0), self._depth_constant())

    def _depth_constant(self) -> dict:
        if self._depth is None:
            self._depth = depth_image_constant(meter=1.0, colormap=COLORMAP)
        return self._depth

    def entities(self, values: np.ndarray, lo: float, hi: float) -> dict[str, dict]:
        """Entity -> components (descriptor -> Arrow array, for a static log) re-logged with
        the surface: the image of values (trial, column) mapped over [lo, hi]; the trial
        ticks and the colour bar's ticks (value v at the bar's height for (v - lo) / (hi -
        lo)). What rr.DepthImage(values, meter=1, colormap=COLORMAP, depth_range=[lo, hi])
        and rr.Points2D(positions, labels=..., radii=..., colors=[TICK_RGBA],
        show_labels=True) give, built directly (sim/recording/arrow.py; the SDK's
        archetypes cost ~1 ms a summary). The trial ticks only when they differ from the
        last returned (a static entity keeps its last value)."""
        if not self._ticks:
            self._ticks = points_constant(
                radii=[0.004 * self.width], colors=[TICK_RGBA], show_labels=True
            )
        n = len(values)
        # trial 1, then whole round multiples (step >= 1) far enough below it to keep
        # the labels apart
        # the label spacing follows the full height (n_trials rows), so labels stay apart
        # while the rows fill in
        step_ticks = nice_ticks(0.0, float(self.n_trials), most=6)
        step = float(step_ticks[1] - step_ticks[0]) if len(step_ticks) > 1 else 1.0
        if step < 1.0:
            step_ticks, step = np.arange(0.0, self.n_trials + 1.0), 1.0
        keep = (step_ticks >= 1.0 + 0.75 * step) & (step_ticks <= n)
        trials = np.r_[1.0, step_ticks[keep]] if n else np.array([])
        ty = (trials - 0.5) * self.row
        cv = nice_ticks(lo, hi, most=6)
        cy = (hi - cv) / max(hi - lo, 1e-12) * self.height
        depth = self._depth_constant()
        out = {"/error_surface/log10_norm": depth_image_arrow(values, (lo, hi), depth)}
        labels = [f"trial {int(k)}" for k in trials]
        if labels != self._trial_labels:  # they change only when a tick's row fills in
            self._trial_labels = labels
            out["/error_surface/trial_axis"] = labelled_points_arrow(
                np.column_stack([np.full(len(trials), -0.07 * self.width), ty]),
                labels,
                self._ticks,
            )
        return {
            **out,
            "/error_surface/colorbar_axis": labelled_points_arrow(
                np.column_stack([np.full(len(cv), self.bar_x + 1.3 * self.bar_w), cy]),
                [f"{v:g}" for v in cv],
                self._ticks,
            ),
        }
