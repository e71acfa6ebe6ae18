"""The rerun recording: entities, timelines, values read back equal to what was logged,
the blueprint, `rerun rrd verify`, reproducibility, and survival of a SIGKILL.

Everything is read back with rerun.chunk.RrdReader (docs/theory.md §10, rerun 0.41).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import uuid
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from conftest import paper_ellipse_experiment
from rerun.chunk import RrdReader

from ilc.paper import paper_quadrant_gains
from ilc.trial import TrialData
from sim.colors import trial_rgb8
from sim.recording import (
    CHANNEL_VIEWS,
    LOG10_FLOOR,
    METRIC_ORDER,
    SUMMARY_EVERY,
    Recorder,
    box_car,
    mjcf_car,
    trial_path,
    wheel_motion,
)
from sim.recording.arrow import (
    depth_image_arrow,
    depth_image_constant,
    first_row_column,
    labelled_points_arrow,
    points_constant,
    strip_arrow,
    tensor_arrow,
    text_arrow,
    tinted,
)
from sim.recording.recorder import percentile_linear
from sim.robots.channels import WHEELS
from sim.robots.jetracer.plant import DEFAULT_MODEL_PATH
from sim.robots.plant import World
from sim.scenario.references import ellipse

REPO = Path(__file__).resolve().parent.parent
DT = 0.05  # s, control period of the small experiment (126 samples per trial)
N_TRIALS = 3
RERUN = Path(sys.executable).with_name("rerun")
ERROR = ("e_x", "e_y", "e_theta")  # the error's channels (sim/robots/channels.py)
VIRIDIS = rr.components.ColormapBatch("Viridis").as_arrow_array().to_pylist()


def _experiment():
    return paper_ellipse_experiment(N_TRIALS, DT)


PROPERTIES = {
    "scenario": {"name": "ellipse", "plant": {"kind": "kinematic", "control_period": DT}},
    "gains": {"K1": paper_quadrant_gains()[0], "source": "paper"},
    "versions": {"numpy": np.__version__},
}


KINEMATIC = World("kinematic", 0.15, 0.16)
MJCF = World("mujoco", 0.15, 0.16, DEFAULT_MODEL_PATH)


def _record(path: Path, samples, result, world: World = KINEMATIC, **kw) -> Path:
    kw.setdefault("world_every", 2)
    rec = Recorder(path, "test-run", PROPERTIES, samples, N_TRIALS, world, **kw)
    for k, (trial, m) in enumerate(zip(result.trials, result.metrics, strict=True), start=1):
        rec.log_trial(k, trial, m)
    rec.close()
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    samples, result = _experiment()
    path = _record(tmp_path_factory.mktemp("rec") / "rec.rrd", samples, result)
    return path, samples, result


# ---------------------------------------------------------------------------------------
# reading helpers


def _chunks(path: Path, entity: str, static: bool | None = None):
    stream = RrdReader(path).stream()
    if static is None:
        return stream.filter(content=entity).to_chunks()
    return stream.filter(content=entity, is_static=static).to_chunks()


def _column(path: Path, entity: str, component: str, static: bool = False) -> list:
    """All rows of one component of one entity, in logging order (RowIds are monotonic)."""
    rows = []
    for c in _chunks(path, entity, static):
        rb = c.to_record_batch()
        if component in rb.schema.names:
            ids = rb.column("rerun.controls.RowId").to_pylist()
            rows += list(zip(ids, rb.column(component).to_pylist(), strict=True))
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def _times(path: Path, entity: str, timeline: str) -> np.ndarray:
    out = []
    for c in _chunks(path, entity, False):
        rb = c.to_record_batch()
        out.append(rb.column(timeline).to_numpy())
    return np.concatenate(out)


def _scalars(path: Path, entity: str) -> np.ndarray:
    return np.array(_column(path, entity, "Scalars:scalars"), float)


def _static(path: Path, entity: str, component: str):
    """The last value of a static component (what the viewer shows)."""
    values = _column(path, entity, component, static=True)
    assert values, f"{entity} has no static {component}"
    return values[-1]


def _first_row(path: Path, entity: str, component: str):
    """A style logged with a trial's first sample (the viewer keeps it for the whole line):
    row 0's value; the other rows must hold none."""
    rows = _column(path, entity, component)
    assert rows and rows[0] is not None, f"{entity} has no {component} on its first row"
    assert all(r is None for r in rows[1:]), f"{entity}: {component} beyond the first row"
    return rows[0]


def _signal_entity(k: int) -> str:
    return f"/signals/{trial_path(k)}"


def _signals(path: Path, k: int, names) -> np.ndarray:
    """The channels `names` (S, len(names)) of trial k's signal entity, by channel name."""
    entity = _signal_entity(k)
    logged = _first_row(path, entity, "SeriesLines:names")
    return _scalars(path, entity)[:, [logged.index(n) for n in names]]


def _packed(rgb: tuple[int, int, int]) -> int:
    r, g, b = rgb
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def _entities(path: Path) -> set[str]:
    return {c.entity_path for c in RrdReader(path).stream().to_chunks()}


# ---------------------------------------------------------------------------------------
# content


