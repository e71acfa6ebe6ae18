"""Sweep files: many scenarios from one base scenario and axes over its keys (issue 7).

A sweep file (TOML, schema in docs/sweeps.md) names a base scenario and axes over any
scenario key by dotted name. It expands to a plan: the full factorial of its axes, one run
per combination, in a fixed order (axes in file order, the last varying fastest), so the
same file always gives the same runs with the same indices. Every run's scenario is
validated with `sim.scenario.config.load` while planning, before anything is written or submitted.

Axes (each one factor of the product):
- grid: an explicit list of values;
- random: `count` draws of a distribution from `numpy.random.default_rng(seed)`; random axes
  sharing a `group` are zipped (drawn jointly, one factor of `count` points);
- repeats: `repeats = N` varies the scenario `seed` over base seed + 0 .. N-1.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ilc.errors import JetracerError
from sim.scenario import bounds, config
from sim.scenario.config import Scenario

TOP_KEYS = ("name", "description", "base", "repeats", "set", "grid", "random", "report")
DISTRIBUTIONS = {
    # dist -> (required keys, optional keys)
    "uniform": (("low", "high"), ()),
    "loguniform": (("low", "high"), ()),
    "normal": (("mean", "sd"), ("low", "high")),
    "choice": (("values",), ()),
}
RANDOM_KEYS = ("key", "dist", "count", "seed", "group", "low", "high", "mean", "sd", "values")
REPORT_KEYS = ("heatmap", "metric", "aggregate", "log")
AGGREGATES = ("max", "median", "mean", "min")
# Numeric table columns a heatmap may show (sim/sweeps/sweep_table.py defines them).
HEATMAP_METRICS = (
    "floor",
    "rms_error_final",
    "rms_position_error_final",
    "max_error_final",
    "final_error_final",
    "trials_to_rms_1e-2",
    "trials_to_pos_5cm",
    "trials_to_pos_1cm",
    "sideslip_peak",
    "saturated_fraction_final",
)


@dataclass(frozen=True)
class Axis:
    """One factor of the product: `keys` (dotted scenario keys, one unless a random group)
    take the points `values` (one tuple of len(keys) per point)."""

    keys: tuple[str, ...]
    values: tuple[tuple[Any, ...], ...]
    kind: str  # "grid" | "random" | "repeats"
    describe: str  # one line for the report, e.g. "uniform(0, 0.1), 4 draws, seed 1"


@dataclass(frozen=True)
class ReportSpec:
    """What the report shows: the heatmap's two axis keys (x, y), the table column it
    colours, how runs sharing a cell are combined, and whether the colour scale is log."""

    heatmap: tuple[str, str] | None = None
    metric: str = "floor"
    aggregate: str = "max"
    log: bool = True


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file: base scenario source, fixed overrides and axes."""

    name: str
    base: str  # built-in name or absolute path of the base scenario TOML
    fixed: tuple[tuple[str, Any], ...]  # [set]: dotted key -> value for every run
    axes: tuple[Axis, ...]
    report: ReportSpec = field(default_factory=ReportSpec)
    description: str = ""
    source: str = "<dict>"  # the sweep file (for messages)
    text: str = ""  # the sweep file's text, copied into the sweep directory

    @property
    def keys(self) -> tuple[str, ...]:
        """Every swept key, in axis order (the table's parameter columns)."""
        return tuple(k for axis in self.axes for k in axis.keys)

    @property
    def size(self) -> int:
        return math.prod(len(a.values) for a in self.axes)


@dataclass(frozen=True)
class RunSpec:
    """One run of a plan: its index in the plan, its id (<index>-<hash of the resolved
    scenario>, also its directory name under runs/), the swept values and the scenario."""

    index: int
    run_id: str
    params: tuple[tuple[str, Any], ...]
    scenario: Scenario


