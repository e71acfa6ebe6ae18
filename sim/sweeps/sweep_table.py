"""Rows, the results table and the markdown report of a sweep.

A row is one run's parameters and metrics, a flat JSON object written atomically to
rows/<run_id>.json as the run finishes. The table (results.parquet and results.csv) holds
every row there is, ordered by run index, so it is the same for the same sweep file whatever
order the runs finished in; only `wall_time` differs between identical sweeps.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from sim.run.compare import FLOOR_TRIALS
from sim.run.rundir import json_ready
from sim.scenario.config import BUILTINS
from sim.sweeps.sweep import RunSpec, Sweep

# Metric columns after the parameter columns: name, Arrow type, unit and meaning.
COLUMNS: tuple[tuple[str, pa.DataType, str], ...] = (
    ("status", pa.string(), "converged | stalled | diverged | failed (a task that raised too)"),
    ("reason", pa.string(), "why the status (sim/run/experiment.py), or the task's error"),
    ("feasible", pa.bool_(), "reference within every limit checked (sim/scenario/feasibility.py)"),
    ("trials", pa.int64(), "trials finished"),
    ("rms_error_first", pa.float64(), "rms_error of trial 1 (m and rad in one norm, eq. 3)"),
    ("rms_error_final", pa.float64(), "rms_error of the last trial"),
    ("floor", pa.float64(), f"mean rms_error of the last {FLOOR_TRIALS} trials; NaN if failed"),
    ("max_error_final", pa.float64(), "max error norm of the last trial"),
    ("rms_position_error_final", pa.float64(), "m, RMS position error of the last trial"),
    ("final_error_final", pa.float64(), "error norm at the last sample of the last trial"),
    ("trials_to_rms_1e-2", pa.int64(), "first trial with rms_error <= 1e-2 (empty: never)"),
    ("trials_to_pos_5cm", pa.int64(), "first trial with rms_position_error <= 0.05 m"),
    ("trials_to_pos_1cm", pa.int64(), "first trial with rms_position_error <= 0.01 m"),
    ("sideslip_peak", pa.float64(), "rad, max over trials of the peak |sideslip| (mujoco)"),
    ("saturated_fraction_final", pa.float64(), "share of the last trial's samples clipped"),
    ("wall_time", pa.float64(), "s, prepare + execute on the worker (not part of identity)"),
)
NOT_IDENTITY = ("wall_time",)
BAD_STATUSES = ("failed", "diverged")


def _num(value: Any) -> float:
    """A metric read defensively: missing, None or non-numeric -> NaN."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    return float(value)


def row_from_summary(spec: RunSpec, summary: dict, wall_time: float) -> dict[str, Any]:
    """The row of a finished run from its summary.json content (sim/run/runner.py)."""
    trials = summary.get("trials") or []
    rms = np.array([_num(m.get("rms_error")) for m in trials])
    last = trials[-1] if trials else {}
    status = summary.get("status", "failed")
    tail = rms[-FLOOR_TRIALS:]
    floor = float(np.mean(tail)) if tail.size and status != "failed" else math.nan
    slips = np.array([_num(m.get("sideslip_peak")) for m in trials])
    slips = slips[np.isfinite(slips)]
    to = summary.get("trials_to") or {}
    feasible = (summary.get("feasibility") or {}).get("feasible")
    row = {
        "index": spec.index,
        "run_id": spec.run_id,
        "params": dict(spec.params),
        "status": status,
        "reason": summary.get("status_reason", ""),
        "feasible": feasible if isinstance(feasible, bool) else None,
        "trials": len(trials),
        "rms_error_first": float(rms[0]) if rms.size else math.nan,
        "rms_error_final": float(rms[-1]) if rms.size else math.nan,
        "floor": floor,
        "max_error_final": _num(last.get("max_error")),
        "rms_position_error_final": _num(last.get("rms_position_error")),
        "final_error_final": _num(last.get("final_error")),
        "trials_to_rms_1e-2": to.get("rms_error_1e-2"),
        "trials_to_pos_5cm": to.get("rms_position_error_5cm"),
        "trials_to_pos_1cm": to.get("rms_position_error_1cm"),
        "sideslip_peak": float(np.max(slips)) if slips.size else math.nan,
        "saturated_fraction_final": _num(last.get("saturated_fraction")),
        "wall_time": float(wall_time),
    }
    return json_ready(row)


def failed_row(spec: RunSpec, reason: str, wall_time: float = math.nan) -> dict[str, Any]:
    """The row of a run whose task raised: status failed, the error as the reason."""
    row: dict[str, Any] = {name: None for name, _, _ in COLUMNS}
    row.update(
        index=spec.index,
        run_id=spec.run_id,
        params=dict(spec.params),
        status="failed",
        reason=reason,
        trials=0,
        wall_time=wall_time,
    )
    return json_ready(row)