def test_entities_present(run):
    path, _, _ = run
    ents = _entities(path)
    required = {"/reference/path", "/world/floor", "/world/reference"}
    required |= {"/convergence/log10_rms_error", "/error_surface/log10_norm"}
    required |= {"/metrics/per_trial", "/summary/metrics"}
    for k in range(1, N_TRIALS + 1):
        leaf = trial_path(k)
        required |= {f"/trials/path/{leaf}", f"/world/paths/{leaf}", f"/world/car/{leaf}"}
        required |= {_signal_entity(k), *(f"/world/car/{leaf}/wheel_{w}" for w in WHEELS)}
    assert required <= ents, sorted(required - ents)
    # one signal entity per trial; the kinematic plant reports no slip or contact forces
    # and nothing unregistered: no tyre channel, no /signals/other
    assert {e for e in ents if e.startswith("/signals/")} == {
        _signal_entity(k) for k in range(1, N_TRIALS + 1)
    }
    names = _first_row(path, _signal_entity(1), "SeriesLines:names")
    assert not [n for n in names if "slip" in n or "normal_force" in n]


def test_signals_one_row_per_sample_on_time(run):
    path, _, result = run
    for k, trial in enumerate(result.trials, start=1):
        entity = _signal_entity(k)
        chunks = _chunks(path, entity, False)
        assert {tuple(c.timeline_names) for c in chunks} == {("time",)}
        t_ns = _times(path, entity, "time").astype("timedelta64[ns]").astype(np.int64)
        # durations are stored in whole ns: the trial grid to within 1 ns
        np.testing.assert_allclose(t_ns * 1e-9, trial.time, atol=1e-9, rtol=0)
        assert len(t_ns) == len(trial.time)


def test_signal_values_equal_trial_arrays(run):
    path, _, result = run
    for k, trial in enumerate(result.trials, start=1):
        entity = _signal_entity(k)
        # the groups side by side, in the registry's order (sim/robots/channels.py): error, input
        # (learned, applied, steering, saturation), sector
        names = _first_row(path, entity, "SeriesLines:names")
        assert names == [
            "e_x",
            "e_y",
            "e_theta",
            "v",
            "omega",
            "v_applied",
            "omega_applied",
            "delta",
            "saturated",
            "sector",
        ]
        ex = trial.extras
        expected = np.column_stack(
            [trial.error, trial.input, ex["applied_input"], ex["delta"], ex["saturated"]]
        )
        # float64 all the way: exact equality
        expected = np.column_stack([expected, ex["sector"]])
        np.testing.assert_array_equal(_scalars(path, entity), expected)


def test_trial_colours_consistent(run):
    path, _, _ = run
    seen = set()
    for k in range(1, N_TRIALS + 1):
        leaf = trial_path(k)
        want = _packed(trial_rgb8(k, N_TRIALS))
        colors = _first_row(path, _signal_entity(k), "SeriesLines:colors")
        # every channel in the trial's colour (applied inputs fainter: alpha only)
        assert {c | 0xFF for c in colors} == {want}
        assert _static(path, f"/trials/path/{leaf}", "LineStrips2D:colors") == [want]
        seen.add(want)
    assert len(seen) == N_TRIALS  # graded: every trial its own colour


def test_paths_equal_states(run):
    path, samples, result = run
    ref = np.array(_static(path, "/reference/path", "LineStrips2D:strips")[0])
    np.testing.assert_allclose(ref, samples.state[:, :2], rtol=1e-6, atol=1e-6)  # float32
    for k, trial in enumerate(result.trials, start=1):
        strip = np.array(_static(path, f"/trials/path/{trial_path(k)}", "LineStrips2D:strips")[0])
        np.testing.assert_allclose(strip, trial.state[:, :2], rtol=1e-6, atol=1e-6)


def test_metrics_on_trial_timeline(run):
    path, _, result = run
    entity = "/metrics/per_trial"
    assert {tuple(c.timeline_names) for c in _chunks(path, entity, False)} == {("trial",)}
    np.testing.assert_array_equal(_times(path, entity, "trial"), np.arange(1, N_TRIALS + 1))
    # the named metrics first, then the others (saturated_fraction, ...) sorted: one channel
    # each, one row per trial
    others = sorted(
        k
        for k, v in result.metrics[0].items()
        if k not in METRIC_ORDER + ("trial",) and isinstance(v, float)
    )
    assert "saturated_fraction" in others
    names = [*METRIC_ORDER, *others]
    assert _static(path, entity, "SeriesLines:names") == names
    np.testing.assert_array_equal(
        _scalars(path, entity), [[m[k] for k in names] for m in result.metrics]
    )