def _flatten(table: dict[str, Any], where: str, prefix: str = "") -> dict[str, Any]:
    """{"plant": {"friction": x}} and {"plant.friction": x} both -> {"plant.friction": x}
    (TOML reads an unquoted dotted key as nested tables)."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, where, key + "."))
        else:
            if key in out:
                raise JetracerError(f"[{where}] gives '{key}' twice")
            out[key] = v
    return out


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise JetracerError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _integer(value: Any, where: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise JetracerError(f"{where} must be an integer >= {minimum}, got {value!r}")
    return value


def _random_axis(label: str, table: Any) -> tuple[str, str | None, tuple[Any, ...], str]:
    """(key, group, draws, description) of one [random.<label>] table."""
    where = f"random.{label}"
    if not isinstance(table, dict):
        raise JetracerError(f"[{where}] must be a table with key, dist, count, seed, ...")
    unknown = sorted(set(table) - set(RANDOM_KEYS))
    if unknown:
        raise JetracerError(
            f"unknown key '{where}.{unknown[0]}'; allowed in [{where}]: {', '.join(RANDOM_KEYS)}"
        )
    for req in ("key", "dist", "count", "seed"):
        if req not in table:
            raise JetracerError(f"missing key '{where}.{req}'")
    key = table["key"]
    if not isinstance(key, str) or not key:
        raise JetracerError(f"{where}.key must be a dotted scenario key, got {key!r}")
    dist = table["dist"]
    if dist not in DISTRIBUTIONS:
        raise JetracerError(f"{where}.dist must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    count = _integer(table["count"], f"{where}.count", 1)
    bounds.check_sweep_size(count, f"{where}.count")
    seed = _integer(table["seed"], f"{where}.seed", 0)
    group = table.get("group")
    if group is not None and (not isinstance(group, str) or not group):
        raise JetracerError(f"{where}.group must be a name, got {group!r}")
    required, optional = DISTRIBUTIONS[dist]
    for req in required:
        if req not in table:
            raise JetracerError(f"missing key '{where}.{req}' (dist = '{dist}')")
    for extra in ("low", "high", "mean", "sd", "values"):
        if extra in table and extra not in required + optional:
            raise JetracerError(f"{where}.{extra} does not apply to dist = '{dist}'")
    rng = np.random.default_rng(seed)
    if dist == "choice":
        values = table["values"]
        if not isinstance(values, list) or not values:
            raise JetracerError(f"{where}.values must be a non-empty list, got {values!r}")
        picks = rng.integers(0, len(values), size=count)
        draws = tuple(values[int(i)] for i in picks)
        text = f"choice({values!r})"
    else:
        p = {k: _number(table[k], f"{where}.{k}") for k in required + optional if k in table}
        if "low" in p and "high" in p and not p["low"] < p["high"]:
            raise JetracerError(f"{where} needs low < high, got {p['low']} and {p['high']}")
        if dist == "uniform":
            raw = rng.uniform(p["low"], p["high"], size=count)
            text = f"uniform({p['low']:g}, {p['high']:g})"
        elif dist == "loguniform":
            if not p["low"] > 0:
                raise JetracerError(f"{where}.low must be > 0 for loguniform, got {p['low']}")
            raw = np.exp(rng.uniform(math.log(p["low"]), math.log(p["high"]), size=count))
            text = f"loguniform({p['low']:g}, {p['high']:g})"
        else:
            if not p["sd"] > 0:
                raise JetracerError(f"{where}.sd must be > 0, got {p['sd']}")
            raw = rng.normal(p["mean"], p["sd"], size=count)
            raw = np.clip(raw, p.get("low", -np.inf), p.get("high", np.inf))
            text = f"normal({p['mean']:g}, {p['sd']:g})"
            if "low" in p or "high" in p:
                text += f" clipped to [{p.get('low', -np.inf):g}, {p.get('high', np.inf):g}]"
        draws = tuple(float(x) for x in raw)
    return key, group, draws, f"{text}, {count} draws, seed {seed}"


def parse_sweep(raw: dict[str, Any], source: str = "<dict>", base_dir: str = ".") -> Sweep:
    """Strictly validate a raw sweep table (unknown keys are errors naming the key)."""
    if not isinstance(raw, dict):
        raise JetracerError(f"{source}: a sweep must be a TOML table")
    try:
        return _parse(raw, source, base_dir)
    except JetracerError as exc:
        raise JetracerError(f"{source}: {exc}") from None


def _parse(raw: dict[str, Any], source: str, base_dir: str) -> Sweep:
    unknown = sorted(set(raw) - set(TOP_KEYS))
    if unknown:
        raise JetracerError(f"unknown key '{unknown[0]}'; allowed: {', '.join(TOP_KEYS)}")
    if "base" not in raw:
        raise JetracerError("missing key 'base' (a built-in scenario name or a .toml path)")
    base = raw["base"]
    if not isinstance(base, str) or not base:
        raise JetracerError(f"base must be a scenario name or path, got {base!r}")
    if base not in config.BUILTINS:
        path = Path(base)
        if not path.is_absolute():
            path = Path(base_dir) / path
        if not path.is_file():
            raise JetracerError(
                f"base '{base}' is neither a built-in scenario ({', '.join(config.BUILTINS)}) "
                f"nor a file (looked for {path})"
            )
        base = str(path.resolve())
    name = raw.get("name", Path(source).stem if source != "<dict>" else "sweep")
    bounds.check_name(name, "sweep name" if "name" in raw else "sweep name (the file's stem)")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise JetracerError(f"description must be a string, got {description!r}")

    for section in ("set", "grid", "random", "report"):
        if section in raw and not isinstance(raw[section], dict):
            raise JetracerError(f"[{section}] must be a table, got {raw[section]!r}")
    fixed = _flatten(raw.get("set", {}), "set")
    axes: list[Axis] = []
    swept: dict[str, str] = {}

    def claim(key: str, where: str) -> None:
        if key in fixed:
            raise JetracerError(f"'{key}' is both fixed in [set] and swept in [{where}]")
        if key in swept:
            raise JetracerError(f"'{key}' is swept twice ([{swept[key]}] and [{where}])")
        swept[key] = where

    for key, values in _flatten(raw.get("grid", {}), "grid").items():
        claim(key, "grid")
        if not isinstance(values, list) or not values:
            raise JetracerError(f"grid.{key} must be a non-empty list of values, got {values!r}")
        axes.append(Axis((key,), tuple((v,) for v in values), "grid", f"grid {values!r}"))

    groups: dict[str, int] = {}  # group name -> position in axes
    for label, table in raw.get("random", {}).items():
        key, group, draws, text = _random_axis(label, table)
        claim(key, f"random.{label}")
        if group is None:
            axes.append(Axis((key,), tuple((v,) for v in draws), "random", text))
        elif group not in groups:
            groups[group] = len(axes)
            axes.append(Axis((key,), tuple((v,) for v in draws), "random", f"{text} [{group}]"))
        else:
            i = groups[group]
            prev = axes[i]
            if len(prev.values) != len(draws):
                raise JetracerError(
                    f"random.{label}: group '{group}' has count {len(prev.values)}, "
                    f"this axis {len(draws)}; axes of one group are drawn jointly"
                )
            axes[i] = Axis(
                prev.keys + (key,),
                tuple(p + (d,) for p, d in zip(prev.values, draws, strict=True)),
                "random",
                f"{prev.describe}; {key}: {text}",
            )

    if "repeats" in raw:
        repeats = _integer(raw["repeats"], "repeats", 1)
        bounds.check_sweep_size(repeats, "repeats")
        if "seed" in swept:
            raise JetracerError(f"give 'repeats' or sweep 'seed' in [{swept['seed']}], not both")
        base_seed = fixed["seed"] if "seed" in fixed else config.load(base).seed
        if isinstance(base_seed, bool) or not isinstance(base_seed, int):
            raise JetracerError(f"set.seed must be an integer, got {base_seed!r}")
        seeds = tuple((int(base_seed) + r,) for r in range(repeats))
        axes.append(Axis(("seed",), seeds, "repeats", f"repeats {repeats} (seed + 0..)"))

    # before any run is planned (and before --dry-run lists them)
    bounds.check_sweep_size(math.prod(len(a.values) for a in axes))
    report = _report(raw.get("report", {}), axes)
    return Sweep(
        name=name,
        base=base,
        fixed=tuple(fixed.items()),
        axes=tuple(axes),
        report=report,
        description=description,
        source=source,
    )


def _report(table: dict[str, Any], axes: list[Axis]) -> ReportSpec:
    unknown = sorted(set(table) - set(REPORT_KEYS))
    if unknown:
        raise JetracerError(
            f"unknown key 'report.{unknown[0]}'; allowed in [report]: {', '.join(REPORT_KEYS)}"
        )
    axis_of = {k: i for i, a in enumerate(axes) if a.kind != "repeats" for k in a.keys}
    heatmap = table.get("heatmap")
    if heatmap is None:
        singles = [a.keys[0] for a in axes if a.kind != "repeats" and len(a.values) > 1]
        heatmap = singles[:2] if len(singles) >= 2 else None
    else:
        if (
            not isinstance(heatmap, list)
            or len(heatmap) != 2
            or not all(isinstance(k, str) for k in heatmap)
        ):
            raise JetracerError(f"report.heatmap must be two swept keys [x, y], got {heatmap!r}")
        for k in heatmap:
            if k not in axis_of:
                raise JetracerError(
                    f"report.heatmap key '{k}' is not a grid or random axis of this sweep "
                    f"(axes: {', '.join(axis_of) or 'none'})"
                )
        if axis_of[heatmap[0]] == axis_of[heatmap[1]]:
            raise JetracerError("report.heatmap needs two keys on different axes")
    metric = table.get("metric", "floor")
    if metric not in HEATMAP_METRICS:
        raise JetracerError(
            f"report.metric must be one of {', '.join(HEATMAP_METRICS)}, got {metric!r}"
        )
    aggregate = table.get("aggregate", "max")
    if aggregate not in AGGREGATES:
        raise JetracerError(
            f"report.aggregate must be one of {', '.join(AGGREGATES)}, got {aggregate!r}"
        )
    log = table.get("log", True)
    if not isinstance(log, bool):
        raise JetracerError(f"report.log must be true or false, got {log!r}")
    return ReportSpec(
        heatmap=tuple(heatmap) if heatmap else None, metric=metric, aggregate=aggregate, log=log
    )


def load_sweep(path: str | Path) -> Sweep:
    """Read and strictly validate a sweep file (no runs are planned yet)."""
    path = Path(path)
    if not path.is_file():
        raise JetracerError(f"sweep file {path} not found")
    try:
        text = path.read_text()
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise JetracerError(f"{path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise JetracerError(f"{path} is not a UTF-8 text file") from None
    return replace(parse_sweep(raw, str(path), str(path.resolve().parent)), text=text)


def scenario_hash(s: Scenario) -> str:
    """8 hex digits of the SHA-1 of the resolved scenario (sorted JSON)."""
    return hashlib.sha1(json.dumps(s.to_dict(), sort_keys=True).encode()).hexdigest()[:8]


def plan(sweep: Sweep) -> tuple[RunSpec, ...]:
    """Every run of the sweep, validated; raises JetracerError on the first bad combination
    (one line naming the run, its values and what is wrong) before anything runs."""
    width = max(4, len(str(sweep.size - 1)))
    fixed = dict(sweep.fixed)
    runs: list[RunSpec] = []
    bad: list[str] = []
    for index, combo in enumerate(itertools.product(*(a.values for a in sweep.axes))):
        params = tuple(
            (k, v)
            for axis, point in zip(sweep.axes, combo, strict=True)
            for k, v in zip(axis.keys, point, strict=True)
        )
        try:
            scenario = config.load(sweep.base, {**fixed, **dict(params)})
        except JetracerError as exc:
            if not bad:
                values = ", ".join(f"{k} = {v!r}" for k, v in params) or "no axes"
                bad.append(f"run {index} ({values}): {exc}")
            else:
                bad.append("")
            continue
        runs.append(
            RunSpec(index, f"{index:0{width}d}-{scenario_hash(scenario)}", params, scenario)
        )
    if bad:
        more = f" (and {len(bad) - 1} more bad runs)" if len(bad) > 1 else ""
        raise JetracerError(f"{sweep.source}: {bad[0]}{more}")
    return tuple(runs)
