"""The Recorder: a run streamed to a rerun recording, trial by trial (sim/recording/__init__.py
lists the entities and timelines)."""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from ilc.errors import JetracerError
from ilc.trial import TrialData
from sim.colors import REFERENCE_RGB, grade, to_rgb8, trial_grade, trial_rgb8
from sim.recording.arrow import (
    BAR_ABSCISSA,
    BAR_COLOR_ARROW,
    BAR_COLOR_DESC,
    BAR_VALUES,
    MARKDOWN_ARROW,
    MEDIA_DESC,
    SCALARS,
    SERIES_COLORS,
    SERIES_NAMES,
    TEXT,
    first_row_column,
    log_static,
    scalars_arrow,
    send_chunk,
    strip_arrow,
    tensor_arrow,
    text_arrow,
    time_column,
    tinted,
    transform_arrow,
)
from sim.recording.blueprint import (
    APPLIED,
    OTHER_ROOT,
    SIGNALS_ROOT,
    blueprint,
    signal_names,
)
from sim.recording.car import CarGeometry, car_geometry, shape_batches, wheels_motion
from sim.recording.surface import SurfaceLayout
from sim.robots.channels import group_columns, layout
from sim.robots.plant import World

if TYPE_CHECKING:  # the writer process (sim/recording/writer.py) need not import scipy
    from sim.scenario.references import ReferenceSamples

APP_ID = "jetracer-ilc"
SURFACE_MAX_COLUMNS = 300  # time columns of the error surface (samples are picked evenly)
# the summaries over trials (error surface, convergence chart, metrics table) and the
# per-trial metric rows are sent after trial 1, every SUMMARY_EVERY-th, the last (and a
# failed one) and at close(): a summary re-sends its parts whole (the surface, the table
# and the chart grow with the trials), about as much work as three trials' signals, and a
# chunk per metric row was a fifth of a trial's chunks. Every 10th, as the car animation
# by default (recording.world_every): a live viewer's summaries are at most 9 trials old,
# and a killed run's recording lacks the metrics and summaries of at most the 9 trials
# before the kill (their signals and paths are in the file, their metrics in the run
# directory's store)
SUMMARY_EVERY = 10
LOG10_FLOOR = 1e-12  # ||e|| below this is drawn as this in the log10 views
METRICS = "/metrics/per_trial"  # every numeric metric, one row per trial on `trial`
METRIC_ORDER = ("rms_error", "max_error", "rms_position_error", "final_error", "wall_time")
# the metrics table's columns: (metric, heading)
TABLE_COLUMNS = (
    ("rms_error", "rms \u2016e\u2016"),
    ("max_error", "max \u2016e\u2016"),
    ("rms_position_error", "rms position (m)"),
    ("final_error", "final \u2016e\u2016"),
    ("saturated_fraction", "saturated"),
    ("wall_time", "wall (s)"),
)
TABLE_ROWS = 200  # the table shows the newest this many trials (all of them in most runs)
APPLIED_ALPHA = 0x60  # of 0xFF: the applied input's band (its width: blueprint.py)


def trial_path(k: int) -> str:
    """The per-trial leaf of every per-trial entity: trial_001, trial_002, ..."""
    return f"trial_{k:03d}"