def test_convergence_chart_and_error_surface(run):
    path, samples, result = run
    rms = np.array([m["rms_error"] for m in result.metrics])
    # re-logged after trial 1 and the last (SUMMARY_EVERY = 10 > N_TRIALS = 3), the last
    # version complete
    charts = _column(path, "/convergence/log10_rms_error", "BarChart:values", static=True)
    assert SUMMARY_EVERY > N_TRIALS
    assert [c[0]["shape"] for c in charts] == [[1], [N_TRIALS]]
    np.testing.assert_array_equal(charts[-1][0]["buffer"], np.log10(rms))
    abscissa = _static(path, "/convergence/log10_rms_error", "BarChart:abscissa")[0]
    np.testing.assert_array_equal(abscissa["buffer"], np.arange(1, N_TRIALS + 1))
    buf = _static(path, "/error_surface/log10_norm", "DepthImage:buffer")[0]
    fmt = _static(path, "/error_surface/log10_norm", "DepthImage:format")[0]
    assert (fmt["height"], fmt["width"]) == (N_TRIALS, len(samples.time))  # (trial, time)
    got = np.frombuffer(bytes(buf), np.float32).reshape(fmt["height"], fmt["width"])
    norm = np.linalg.norm(np.stack([t.error for t in result.trials]), axis=2)
    # every trial starts on the reference: ||e(0)|| = 0 is drawn at the floor 1e-12
    expected = np.log10(np.maximum(norm, LOG10_FLOOR)).astype(np.float32)
    np.testing.assert_array_equal(got, expected)  # stored as float32
    # the colour scale: a bar with the surface's colour map, from 1 at its top to 0 at its
    # bottom over its own range [0, 1]; a tick label v sits at the bar's height where its
    # normalised value is (v - lo) / (hi - lo), so the bar's colour there is the surface's
    # colour for v (a colour map depends only on where a value lies in its range)
    lo, hi = _static(path, "/error_surface/log10_norm", "DepthImage:depth_range")[0]
    assert _static(path, "/error_surface/colorbar", "DepthImage:depth_range")[0] == [0.0, 1.0]
    for ent in ("/error_surface/log10_norm", "/error_surface/colorbar"):
        assert _static(path, ent, "DepthImage:colormap") == VIRIDIS
    bar = _static(path, "/error_surface/colorbar", "DepthImage:buffer")[0]
    bar = np.frombuffer(bytes(bar), np.float32)
    np.testing.assert_allclose(bar, np.linspace(1.0, 0.0, len(bar)), atol=1e-7)  # float32
    (bar_scale,) = _static(path, "/error_surface/colorbar", "Transform3D:scale")
    height = bar_scale[1] * len(bar)  # the bar's rows are BAR_ROWS of this height
    labels = _static(path, "/error_surface/colorbar_axis", "Points2D:labels")
    at = [p[1] for p in _static(path, "/error_surface/colorbar_axis", "Points2D:positions")]
    v = np.array([float(x) for x in labels])  # round tick values, printed exactly by :g
    assert len(v) >= 2 and lo <= v.min() and v.max() <= hi
    # float32 positions: to 1e-6 of the bar's height
    np.testing.assert_allclose(at, (hi - v) / (hi - lo) * height, rtol=0, atol=1e-6 * height)
    # time in seconds: the image's columns span [0, T] of the trial, and each time tick
    # label "X s" sits at x = X
    (scale,) = _static(path, "/error_surface/log10_norm", "Transform3D:scale")
    assert scale[0] * fmt["width"] == pytest.approx(samples.time[-1], rel=1e-6)
    ticks = _static(path, "/error_surface/time_axis", "Points2D:positions")
    labels = _static(path, "/error_surface/time_axis", "Points2D:labels")
    assert labels[0] == "0 s" and len(labels) >= 3
    np.testing.assert_allclose([p[0] for p in ticks], [float(x[:-2]) for x in labels], atol=1e-6)
    # trials down: each label "trial k" at the centre of row k (row height = the image's y
    # scale), trial 1 always, none beyond the trials logged
    rows = _static(path, "/error_surface/trial_axis", "Points2D:positions")
    labels = _static(path, "/error_surface/trial_axis", "Points2D:labels")
    ks = [int(x.removeprefix("trial ")) for x in labels]
    assert ks[0] == 1 and max(ks) <= N_TRIALS
    np.testing.assert_allclose([p[1] for p in rows], (np.array(ks) - 0.5) * scale[1], rtol=1e-6)


def test_metrics_table_static_on_every_timeline(run):
    path, _, result = run
    # a static text document, so the viewer shows it on the default `time` timeline
    assert not _chunks(path, "/summary/metrics", False)
    text = _static(path, "/summary/metrics", "TextDocument:text")[0]
    assert _static(path, "/summary/metrics", "TextDocument:media_type") == ["text/markdown"]
    lines = text.splitlines()
    assert lines[0].startswith("| trial | rms")
    rows = [line.split("|")[1:-1] for line in lines[2:]]
    assert [int(r[0]) for r in rows] == list(range(N_TRIALS, 0, -1))  # newest first
    for r in rows:
        m = result.metrics[int(r[0]) - 1]
        # 4 significant digits: relative rounding error at most 5e-4
        assert float(r[1]) == pytest.approx(m["rms_error"], rel=5e-4)
        assert float(r[3]) == pytest.approx(m["rms_position_error"], rel=5e-4)


def test_learned_and_applied_inputs_drawn_apart(run):
    path, _, _ = run
    entity = _signal_entity(1)
    names = _first_row(path, entity, "SeriesLines:names")
    colors = dict(zip(names, _first_row(path, entity, "SeriesLines:colors"), strict=True))
    # the widths, the same for every trial, are the input views' defaults
    views = {v["name"]: v for v in _views(path)}
    for title, learned, applied in (
        ("v (m/s): learned (line), applied (wide band)", "v", "v_applied"),
        ("omega (rad/s): learned (line), applied (band)", "omega", "omega_applied"),
    ):
        widths = dict(zip(names, views[title]["defaults"]["SeriesLines:widths"], strict=True))
        # the applied input: a wider, fainter band in the same trial colour
        assert widths[applied] > 2 * widths[learned]
        assert colors[applied] >> 8 == colors[learned] >> 8  # same RGB
        assert colors[applied] & 0xFF < colors[learned] & 0xFF == 0xFF  # lower alpha