def atomic_write_text(path: Path, text: str) -> None:
    """Write via a temporary file and os.replace, so a reader (or a kill) never sees half."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_row(rows_dir: Path, row: dict[str, Any]) -> Path:
    path = rows_dir / f"{row['run_id']}.json"
    atomic_write_text(path, json.dumps(row, indent=1) + "\n")
    return path


def read_rows(rows_dir: Path, runs: Sequence[RunSpec]) -> list[dict[str, Any]]:
    """The rows that exist for the plan's runs, in run-index order."""
    rows = []
    for spec in runs:
        path = rows_dir / f"{spec.run_id}.json"
        if path.is_file():
            rows.append(json.loads(path.read_text()))
    return rows


def _param_array(values: list[Any]) -> pa.Array:
    """A parameter column: numbers, strings or booleans as they are; anything else (lists,
    mixed types) as its JSON text."""
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([json.dumps(v) for v in values])


def build_table(sweep: Sweep, rows: Sequence[dict[str, Any]]) -> pa.Table:
    """index, run_id, one column per swept key (axis order), then COLUMNS."""
    cols: dict[str, pa.Array] = {
        "index": pa.array([r["index"] for r in rows], pa.int64()),
        "run_id": pa.array([r["run_id"] for r in rows], pa.string()),
    }
    for key in sweep.keys:
        cols[key] = _param_array([r["params"].get(key) for r in rows])
    for name, typ, _ in COLUMNS:
        values = [r.get(name) for r in rows]
        if pa.types.is_floating(typ):
            values = [math.nan if v is None else float(v) for v in values]
        cols[name] = pa.array(values, typ)
    return pa.table(cols)


def write_table(table: pa.Table, out: Path) -> tuple[Path, Path]:
    """results.parquet and results.csv, each written atomically."""
    paths = (out / "results.parquet", out / "results.csv")
    writers: tuple[Callable[[Any], None], ...] = (
        lambda tmp: pq.write_table(table, tmp),
        lambda tmp: pacsv.write_csv(table, tmp),
    )
    for path, write in zip(paths, writers, strict=True):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        write(str(tmp))
        os.replace(tmp, path)
    return paths


def identity(table: pa.Table) -> list[dict[str, Any]]:
    """The table as rows without the columns that differ between identical sweeps (wall
    time), NaN as None: equal for the same sweep file and seeds."""
    keep = [c for c in table.column_names if c not in NOT_IDENTITY]
    return json_ready(table.select(keep).to_pylist())


# -- heatmap cells --------------------------------------------------------------------------


def axis_values(sweep: Sweep, key: str) -> list[Any]:
    """The distinct values of a swept key in axis order."""
    axis = next(a for a in sweep.axes if key in a.keys)
    j = axis.keys.index(key)
    seen: dict[str, Any] = {}
    for point in axis.values:
        seen.setdefault(json.dumps(point[j]), point[j])
    return list(seen.values())


@dataclass(frozen=True)
class HeatmapCells:
    """The heatmap's cells, axes (y, x) = (row, column): the x and y axis values, the
    aggregated metric (NaN where no run has a finite value), and per cell the number of
    runs, of bad runs (failed or diverged, or a NaN metric) and of infeasible references."""

    xs: list[Any]
    ys: list[Any]
    value: np.ndarray  # (ny, nx)
    bad: np.ndarray  # (ny, nx) int
    infeasible: np.ndarray  # (ny, nx) int
    count: np.ndarray  # (ny, nx) int


def heatmap_cells(
    sweep: Sweep, rows: Sequence[dict[str, Any]], x: str, y: str, metric: str, aggregate: str
) -> HeatmapCells:
    """A cell combines every run with that x and y (over the other axes and repeats) by
    `aggregate` over the runs whose metric is finite."""
    xs, ys = axis_values(sweep, x), axis_values(sweep, y)
    xi = {json.dumps(v): i for i, v in enumerate(xs)}
    yi = {json.dumps(v): i for i, v in enumerate(ys)}
    groups: dict[tuple[int, int], list[float]] = {}
    shape = (len(ys), len(xs))
    bad, infeasible, count = (np.zeros(shape, int) for _ in range(3))
    for r in rows:
        i, j = yi[json.dumps(r["params"][y])], xi[json.dumps(r["params"][x])]
        count[i, j] += 1
        value = _num(r.get(metric))
        if r["status"] in BAD_STATUSES or not math.isfinite(value):
            bad[i, j] += 1
        if r.get("feasible") is False:
            infeasible[i, j] += 1
        if math.isfinite(value):
            groups.setdefault((i, j), []).append(value)
    fn = {"max": np.max, "median": np.median, "mean": np.mean, "min": np.min}[aggregate]
    value = np.full(shape, np.nan)
    for (i, j), vals in groups.items():
        value[i, j] = float(fn(vals))
    return HeatmapCells(xs, ys, value, bad, infeasible, count)