def flatten_properties(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts, dataclasses, lists and arrays -> {"a.b.0": value} with values a rerun
    AnyValues accepts: bool, int, float, str, or flat lists of float / str. Numeric arrays
    of more than one dimension are stored flat with a `<key>.shape` entry; None as "None"."""
    out: dict[str, Any] = {}
    key = prefix or "value"
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten_properties(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(obj, (np.generic,)):
        obj = obj.item()
    if obj is None:
        out[key] = "None"
    elif isinstance(obj, (bool, int, float, str)):
        out[key] = obj
    elif isinstance(obj, Path):
        out[key] = str(obj)
    elif isinstance(obj, (list, tuple, np.ndarray)):
        items = list(obj) if not isinstance(obj, np.ndarray) else None
        if items is not None and items and all(isinstance(v, str) for v in items):
            out[key] = [str(v) for v in items]
            return out
        try:
            arr = np.asarray(obj)
        except ValueError:
            arr = np.asarray([], dtype=object)
        if arr.size == 0 and arr.dtype != object:
            out[key] = "[]"
        elif arr.dtype.kind in "biuf":
            out[key] = [float(v) for v in arr.ravel()]
            if arr.ndim > 1:
                out[f"{key}.shape"] = [float(n) for n in arr.shape]
        else:
            for i, v in enumerate(obj):
                out.update(flatten_properties(v, f"{key}.{i}"))
    else:
        out[key] = str(obj)
    return out


def _surface_columns(n_samples: int) -> np.ndarray:
    """Sample indices (C,) kept in the error surface: all, or SURFACE_MAX_COLUMNS evenly."""
    if n_samples <= SURFACE_MAX_COLUMNS:
        return np.arange(n_samples)
    return np.unique(np.round(np.linspace(0, n_samples - 1, SURFACE_MAX_COLUMNS)).astype(int))


def percentile_linear(x: np.ndarray, q: float) -> float:
    """np.percentile(x, q) of a flat float array without NaN (its default, linear method):
    the same arithmetic on the two order statistics it interpolates, found with
    np.partition. np.percentile's Python layers cost ~0.5 ms a call after a trial's physics
    (tests/test_recording.py checks the two agree bit for bit)."""
    n = x.size
    virtual = (n - 1) * (q / 100)
    if virtual >= n - 1:
        return float(x.max())
    prev = int(math.floor(virtual))
    part = np.partition(x, [prev, prev + 1])
    a, b = part[prev], part[prev + 1]
    t = virtual - prev
    # numpy's _lerp: a + (b - a) t, or b - (b - a)(1 - t) for t >= 0.5, in x's dtype
    diff = b - a
    return float(b - diff * (1 - t) if t >= 0.5 else a + diff * t)


def _log10(x: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.log10(np.maximum(x, LOG10_FLOOR))


class Recorder:
    """Streams a run to `path` (and, with `connect`, live to a viewer at that gRPC URL).

    properties: the resolved scenario, gains, certificate, versions, ... (nested dicts);
    each top-level entry becomes one recording property. reference: the reference sampled
    on the trial grid. car: the car's geometry, when the caller has drawn it from the world
    already (the writer process gets it so; else from `world`). Headless: never spawns a
    viewer.
    """

    def __init__(
        self,
        path: Path,
        run_id: str,
        properties: dict,
        reference: ReferenceSamples,
        n_trials: int,
        world: World,
        connect: str | None = None,
        *,
        channels: Iterable[str] | None = None,
        world_every: int = 10,
        car: CarGeometry | None = None,
    ) -> None:
        self.path = Path(path)
        self.run_id = str(run_id)
        self.reference = reference
        self.n_trials = int(n_trials)
        self.world = world
        self.world_every = max(int(world_every), 1)
        self.connect = connect
        self._car = car if car is not None else car_geometry(world)
        self._rms: list[float] = []
        self._trials: list[int] = []
        self._surface_idx = _surface_columns(len(reference.time))
        duration = float(reference.time[-1]) if len(reference.time) else 1.0
        self._surface_layout = SurfaceLayout(duration, len(self._surface_idx), self.n_trials)
        self._surface: list[np.ndarray] = []  # per trial (C,) log10 ||e|| at kept samples
        # the same rows stacked as they come (trial, C), while every row has C columns
        self._surface_buf = np.empty((max(self.n_trials, 1), len(self._surface_idx)), np.float32)
        self._surface_full = True
        self._surface_logged = 0  # rows in the last logged surface
        self._animated: set[int] = set()
        self._last: tuple[int, TrialData] | None = None
        self._metric_names: list[str] = []  # channel names of /metrics/per_trial
        self._series_parts: dict[tuple, pa.Array] = {}  # the SeriesLines names columns
        self._color_columns: dict[tuple, dict[int, pa.Array]] = {}  # names -> trial -> colours
        self._applied: dict[tuple[str, ...], np.ndarray | None] = {}
        self._metric_rows: list[str] = []  # the metrics table, one markdown row per trial
        self._metric_pending: list[tuple[int, list[float]]] = []  # rows not yet sent
        self._wheel_shapes: list[tuple[str, dict]] | None = None  # cached wheel components
        self._body_shapes: dict | None = None  # cached body components (colour replaced)
        self._colors: dict[int, tuple[int, int, int]] = {}  # trial -> RGB 0..255
        self._closed = False
        self._warned = False
        self._time_index: tuple[np.ndarray, dict[str, pa.Array]] | None = None

        self.path.parent.mkdir(parents=True, exist_ok=True)
        # send_properties=False: no wall-clock start time, so identical runs give identical data
        self.rec = rr.RecordingStream(APP_ID, recording_id=self.run_id, send_properties=False)
        self.rec.set_log_time_enabled(False)
        self._native = self.rec.to_native()
        sinks: list[Any] = [rr.FileSink(str(self.path))]
        if connect:
            sinks.append(rr.GrpcSink(connect))
        # the blueprint's channels, expected from what the plant declares; re-sent when
        # the first trial logs others
        self._layout = layout(channels if channels is not None else ())
        ref_xy = np.asarray(reference.state[:, :2], float)
        margin = 0.15 * float(np.ptp(ref_xy, axis=0).max()) + 0.1
        lo, hi = ref_xy.min(axis=0) - margin, ref_xy.max(axis=0) + margin
        self._xy_bounds = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
        self.rec.set_sinks(*sinks, default_blueprint=self._blueprint())
        self.rec.send_recording_name(self.run_id)
        self._send_properties(properties)
        self._log_static()
        if connect:
            try:
                self.rec.flush()
            except RuntimeError as exc:
                self.rec.disconnect()
                raise JetracerError(
                    f"recording: cannot reach the rerun viewer at {connect} ({exc}); start "
                    "one with `rerun` (it listens on rerun+http://127.0.0.1:9876/proxy) or "
                    "run without --connect"
                ) from None
        # file only: no flush here, the first log_trial's writes these with trial 1 (a run
        # stopped before that closes the stream, which flushes them)

    def _color(self, k: int) -> tuple[int, int, int]:
        """trial_rgb8(k, n_trials); those of trials 1..n_trials computed at once (the same
        arithmetic, vectorised: one call costs what all of them do)."""
        if not self._colors and 0 < self.n_trials <= 10_000:
            n = self.n_trials
            rgb = np.clip(np.round(grade(trial_grade(np.arange(1, n + 1), n)) * 255.0), 0, 255)
            self._colors = {
                i + 1: (int(r), int(g), int(b)) for i, (r, g, b) in enumerate(rgb.astype(int))
            }
        color = self._colors.get(k)
        if color is None:  # a trial beyond n_trials (or n_trials too many to precompute)
            color = self._colors[k] = trial_rgb8(k, self.n_trials)
        return color

    def _blueprint(self) -> rrb.Blueprint:
        return blueprint(self._layout, self._xy_bounds, self._surface_layout.bounds())

    # -- static content -----------------------------------------------------------------

    def _send_properties(self, properties: dict) -> None:
        loose: dict[str, Any] = {}
        for name, value in (properties or {}).items():
            flat = flatten_properties(value)
            if isinstance(value, dict) or dataclasses.is_dataclass(value):
                if flat:
                    self.rec.send_property(str(name), rr.AnyValues(**flat))
            else:
                loose.update(flatten_properties(value, str(name)))
        loose.update(
            run_id=self.run_id,
            n_trials=self.n_trials,
            plant=self.world.kind,
            world_every=self.world_every,
        )
        self.rec.send_property("run", rr.AnyValues(**loose))

    def _log_static(self) -> None:
        rec, ref = self.rec, self.reference
        grey = to_rgb8(REFERENCE_RGB)
        xy = np.asarray(ref.state[:, :2], float)
        rec.log(
            "/reference/path",
            rr.LineStrips2D([xy], colors=[grey], radii=[0.01], labels=["reference"]),
            static=True,
        )
        rec.log("/reference/start", rr.Points2D(xy[:1], colors=[grey], radii=[0.04]), static=True)
        # 2D views draw y down; a mirror on the parents shows x-y with y up (values unchanged)
        flip = rr.Transform3D(scale=[1.0, -1.0, 1.0])
        rec.log("/reference", flip, static=True)
        rec.log("/trials", flip, static=True)

        lo, hi = xy.min(axis=0), xy.max(axis=0)
        for p in self.world.patches:
            lo = np.minimum(lo, [p.x_min, p.y_min])
            hi = np.maximum(hi, [p.x_max, p.y_max])
        lo, hi = lo - 1.0, hi + 1.0
        rec.log(
            "/world/floor",
            rr.Boxes3D(
                mins=[[lo[0], lo[1], -0.01]],
                sizes=[[*(hi - lo), 0.01]],
                colors=[(90, 90, 90, 255)],
                fill_mode="solid",
            ),
            static=True,
        )
        for i, p in enumerate(self.world.patches):
            mu = float(p.friction)
            # low friction blue, high friction brown; mu = 1 (dry floor) in between
            shade = np.clip(mu, 0.0, 1.5) / 1.5
            color = to_rgb8((0.25 + 0.5 * shade, 0.45, 0.9 - 0.6 * shade))
            rec.log(
                f"/world/patches/patch_{i}",
                rr.Boxes3D(
                    mins=[[p.x_min, p.y_min, 0.0]],
                    sizes=[[p.x_max - p.x_min, p.y_max - p.y_min, 0.001]],
                    colors=[(*color, 200)],
                    labels=[f"mu = {mu:g}"],
                    fill_mode="solid",
                ),
                static=True,
            )
        for entity, parts in self._surface_layout.static_entities().items():
            rec.log(entity, *parts, static=True)
        self._static("/error_surface/colorbar", self._surface_layout.colorbar())
        rec.log(
            "/world/reference",
            rr.LineStrips3D(
                [np.column_stack([xy, np.full(len(xy), 0.002)])], colors=[grey], radii=[0.006]
            ),
            static=True,
        )

    def _series_style(self, names: list[str], k: int, rows: int) -> dict:
        """The SeriesLines of one trial's signal entity as columns of its data chunk, on the
        first row only (a time series keeps a style logged with its first sample for the
        whole line; a test in tests/test_recording.py reads it back there): the channel
        names, and the trial's colour on every channel, the applied inputs fainter. One
        chunk per entity and trial instead of a data chunk and a static style message; the
        display styles shared by every trial (widths, step interpolation) are the views'
        defaults (sim/recording/blueprint.py). The names column is built once, the colour
        columns of all trials at the first."""
        key = (tuple(names), rows)
        name_column = self._series_parts.get(key)
        if name_column is None:
            name_column = first_row_column(pa.array(names, pa.string()), rows)
            self._series_parts[key] = name_column
        columns = self._color_columns.get(key)
        if columns is None:
            # every announced trial's colour column at once: the same arrays as one per
            # trial, built in one loop instead of a little pyarrow work in each trial
            first = range(1, min(self.n_trials, 10_000) + 1)  # as _color: bounded
            columns = self._color_columns[key] = {
                j: self._color_column(names, j, rows) for j in first
            }
        colors = columns.get(k)
        if colors is None:  # a trial beyond the announced ones
            colors = self._color_column(names, k, rows)
        return {SERIES_NAMES: name_column, SERIES_COLORS: colors}

    def _color_column(self, names: list[str], k: int, rows: int) -> pa.Array:
        """Trial k's colour on every channel (the applied inputs fainter), first row only."""
        r, g, b = self._color(k)
        rgb = (r << 24) | (g << 16) | (b << 8)
        applied = self._applied_mask(tuple(names))
        if applied is None:
            packed = np.full(len(names), rgb | 0xFF, np.uint32)
        else:
            packed = np.where(applied, rgb | APPLIED_ALPHA, rgb | 0xFF).astype(np.uint32)
        return first_row_column(pa.array(packed, pa.uint32()), rows)

    def _applied_mask(self, names: tuple[str, ...]) -> np.ndarray | None:
        """Which channels are applied inputs, or None when the list has none."""
        if names not in self._applied:
            mask = np.array([n in APPLIED for n in names], bool)
            self._applied[names] = mask if mask.any() else None
        return self._applied[names]

    # -- the direct path to the SDK's native calls (sim/recording/arrow.py says why) -------

    def _times(self, t: np.ndarray) -> dict[str, pa.Array]:
        """The `time` index column of samples t (S,) s: built once for the trial grid (the
        same for every trial) and reused while the times are equal."""
        cached = self._time_index
        if cached is None or not np.array_equal(cached[0], t):
            cached = self._time_index = (t.copy(), {"time": time_column(t).as_arrow_array()})
        return cached[1]

    def _send(self, entity: str, timelines: dict[str, pa.Array], components: dict) -> None:
        send_chunk(self._native, entity, timelines, components)

    def _static(self, entity: str, components: dict) -> None:
        log_static(self._native, entity, components)

    def animated(self, k: int) -> bool:
        """Whether trial k (1-based) gets the animated car: trial 1, the last, every
        world_every-th."""
        return k == 1 or k == self.n_trials or k % self.world_every == 0

    # -- per trial ----------------------------------------------------------------------

    def log_trial(self, k: int, trial: TrialData, metrics: dict) -> None:
        """Send trial k (1-based): its signals, path and metrics; the summaries (error
        surface, convergence chart, metrics table; re-logged static every SUMMARY_EVERY-th
        trial); the car animation when selected; then flush."""
        if self._closed:
            raise RuntimeError("Recorder.log_trial after close()")
        rec = self.rec
        leaf = trial_path(k)
        color = self._color(k)
        times = self._times(np.asarray(trial.time, float))

        groups = group_columns(trial)
        logged = {group: names for group, (names, _) in groups.items()}
        if list(logged.items()) != list(self._layout.items()):
            # the channels (or their order) differ from what the blueprint expected: re-send
            self._layout = logged
            rec.send_blueprint(self._blueprint(), make_active=True, make_default=True)
        # every registered group side by side in one entity (the views pick channels)
        main = [values for group, (_, values) in groups.items() if group != "other"]
        values = main[0] if len(main) == 1 else np.hstack(main)
        style = self._series_style(signal_names(logged), k, len(values))
        self._send(f"{SIGNALS_ROOT}/{leaf}", times, {SCALARS: scalars_arrow(values), **style})
        if "other" in groups:
            names, values = groups["other"]
            style = self._series_style(names, k, len(values))
            self._send(f"{OTHER_ROOT}/{leaf}", times, {SCALARS: scalars_arrow(values), **style})

        finite = np.all(np.isfinite(trial.state[:, :2]), axis=1)
        xy = np.asarray(trial.state[finite, :2], float)
        self._static(f"/trials/path/{leaf}", strip_arrow(xy, color, 0.006))
        self._log_metrics(k, metrics)
        self._add_surface_row(trial)
        if k == 1 or k % SUMMARY_EVERY == 0 or k >= self.n_trials or trial.failed:
            self._log_summaries()
        if self.animated(k) or trial.failed:
            self._animate(k, trial)
        self._last = (k, trial)
        # blocking: the trial is in the file before the next one runs (kill-safe)
        self._flush()

    def _log_metrics(self, k: int, metrics: dict) -> None:
        """Every numeric metric of trial k as one row of /metrics/per_trial on `trial`: the
        named ones (METRIC_ORDER) first, then those a plant or law adds (saturated_fraction,
        slip peaks, ...) in first-seen order (NaN where a trial lacks one). One entity; the
        rows are kept and sent with the summaries (_send_metric_rows), a chunk for the
        trials since the last one instead of a chunk per trial (the table and chart, which
        show the same numbers, are re-logged then too). The table row and the chart's bar
        are kept for _log_summaries."""
        numeric = {
            key: float(v)
            for key, v in metrics.items()
            if key != "trial" and isinstance(v, int | float | np.number) and not isinstance(v, bool)
        }
        # channels keep their first-seen order; new names are appended (earlier rows keep
        # their columns), the names re-logged
        new = [key for key in METRIC_ORDER if key in numeric and key not in self._metric_names]
        new += sorted(
            key for key in numeric if key not in METRIC_ORDER and key not in self._metric_names
        )
        if new:
            self._metric_names += new
            self.rec.log(METRICS, rr.SeriesLines(names=self._metric_names), static=True)
        self._metric_pending.append((k, [numeric.get(key, math.nan) for key in self._metric_names]))
        self._add_table_row(k, numeric, metrics.get("failed"))
        self._trials.append(k)
        self._rms.append(numeric.get("rms_error", math.nan))

    def _send_metric_rows(self) -> None:
        """The metric rows kept since the last call, one chunk per run of rows of one
        width (a row has the channels known at its trial)."""
        rows, self._metric_pending = self._metric_pending, []
        while rows:
            width = len(rows[0][1])
            n = next((i for i, (_, r) in enumerate(rows) if len(r) != width), len(rows))
            part, rows = rows[:n], rows[n:]
            # what rr.TimeColumn("trial", sequence=...) sends
            trials = {"trial": pa.array([k for k, _ in part], pa.int64())}
            self._send(METRICS, trials, {SCALARS: scalars_arrow(np.array([r for _, r in part]))})

    def _log_summaries(self) -> None:
        """The metric rows kept so far; the error surface, the convergence chart and the
        metrics table of every trial so far, each re-logged static."""
        self._send_metric_rows()
        self._log_surface()
        self._log_table()
        values = _log10(np.array(self._rms))
        self._static(
            "/convergence/log10_rms_error",
            {
                BAR_VALUES: tensor_arrow(values),
                BAR_ABSCISSA: tensor_arrow(np.array(self._trials, float)),
                BAR_COLOR_DESC: BAR_COLOR_ARROW,
            },
        )

    def _add_table_row(self, k: int, numeric: dict[str, float], failed: object) -> None:
        cells = [f"{numeric[key]:.4g}" if key in numeric else "" for key, _ in TABLE_COLUMNS]
        note = f" failed: {str(failed)[:80]}" if failed else ""
        self._metric_rows.append(f"| {k} | " + " | ".join(cells) + f" |{note}")

    def _log_table(self) -> None:
        """The metrics of every trial so far as a static markdown table, newest first: the
        per-trial figures in view whichever timeline is selected (the /metrics series
        live on `trial` only)."""
        head = "| trial | " + " | ".join(h for _, h in TABLE_COLUMNS) + " |"
        rule = "|---:" * (len(TABLE_COLUMNS) + 1) + "|"
        rows = self._metric_rows[::-1][:TABLE_ROWS]
        text = "\n".join([head, rule, *rows])
        self._static("/summary/metrics", {TEXT: text_arrow(text), MEDIA_DESC: MARKDOWN_ARROW})

    def _add_surface_row(self, trial: TrialData) -> None:
        """The trial's row of the error surface: log10 ||e|| at the kept samples."""
        idx = self._surface_idx
        err = np.asarray(trial.error, float)
        if len(err) != len(self.reference.time):  # a trial on another grid: resample by index
            idx = np.unique(np.round(np.linspace(0, len(err) - 1, len(idx))).astype(int))
        row = _log10(np.linalg.norm(err[idx], axis=1)).astype(np.float32)
        self._surface.append(row)
        buf, n = self._surface_buf, len(self._surface)
        if len(row) == buf.shape[1] and n <= len(buf) and self._surface_full:
            buf[n - 1] = row  # rows so far are buf[:n]: no re-stacking of earlier trials
        else:  # a row of another width, or more trials than announced
            self._surface_full = False

    def _log_surface(self) -> None:
        """log10 ||e|| of every trial so far, (trial, time) with trial 1 in row 0."""
        n = len(self._surface)
        if self._surface_full:
            values = self._surface_buf[:n]
        else:
            width = min(len(s) for s in self._surface)
            values = np.stack([s[:width] for s in self._surface])  # (trial, time)
        finite = values[np.isfinite(values)]
        # colour range: the 5th percentile up, so the exact zeros at t = 0 (every trial
        # starts on the reference; log10 -> LOG10_FLOOR) do not wash the map out
        lo = float(percentile_linear(finite, 5)) if finite.size else 0.0
        hi = float(finite.max()) if finite.size else 1.0
        for entity, components in self._surface_layout.entities(
            values, lo, max(hi, lo + 1e-6)
        ).items():
            self._static(entity, components)
        self._surface_logged = n

    def _animate(self, k: int, trial: TrialData) -> None:
        """The car of trial k driven along its states on `time` (rear-axle pose)."""
        if k in self._animated:
            return
        self._animated.add(k)
        car = self._car
        root = f"/world/car/{trial_path(k)}"
        ok = np.all(np.isfinite(trial.state), axis=1)
        if not ok.any():
            return
        t = np.asarray(trial.time, float)[ok]
        x, y, th = np.asarray(trial.state, float)[ok].T
        self._static(
            f"/world/paths/{trial_path(k)}",
            strip_arrow(np.column_stack([x, y, np.full_like(x, 0.003)]), self._color(k), 0.004),
        )
        times = self._times(t)
        z = np.zeros_like(th)
        self._send(
            root,
            times,
            transform_arrow(
                np.column_stack([x, y, np.full_like(x, car.height)]),
                np.column_stack([z, z, np.sin(0.5 * th), np.cos(0.5 * th)]),
            ),
        )
        # the body in the trial's colour (keeping the model's alpha), on the car entity
        if car.body:
            if self._body_shapes is None:  # built once, recoloured per trial
                self._body_shapes = {
                    b.component_descriptor(): b.as_arrow_array()
                    for b in shape_batches(car.body, (0, 0, 0, 255))
                }
            alpha = car.body[0].rgba[3]
            self._static(root, tinted(self._body_shapes, (*self._color(k), alpha)))
        sub = trial if ok.all() else _subset(trial, ok)
        for wheel, motion in zip(car.wheels, wheels_motion(car.wheels, sub), strict=True):
            self._send(f"{root}/wheel_{wheel.name}", times, transform_arrow(*motion))
        if self._wheel_shapes is None:  # the same for every animated trial: built once
            self._wheel_shapes = [
                (
                    f"wheel_{wheel.name}",
                    {
                        b.component_descriptor(): b.as_arrow_array()
                        for b in shape_batches(wheel.shapes)
                    },
                )
                for wheel in car.wheels
            ]
        for sub_path, components in self._wheel_shapes:
            self._static(f"{root}/{sub_path}", components)

    def _flush(self) -> None:
        try:
            self.rec.flush()
        except RuntimeError as exc:  # the live viewer went away; the file sink still works
            if not self._warned:
                warnings.warn(
                    f"recording: live stream to {self.connect} failed: {exc}", stacklevel=3
                )
                self._warned = True

    def close(self, wait: bool = True) -> None:
        """Animate the last trial and complete the error surface if they were not (a run
        that stopped early), flush and disconnect: the file is complete when this returns
        (`wait` is the writer process's: sim/recording/writer.py). Safe to call twice."""
        del wait
        if self._closed:
            return
        if self._last is not None:
            self._animate(*self._last)
        if self._surface_logged < len(self._surface) or self._metric_pending:
            self._log_summaries()  # a run that stopped early
        self._flush()
        self.rec.disconnect()
        self._closed = True

    def wait(self) -> None:
        """Nothing to wait for: close() completed the file (the writer process's wait()
        is not so)."""

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _subset(trial: TrialData, rows: np.ndarray) -> TrialData:
    """The trial restricted to some samples (rows (S,) bool), extras included."""
    extras = {k: np.asarray(v)[rows] for k, v in trial.extras.items() if np.ndim(v) >= 1}
    return TrialData(
        trial.time[rows],
        trial.state[rows],
        trial.input[rows],
        trial.error[rows],
        extras,
        trial.failed,
    )