@pytest.mark.parametrize(
    ("values", "names"),
    [(np.arange(12, dtype=np.float32).reshape(3, 4), ("trial", "time")), (np.arange(5.0), None)],
)
def test_fast_tensor_path_equals_sdk(values, names):
    # the recorder's hand-built TensorData must be what the SDK itself would send
    sdk = rr.Tensor(values, dim_names=names)
    (batch,) = [b for b in sdk.as_component_batches() if "data" in str(b.component_descriptor())]
    assert tensor_arrow(values, names).equals(batch.as_arrow_array())


def test_fast_text_path_equals_sdk():
    sdk = rr.TextDocument("| a |\n|---|\n| 1 |", media_type="text/markdown")
    (batch,) = [b for b in sdk.as_component_batches() if "text" in str(b.component_descriptor())]
    assert text_arrow("| a |\n|---|\n| 1 |").equals(batch.as_arrow_array())


@pytest.mark.parametrize("dim", [2, 3])
def test_fast_strip_path_equals_sdk(dim):
    pts = np.arange(5.0 * dim).reshape(5, dim) / 7.0
    arch = rr.LineStrips2D if dim == 2 else rr.LineStrips3D
    sdk = {
        b.component_descriptor(): b.as_arrow_array()
        for b in arch([pts], colors=[(10, 20, 30)], radii=[0.5]).as_component_batches()
    }
    fast = strip_arrow(pts, (10, 20, 30), 0.5)
    assert set(fast) <= set(sdk)
    for desc, arr in fast.items():
        assert arr.equals(sdk[desc]), desc


def _sdk(archetype) -> dict:
    return {b.component_descriptor(): b.as_arrow_array() for b in archetype.as_component_batches()}


def test_fast_depth_image_path_equals_sdk():
    # the error surface and its colour bar: the recorder's arrays are the SDK's DepthImage
    values = (np.arange(12, dtype=np.float32).reshape(3, 4) - 5.0) / 3.0
    want = _sdk(rr.DepthImage(values, meter=1.0, colormap="Viridis", depth_range=[-3.0, 0.5]))
    constant = depth_image_constant(meter=1.0, colormap="Viridis")
    got = depth_image_arrow(values, (-3.0, 0.5), constant)
    assert got.keys() == want.keys()
    for desc in want:
        assert got[desc].equals(want[desc]), desc


def test_fast_labelled_points_path_equals_sdk():
    # the surface's tick labels: the recorder's arrays are the SDK's Points2D
    pos = np.array([[0.1, 2.0], [3.0, 4.5], [-1.0, 0.25]])
    labels = ["trial 1", "trial 5", "-2.5"]
    style = {"radii": [0.02], "colors": [(220, 220, 220, 255)], "show_labels": True}
    want = _sdk(rr.Points2D(pos, labels=labels, **style))
    got = labelled_points_arrow(pos, labels, points_constant(**style))
    assert got.keys() == want.keys()
    for desc in want:
        assert got[desc].equals(want[desc]), desc


def test_percentile_equals_numpy():
    # the error surface's colour range starts at the 5th percentile: the recorder's
    # partition-based one must give np.percentile's value bit for bit (float32 as the
    # surface, float64; random sizes and quantiles, the ends included)
    rng = np.random.default_rng(7)
    for i in range(400):
        x = rng.normal(size=int(rng.integers(1, 3000))) * 10 ** rng.uniform(-3, 3)
        x = x.astype(np.float32 if i % 2 else np.float64)
        q = (5.0, 0.0, 100.0, float(rng.uniform(0, 100)))[i % 4]
        assert percentile_linear(x, q) == float(np.percentile(x, q)), (x.size, x.dtype, q)


def test_first_row_style_column_equals_sdk():
    # a style on the first row of a data chunk: row 0 what rr.SeriesLines.columns sends for
    # a batch partitioned as one row, of the same Arrow type; the other rows null
    colors, names = [0xFF0000FF, 0x00FF00FF], ["a", "b"]
    sdk = {
        c.component_descriptor(): c.as_arrow_array()
        for c in rr.SeriesLines.columns(colors=colors, names=names).partition([2])
    }
    ours = {
        rr.SeriesLines.descriptor_colors(): first_row_column(pa.array(colors, pa.uint32()), 4),
        rr.SeriesLines.descriptor_names(): first_row_column(pa.array(names), 4),
    }
    for desc, column in ours.items():
        column.validate(full=True)
        assert column.type == sdk[desc].type
        assert column.to_pylist() == [*sdk[desc].to_pylist(), None, None, None]


def test_tinted_shapes_equal_sdk_colours():
    box = rr.Boxes3D(half_sizes=[[1, 2, 3], [4, 5, 6]], colors=[(0, 0, 0, 255)] * 2)
    parts = {b.component_descriptor(): b.as_arrow_array() for b in box.as_component_batches()}
    want = rr.Boxes3D(half_sizes=[[1, 2, 3], [4, 5, 6]], colors=[(9, 8, 7, 153)] * 2)
    want = {b.component_descriptor(): b.as_arrow_array() for b in want.as_component_batches()}
    got = tinted(parts, (9, 8, 7, 153))
    assert got.keys() == want.keys()
    for desc in want:
        assert got[desc].equals(want[desc]), desc