# -- report ---------------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def _cell(value: float, bad: int, infeasible: int, n: int) -> str:
    if n == 0:
        return "-"
    text = f"{value:.2e}" if math.isfinite(value) else "—"
    notes = [
        f"{k}/{n} {what}" if n > 1 else what
        for k, what in ((bad, "bad"), (infeasible, "infeasible"))
        if k
    ]
    return text + (f" ({', '.join(notes)})" if notes else "")


def report_markdown(
    sweep: Sweep,
    runs: Sequence[RunSpec],
    rows: Sequence[dict[str, Any]],
    figures: dict[str, str],
    elapsed: float | None = None,
) -> str:
    """report.md: what was swept, status counts, the heatmap as a table, the figures and the
    worst runs. `figures` maps a caption to a path relative to the report."""
    lines = [f"# Sweep `{sweep.name}`", ""]
    if sweep.description:
        lines += [sweep.description, ""]
    base = sweep.base if sweep.base in BUILTINS else Path(sweep.base).name
    lines.append(
        f"Base scenario `{base}`; {len(runs)} runs, {len(rows)} finished"
        + (
            f" ({len(runs) - len(rows)} missing: rerun with --resume)"
            if len(rows) < len(runs)
            else ""
        )
        + "."
    )
    if sweep.fixed:
        lines.append("Fixed: " + ", ".join(f"`{k} = {v!r}`" for k, v in sweep.fixed) + ".")
    lines += ["", "| axis | values |", "|---|---|"]
    for axis in sweep.axes:
        lines.append(f"| `{', '.join(axis.keys)}` | {axis.describe} |")
    counts = Counter(r["status"] for r in rows)
    lines += ["", "| status | runs |", "|---|---|"]
    for status in ("converged", "stalled", "diverged", "failed"):
        if counts.get(status):
            lines.append(f"| {status} | {counts[status]} |")
    walls = [r["wall_time"] for r in rows if isinstance(r.get("wall_time"), float)]
    if walls:
        lines += [
            "",
            f"Run wall time: median {np.median(walls):.3g} s, total {np.sum(walls):.4g} s"
            + (f"; sweep elapsed {elapsed:.4g} s" if elapsed is not None else "")
            + ".",
        ]
    designs = Counter(r["design"] for r in rows if r.get("design"))
    if designs:
        lines += [
            "",
            f"Designs: {designs['solved'] + designs['uncached']} solved, {designs['cached']} read "
            "from the design cache (sim/run/design_cache.py).",
        ]
    rep = sweep.report
    if rep.heatmap and rows:
        x, y = rep.heatmap
        cells = heatmap_cells(sweep, rows, x, y, rep.metric, rep.aggregate)
        xs, ys = cells.xs, cells.ys
        others = [k for k in sweep.keys if k not in (x, y)]
        over = f", {rep.aggregate} over {', '.join(f'`{k}`' for k in others)}" if others else ""
        lines += [
            "",
            f"## `{rep.metric}` over `{x}` (columns) and `{y}` (rows){over}",
            "",
            "A bad run is failed or diverged; infeasible: the reference exceeds a limit the "
            "plant enforces (run with allow_infeasible); — means no finite value.",
            "",
            f"| {y} \\ {x} | " + " | ".join(_fmt(v) for v in xs) + " |",
            "|---" * (len(xs) + 1) + "|",
        ]
        for i, yv in enumerate(ys):
            texts = [
                _cell(cells.value[i, j], cells.bad[i, j], cells.infeasible[i, j], cells.count[i, j])
                for j in range(len(xs))
            ]
            lines.append(f"| {_fmt(yv)} | " + " | ".join(texts) + " |")
    for caption, path in figures.items():
        lines += ["", f"![{caption}]({path})"]
    ranked = sorted(
        rows,
        key=lambda r: (r["status"] not in BAD_STATUSES, -_nan_to(r.get("floor"), math.inf)),
    )[:5]
    if ranked:
        lines += [
            "",
            "## Worst runs",
            "",
            "| run | " + " | ".join(sweep.keys) + " | status | floor | reason |",
        ]
        lines.append("|---" * (len(sweep.keys) + 4) + "|")
        for r in ranked:
            params = " | ".join(_fmt(r["params"].get(k)) for k in sweep.keys)
            reason = str(r.get("reason") or "").replace("|", "/")[:120]
            lines.append(
                f"| {r['run_id']} | {params} | {r['status']} | {_fmt(_num(r.get('floor')))} "
                f"| {reason} |"
            )
    return "\n".join(lines) + "\n"


def _nan_to(v: Any, fill: float) -> float:
    x = _num(v)
    return x if math.isfinite(x) else fill