def test_car_animation_follows_state(run):
    path, _, result = run
    height = box_car(0.15, 0.16).height
    for k, trial in enumerate(result.trials, start=1):
        entity = f"/world/car/{trial_path(k)}"
        # one transform per row: (S, 1, 3) and (S, 1, 4)
        tr = np.array(_column(path, entity, "Transform3D:translation"))[:, 0]
        q = np.array(_column(path, entity, "Transform3D:quaternion"))[:, 0]
        assert len(tr) == len(trial.time)
        np.testing.assert_allclose(tr[:, :2], trial.state[:, :2], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(tr[:, 2], height, rtol=1e-6)
        yaw = 2.0 * np.arctan2(q[:, 2], q[:, 3])  # rotation about z only
        np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - trial.state[:, 2]))), 0, atol=1e-6)
        wheel = np.array(_column(path, f"{entity}/wheel_fl", "Transform3D:quaternion"))
        assert len(wheel) == len(trial.time)


def test_properties(run):
    path, _, _ = run
    props = {}
    for c in _chunks(path, "/__properties/**"):
        rb = c.to_record_batch()
        props[c.entity_path] = {n: rb.column(n).to_pylist()[0] for n in rb.schema.names[1:]}
    assert props["/__properties/scenario"]["plant.control_period"] == [DT]
    gains = props["/__properties/gains"]
    assert gains["K1.shape"] == [4.0, 2.0, 3.0]
    np.testing.assert_array_equal(gains["K1"], paper_quadrant_gains()[0].ravel())
    assert props["/__properties/run"]["n_trials"] == [N_TRIALS]
    assert props["/__properties"]["RecordingInfo:name"] == ["test-run"]


def _views(path: Path) -> list[dict]:
    """The views of the layout the file opens with (the viewport of its newest blueprint:
    a re-sent blueprint is a store of its own, and row ids grow with time), walked down its
    containers: class, origin, name, the contents query and the view defaults (component
    -> value)."""
    reader = RrdReader(path)
    newest, latest = None, {}  # (viewport row id, the store's entity -> component -> value)
    for store in reader.blueprints():
        comps_of: dict[str, dict] = {}  # entity -> component -> (row id, value)
        for c in reader.stream(store=store).to_chunks():
            rb = c.to_record_batch()
            ids = rb.column("rerun.controls.RowId").to_pylist()
            comps = comps_of.setdefault(str(c.entity_path).strip("/"), {})
            for n in rb.schema.names:
                if ":" in n:
                    for rid, v in zip(ids, rb.column(n).to_pylist(), strict=True):
                        if v is not None and (n not in comps or rid > comps[n][0]):
                            comps[n] = (rid, v)
        stamp = comps_of["viewport"]["ViewportBlueprint:root_container"][0]
        if newest is None or stamp > newest:
            newest, latest = stamp, comps_of

    def value(entity: str, component: str):
        got = latest.get(entity, {}).get(component)
        return None if got is None else got[1]

    root = uuid.UUID(bytes=bytes(value("viewport", "ViewportBlueprint:root_container")[0]))
    views, todo = [], [f"container/{root}"]
    while todo:
        item = todo.pop(0)
        if item.startswith("container/"):
            todo += value(item, "ContainerBlueprint:contents")
            continue
        defaults = {n: v for n, (_, v) in latest.get(f"{item}/defaults", {}).items()}
        views.append(
            {
                "class": value(item, "ViewBlueprint:class_identifier")[0],
                "origin": value(item, "ViewBlueprint:space_origin")[0],
                "name": value(item, "ViewBlueprint:display_name")[0],
                "query": value(f"{item}/ViewContents", "ViewContents:query"),
                "defaults": defaults,
            }
        )
    return views


def test_recording_id_and_blueprint(run):
    path, _, _ = run
    reader = RrdReader(path)
    (store,) = reader.recordings()
    assert store.recording_id == "test-run"
    views = _views(path)
    kinds = {(v["class"], v["origin"]) for v in views}
    for view in [
        ("3D", "/world"),
        ("2D", "/"),
        ("TimeSeries", "/signals"),
        ("BarChart", "/convergence/log10_rms_error"),
        ("2D", "/error_surface"),
        ("TextDocument", "/summary/metrics"),
    ]:
        assert view in kinds, (view, sorted(kinds))
    # each signal view shows exactly the channels its title names (CHANNEL_VIEWS) that the
    # run logged, picked out of the trials' one signal entity; the sector as steps
    names = _first_row(path, _signal_entity(1), "SeriesLines:names")
    wanted = {title: shown for group in CHANNEL_VIEWS.values() for title, _, shown in group}
    wanted["Active sector (Figs. 5, 9)"] = ("sector",)
    signal_views = [v for v in views if v["origin"] == "/signals"]
    assert {v["name"] for v in signal_views} == {
        t for t, shown in wanted.items() if set(shown) & set(names)
    }
    for v in signal_views:
        visible = v["defaults"]["SeriesLines:visible_series"]
        assert [n for n, on in zip(names, visible, strict=True) if on] == [
            n for n in names if n in wanted[v["name"]]
        ], v["name"]
        assert v["query"] == ["+ /signals/**", "- /signals/other/**"]
    (sector,) = [v for v in signal_views if v["name"].startswith("Active sector")]
    step = rr.components.InterpolationModeBatch("StepAfter").as_arrow_array().to_pylist()
    assert sector["defaults"]["SeriesLines:interpolation_mode"] == step


@pytest.fixture(scope="module")
def rerun_cli(tmp_path_factory):
    """The rerun CLI with a scratch HOME and analytics off (docs/theory.md §10)."""
    if not RERUN.exists():
        pytest.skip("rerun CLI not installed next to the interpreter")
    env = {**os.environ, "HOME": str(tmp_path_factory.mktemp("home"))}
    subprocess.run([RERUN, "analytics", "disable"], env=env, check=True, capture_output=True)
    return env


def test_rrd_verify(run, rerun_cli):
    path, _, _ = run
    out = subprocess.run(
        [RERUN, "rrd", "verify", path], env=rerun_cli, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stdout + out.stderr


# ---------------------------------------------------------------------------------------
# reproducibility


def _canonical(path: Path) -> dict:
    """Per (entity, static): the rows in logging order, every column but the RowId.

    Chunk boundaries depend on the batcher's timing and chunk/row ids are time-based
    TUIDs, so files of identical runs differ in bytes; this is what they must agree on.
    """
    rows: dict[tuple[str, bool], list] = {}
    for c in RrdReader(path).stream().to_chunks():
        rb = c.to_record_batch()
        ids = rb.column("rerun.controls.RowId").to_pylist()
        names = [n for n in rb.schema.names if n != "rerun.controls.RowId"]
        cols = {n: rb.column(n).to_pylist() for n in names}
        key = (c.entity_path, c.is_static)
        for i, rid in enumerate(ids):
            rows.setdefault(key, []).append((rid, {n: cols[n][i] for n in names}))
    return {k: [r for _, r in sorted(v, key=lambda r: r[0])] for k, v in rows.items()}


def test_same_inputs_same_data(run, tmp_path):
    path, samples, result = run
    again = _record(tmp_path / "again.rrd", samples, result)
    a, b = _canonical(path), _canonical(again)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == b[key], key


# ---------------------------------------------------------------------------------------
# a killed run keeps its finished trials

KILL_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    sys.path.insert(0, {tests!r})
    from pathlib import Path
    import test_recording as t
    from sim.recording import Recorder

    samples, result = t._experiment()
    rec = Recorder(Path({path!r}), "killed", {{}}, samples, 5, t.KINEMATIC)
    for k, (trial, m) in enumerate(zip(result.trials, result.metrics), start=1):
        rec.log_trial(k, trial, m)
    # pretend to go on with trial 4 (no close(), no footer) and die in the middle of it
    busy = sum(i * i for i in range(10000))
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


def test_sigkill_after_log_trial_keeps_finished_trials(tmp_path):
    path = tmp_path / "killed.rrd"
    script = KILL_SCRIPT.format(tests=str(Path(__file__).parent), path=str(path))
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    samples, result = _experiment()
    with pytest.warns(Warning, match="footer"):  # a hard kill leaves no footer
        ents = _entities(path)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*footer")
        for k, trial in enumerate(result.trials, start=1):
            assert _signal_entity(k) in ents
            np.testing.assert_array_equal(_signals(path, k, ERROR), trial.error)
    assert f"/world/car/{trial_path(1)}" in ents  # trial 1 is always animated
    assert _signal_entity(N_TRIALS + 1) not in ents


# ---------------------------------------------------------------------------------------
# extras: whatever subset a plant reports


def _synthetic_trial(n: int = 50, extras: dict | None = None) -> TrialData:
    t = np.arange(n) * 0.06
    state = np.column_stack([np.cos(t), np.sin(t), t + np.pi / 2])
    return TrialData(t, state, np.ones((n, 2)), 0.01 * state, extras or {})


def _synthetic_reference(trial: TrialData):
    ref = ellipse()
    return ref.sample(np.linspace(0, ref.duration, len(trial.time)))


def test_mujoco_extras_logged(tmp_path):
    n = 50
    rng = np.random.default_rng(1)
    extras = {
        "applied_input": np.ones((n, 2)),
        "delta": rng.normal(size=n),
        "delta_cmd_left": rng.normal(size=n),
        "delta_cmd_right": rng.normal(size=n),
        "delta_left": rng.normal(size=n),
        "delta_right": rng.normal(size=n),
        "wheel_speed": rng.normal(size=(n, 4)),
        "sideslip": rng.normal(size=n),
        "slip_angle": rng.normal(size=(n, 4)),
        "slip_ratio": rng.normal(size=(n, 4)),
        "normal_force": rng.normal(size=(n, 4)),
        "sector": np.zeros(n),
        "sideslip_kinematic": rng.normal(size=n),
        "new_scalar": rng.normal(size=n),  # channels the recorder has never heard of
        "new_per_wheel": rng.normal(size=(n, 4)),
    }
    trial = _synthetic_trial(n, extras)
    path = tmp_path / "mj.rrd"
    rec = Recorder(path, "mj", {}, _synthetic_reference(trial), 1, MJCF)
    rec.log_trial(1, trial, {"trial": 1, "rms_error": 0.1})
    rec.close()
    leaf = trial_path(1)
    tyres = ("slip_angle", "slip_ratio", "normal_force")
    slip = ["sideslip", "sideslip_kinematic"] + [f"{c}_{w}" for c in tyres for w in WHEELS]
    names = _first_row(path, _signal_entity(1), "SeriesLines:names")
    assert names[-len(slip) :] == slip  # the slip group last (registry order)
    np.testing.assert_array_equal(
        _signals(path, 1, slip),
        np.column_stack(
            [extras["sideslip"], extras["sideslip_kinematic"], *(extras[c] for c in tyres)]
        ),
    )
    # what no group registers: its own entity, its own names (the "other" view's legend)
    other = f"/signals/other/{leaf}"
    assert _first_row(path, other, "SeriesLines:names") == [
        *(f"new_per_wheel_{w}" for w in WHEELS),
        "new_scalar",
    ]
    np.testing.assert_array_equal(
        _scalars(path, other), np.column_stack([extras["new_per_wheel"], extras["new_scalar"]])
    )
    assert not {"new_scalar", "new_per_wheel_fl"} & set(names)
    assert len(names) == 3 + 13 + 1 + len(slip)  # error, 13 input channels, sector, slip
    wheels = [f"wheel_speed_{w}" for w in WHEELS]
    np.testing.assert_array_equal(_signals(path, 1, wheels), extras["wheel_speed"])
    # the MJCF car: steered front knuckles follow delta_left / delta_right
    q = np.array(_column(path, f"/world/car/{leaf}/wheel_fl", "Transform3D:quaternion"))
    assert len(q) == n
    # the shell box on the car entity, in the trial colour with the model's alpha (0.6)
    body = f"/world/car/{leaf}"
    np.testing.assert_allclose(
        _static(path, body, "Boxes3D:half_sizes"), [[0.12, 0.07, 0.03]], rtol=1e-6
    )
    r, g, b = trial_rgb8(1, 1)
    assert _static(path, body, "Boxes3D:colors") == [(r << 24) | (g << 16) | (b << 8) | 153]
    # each wheel: its visual cylinder and the spoke box
    wheel = f"/world/car/{leaf}/wheel_rl"
    np.testing.assert_allclose(_static(path, wheel, "Cylinders3D:radii"), [0.033], rtol=1e-6)
    assert len(_static(path, wheel, "Boxes3D:half_sizes")) == 1


def test_no_extras_logs_error_and_input_only(tmp_path):
    trial = _synthetic_trial()
    path = tmp_path / "bare.rrd"
    rec = Recorder(path, "bare", {}, _synthetic_reference(trial), 1, KINEMATIC)
    rec.log_trial(1, trial, {"trial": 1, "rms_error": 0.1, "failed": "text is not logged"})
    rec.close()
    assert {e for e in _entities(path) if e.startswith("/signals/")} == {_signal_entity(1)}
    names = _first_row(path, _signal_entity(1), "SeriesLines:names")
    assert names == [*ERROR, "v", "omega"]
    assert _static(path, "/metrics/per_trial", "SeriesLines:names") == ["rms_error"]


def test_failed_trial_path_skips_nan_rows(tmp_path):
    trial = _synthetic_trial()
    trial.state[30:] = np.nan
    path = tmp_path / "failed.rrd"
    rec = Recorder(path, "failed", {}, _synthetic_reference(trial), 5, KINEMATIC)
    rec.log_trial(1, trial, {"trial": 1, "rms_error": 0.1})
    rec.close()
    strip = _static(path, f"/trials/path/{trial_path(1)}", "LineStrips2D:strips")[0]
    assert len(strip) == 30
    assert len(_scalars(path, _signal_entity(1))) == len(trial.time)


# ---------------------------------------------------------------------------------------
# the car geometry and its motion

SMALL_CAR = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="car" pos="0 0 0.05">
      <freejoint/>
      <site name="rear_axle" pos="-0.1 0 0"/>
      <geom name="deck" type="box" size="0.15 0.06 0.01" pos="0 0 0.02" rgba="1 0 0 1"/>
      <geom name="mast" type="capsule" fromto="0 0 0.03 0 0 0.13" size="0.01"/>
      <geom name="hidden" type="box" size="0.1 0.1 0.1" rgba="0 0 0 0"/>
      {wheels}
    </body>
  </worldbody>
</mujoco>
"""
KNUCKLE = """
<body name="k_{n}" pos="0.1 {y} 0">
  <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
  <joint type="hinge" axis="0 0 1"/>
  <body name="w_{n}">
    <joint type="hinge" axis="0 1 0"/>
    <geom type="cylinder" size="0.05 0.02" zaxis="0 1 0"/>
    <geom type="sphere" size="0.05" rgba="0 0 0 0"/>
  </body>
</body>"""
REAR = """
<body name="w_{n}" pos="-0.1 {y} 0">
  <joint type="hinge" axis="0 1 0"/>
  <geom type="ellipsoid" size="0.05 0.02 0.05"/>
</body>"""


def test_mjcf_car_from_geoms(tmp_path):
    wheels = KNUCKLE.format(n="a", y=0.07) + KNUCKLE.format(n="b", y=-0.07)
    wheels += REAR.format(n="c", y=0.07) + REAR.format(n="d", y=-0.07)
    xml = tmp_path / "car.xml"
    xml.write_text(SMALL_CAR.format(wheels=wheels))
    car = mjcf_car(xml)
    assert car.height == pytest.approx(0.05)  # rear-axle site height at qpos0
    body = {s.name: s for s in car.body}
    assert set(body) == {"deck", "mast"}  # floor (plane) and alpha-0 geoms skipped
    np.testing.assert_allclose(body["deck"].center, [0.1, 0.0, 0.02], atol=1e-12)
    np.testing.assert_allclose(body["deck"].size, [0.15, 0.06, 0.01])
    assert body["mast"].kind == "capsule"
    np.testing.assert_allclose(body["mast"].center, [0.1, 0.0, 0.08], atol=1e-12)
    np.testing.assert_allclose(body["mast"].size, [0.01, 0.05])
    assert [w.name for w in car.wheels] == list(WHEELS)
    fl, _, rl, rr = car.wheels
    np.testing.assert_allclose(fl.pivot, [0.2, 0.07, 0.0], atol=1e-12)
    np.testing.assert_allclose(rr.pivot, [0.0, -0.07, 0.0], atol=1e-12)
    np.testing.assert_allclose(fl.steer_axis, [0, 0, 1])
    assert rl.steer_axis is None
    assert rl.shapes[0].kind == "ellipsoid"
    assert fl.radius == pytest.approx(0.05)


def test_jetracer_model_draws_four_wheels():
    car = mjcf_car(DEFAULT_MODEL_PATH)
    assert [w.name for w in car.wheels] == list(WHEELS)
    assert [w.steer_axis is not None for w in car.wheels] == [True, True, False, False]
    assert car.body  # the shell


def test_wheel_motion_steer_and_spin():
    car = box_car(0.15, 0.16)
    n = 101
    t = np.linspace(0.0, 1.0, n)
    trial = TrialData(
        t,
        np.zeros((n, 3)),
        np.zeros((n, 2)),
        np.zeros((n, 3)),
        {"delta_left": np.full(n, 0.3), "wheel_speed": np.full((n, 4), 2.0)},
    )
    fl = car.wheels[0]
    tr, q = wheel_motion(fl, trial)
    np.testing.assert_allclose(tr, np.tile(fl.pivot, (n, 1)), atol=1e-12)  # hub at the pivot
    # q = q_z(0.3) q_y(phi), phi = 2 rad/s * t (trapezoid rule, exact for a constant rate)
    phi = 2.0 * t
    cz, sz, cy, sy = np.cos(0.15), np.sin(0.15), np.cos(phi / 2), np.sin(phi / 2)
    expected = np.column_stack([-sz * sy, cz * sy, sz * cy, cz * cy])
    np.testing.assert_allclose(q, expected, atol=1e-12)
    # the box car's front right wheel has no delta_right: the Ackermann split of delta
    trial.extras["delta"] = np.full(n, 0.2)
    _, q_fr = wheel_motion(car.wheels[1], trial)
    from sim.robots.vehicle import ackermann_angles

    _, right = ackermann_angles(0.2, 0.15, 0.16)
    yaw = 2.0 * np.arctan2(q_fr[0, 2], q_fr[0, 3])
    assert yaw == pytest.approx(right, abs=1e-12)


# ---------------------------------------------------------------------------------------
# live streaming to a viewer (a headless gRPC server standing in for it)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_connect_streams_and_still_writes_file(run, rerun_cli, tmp_path):
    _, samples, result = run
    port = _free_port()
    served = tmp_path / "served.rrd"
    server = subprocess.Popen(
        [RERUN, "--serve-grpc", "--port", str(port), "--save", served],
        env=rerun_cli,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # its own process group: the CLI wrapper and the server
    )
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.2)
        path = _record(
            tmp_path / "file.rrd", samples, result, connect=f"rerun+http://127.0.0.1:{port}/proxy"
        )
        time.sleep(1.0)  # let the server write what it received
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=10)
    last = _signal_entity(N_TRIALS)
    assert last in _entities(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the server's file may lack a footer
        assert last in _entities(served)
        np.testing.assert_array_equal(_signals(served, N_TRIALS, ERROR), result.trials[-1].error)


# ---------------------------------------------------------------------------------------
# a real MuJoCo run draws the car of its model file


def test_mujoco_run_records_the_mjcf_car(tmp_path):
    import xml.etree.ElementTree as ET

    from sim.run.runner import execute, prepare
    from sim.scenario import config

    prep = prepare(config.load("ellipse", {"plant.kind": "mujoco", "ilc.trials": 1}))
    execute(prep, tmp_path / "run", figures=False)
    path = tmp_path / "run" / "recording.rrd"
    # expected from the model file itself (read as XML, independent of MuJoCo and of the
    # recorder): the shell box and the visual wheel cylinder of the model file
    root = ET.parse(DEFAULT_MODEL_PATH).getroot()
    shell = root.find(".//geom[@name='shell']")
    wheel = root.find(".//default[@class='wheel_visual']/geom")
    axle = root.find(".//site[@name='rear_axle']")
    half = [float(v) for v in shell.get("size").split()]
    alpha = round(float(shell.get("rgba").split()[3]) * 255)
    radius, half_width = (float(v) for v in wheel.get("size").split())
    car = f"/world/car/{trial_path(1)}"
    ents = _entities(path)
    assert {car, *(f"{car}/wheel_{w}" for w in WHEELS)} <= ents
    # the chassis: the shell, in the car frame (origin at the rear-axle site)
    np.testing.assert_allclose(_static(path, car, "Boxes3D:half_sizes"), [half], rtol=1e-6)
    center = np.array(shell.get("pos").split(), float) - np.array(axle.get("pos").split(), float)
    np.testing.assert_allclose(_static(path, car, "Boxes3D:centers"), [center], atol=1e-7)
    assert _static(path, car, "Boxes3D:colors")[0] & 0xFF == alpha
    for w in WHEELS:  # each wheel part: the model's visual cylinder (and the spoke box)
        ent = f"{car}/wheel_{w}"
        np.testing.assert_allclose(_static(path, ent, "Cylinders3D:radii"), [radius], rtol=1e-6)
        np.testing.assert_allclose(
            _static(path, ent, "Cylinders3D:lengths"), [2 * half_width], rtol=1e-6
        )
