"""What a learned schedule is worth on other cars: `jetracer-ilc robustness RUN_DIR`.

A run's learned schedule (the trial `export` writes, at the robot's period) is played open
loop, once, on N cars drawn from a spread of scenario keys (the car's physical parameters,
the floor's friction), each in full MuJoCo dynamics, on local cores or a Dask cluster as
sweeps run (a sim.sweeps.sweep_exec.Backend). The answer is a table: the RMS position error's
median, 90th percentile and worst over the cars, and, per key, the error over the key's
quartiles with the rank correlation between key and error; a figure shows the error
distribution and the error against each key (sim/figures/robustness.py).

The default spread is the envelope of cars the rig's defaults must learn (docs/robot_loop.md,
"The envelope"): chassis 0.7-1.6 kg, motor gain +-30 % of the model's, servo lag 10-40 ms,
steering trim +-0.05 rad, floor mu 0.5-1.0. Draws are uniform and independent per key,
from numpy's PCG64 seeded by --seed: the same seed gives the same cars on any backend.

Axes: cars (N,), keys (K,) in the order given.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ilc.errors import JetracerError


@dataclasses.dataclass(frozen=True)
class Spread:
    """One scenario key drawn uniformly from [lo, hi] (its unit is the key's)."""

    key: str
    lo: float
    hi: float
    note: str = ""

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.uniform(self.lo, self.hi, n) if self.hi > self.lo else np.full(n, self.lo)


def envelope(model: str | None = None) -> tuple[Spread, ...]:
    """The envelope of cars the rig's defaults must learn (docs/robot_loop.md), for the car
    in `model` (default: the packaged sim/models/jetracer.xml): the motor gain and the
    servo lag are set relative to that model's (servo lag tau_delta = servo_damping /
    servo_kp, docs/scenarios.md "The car")."""
    from sim.robots.jetracer.plant import DEFAULT_MODEL_PATH, car_values, load_model

    car = car_values(load_model(Path(model) if model else DEFAULT_MODEL_PATH))
    kv, kp = car.motor_kv, car.servo_kp
    lag = car.servo_damping / kp
    mass = car.chassis_mass
    return (
        Spread("plant.car.chassis_mass", 0.7, 1.6, f"kg: chassis 0.7-1.6 kg (model {mass:g})"),
        Spread("plant.car.motor_kv", 0.7 * kv, 1.3 * kv, f"N m s/rad: +-30 % of model {kv:g}"),
        Spread(
            "plant.car.servo_damping",
            0.010 * kp,
            0.040 * kp,
            f"N m s/rad: servo lag 10-40 ms at servo_kp {kp:g} (model {1e3 * lag:.0f} ms)",
        ),
        Spread("plant.car.steering_trim", -0.05, 0.05, "rad: steering trim +-0.05 rad"),
        Spread("plant.friction", 0.5, 1.0, "floor mu 0.5-1.0"),
    )


def parse_spread(text: str) -> Spread:
    """'KEY=LO:HI' (or 'KEY=VALUE' for a fixed value) -> Spread."""
    key, sep, rng = text.partition("=")
    lo, colon, hi = rng.partition(":")
    try:
        lo_f = float(lo)
        hi_f = float(hi) if colon else lo_f
    except ValueError:
        lo_f = hi_f = math.nan
    if not sep or not key.strip() or not (math.isfinite(lo_f) and math.isfinite(hi_f)):
        raise JetracerError(
            f"--spread {text!r}: give KEY=LO:HI with two numbers, e.g. "
            "plant.car.steering_trim=-0.03:0.03"
        )
    if hi_f < lo_f:
        raise JetracerError(f"--spread {text!r}: LO {lo_f:g} is above HI {hi_f:g}")
    return Spread(key.strip(), lo_f, hi_f)


def draw_cars(spreads: Sequence[Spread], n: int, seed: int) -> np.ndarray:
    """(N, K) key values: car i, key j; uniform and independent, PCG64(seed), drawn key by
    key in the order given."""
    rng = np.random.default_rng(seed)
    return np.column_stack([s.draw(rng, n) for s in spreads]) if spreads else np.empty((n, 0))


def _overrides(keys: Sequence[str], values: Sequence[float]) -> dict[str, Any]:
    """The scenario keys of one car's replay: its drawn values, one trial played in the loop
    (sim.lab.robot_loop.replay_overrides), the true pose measured (the camera, if the run had
    one, is not what a car's error is)."""
    from sim.lab.robot_loop import replay_overrides

    over: dict[str, Any] = dict(zip(keys, (float(v) for v in values), strict=True))
    over.update(replay_overrides())
    over["measurement.enabled"] = False
    return over


def play_car(scenario: str, schedule: str, keys: tuple[str, ...], values: tuple[float, ...]):
    """One car: the scenario file with the car's key values, the schedule CSV played open
    loop for one trial (sim.lab.robot_loop.with_schedule). Runs in a worker; writes nothing.
    Returns the trial's metrics that the table needs."""
    from sim.lab.robot_loop import with_schedule
    from sim.run.runner import prepare, run_prepared
    from sim.scenario import config

    s = config.load(scenario, _overrides(keys, values))
    prep, _ = with_schedule(prepare(s), Path(schedule))
    m = run_prepared(prep, keep_trials=False).metrics[-1]
    return {
        "rms_position_error": float(m["rms_position_error"]),
        "max_error": float(m["max_error"]),
        "failed": m.get("failed"),
    }


def check_spreads(scenario: str, spreads: Sequence[Spread]) -> None:
    """Every key known and both ends of every range accepted by the scenario reader (the
    bounds are intervals, so every draw in between is too): before anything is written."""
    keys = tuple(s.key for s in spreads)
    if len(set(keys)) != len(keys):
        raise JetracerError(f"--spread names a key twice: {', '.join(keys)}")
    from sim.scenario import config

    for end in ("lo", "hi"):
        config.load(scenario, _overrides(keys, [getattr(s, end) for s in spreads]))


@dataclasses.dataclass(frozen=True)
class RobustnessResult:
    """The cars and their errors: values (N, K) per key, error (N,) RMS position error in m
    (inf for a car whose trial failed), failed (N,) the failure or None; nominal: the run's
    own car (no key changed)."""

    keys: tuple[str, ...]
    values: np.ndarray
    error: np.ndarray
    failed: tuple[str | None, ...]
    nominal: float
    within: float

    def stats(self) -> dict[str, Any]:
        """Median, 90th percentile and worst of the error over the cars (a failed car is
        inf: it counts as the worst), the share of cars within `within` m."""
        e = self.error
        return {
            "cars": int(e.size),
            "failed": int(sum(f is not None for f in self.failed)),
            "median": float(np.percentile(e, 50)),
            "p90": float(np.percentile(e, 90)),
            "worst": float(e.max()),
            "nominal": self.nominal,
            "within": self.within,
            "held": int(np.count_nonzero(e <= self.within)),
        }

    def by_key(self, centres: Sequence[float]) -> list[dict[str, Any]]:
        """Per key: Spearman's rank correlation of the error (ties averaged; a failed car
        ranks last) with the key's value and with its distance from `centres` (the middle
        of its spread: a trim hurts both ways), and the error's median and worst over the
        key's four quartile bins."""
        out = []
        rank_e = _ranks(self.error)
        for j, key in enumerate(self.keys):
            x = self.values[:, j]
            rho = _pearson(_ranks(x), rank_e)
            rho_abs = _pearson(_ranks(np.abs(x - centres[j])), rank_e)
            edges = np.quantile(x, [0.0, 0.25, 0.5, 0.75, 1.0])
            bins = []
            for b in range(4):
                last = b == 3
                sel = (x >= edges[b]) & ((x <= edges[b + 1]) if last else (x < edges[b + 1]))
                err = self.error[sel]
                bins.append(
                    {
                        "lo": float(edges[b]),
                        "hi": float(edges[b + 1]),
                        "cars": int(sel.sum()),
                        "median": float(np.median(err)) if err.size else math.nan,
                        "worst": float(err.max()) if err.size else math.nan,
                    }
                )
            out.append({"key": key, "spearman": rho, "spearman_off_centre": rho_abs, "bins": bins})
        return out


def _ranks(a: np.ndarray) -> np.ndarray:
    """Ranks 1..N with ties given their mean rank (inf ranks last)."""
    order = np.argsort(a, kind="stable")
    ranks = np.empty(a.size)
    ranks[order] = np.arange(1, a.size + 1)
    _, inverse, counts = np.unique(a, return_inverse=True, return_counts=True)
    if np.any(counts > 1):
        sums = np.bincount(inverse, weights=ranks)
        ranks = (sums / counts)[inverse]
    return ranks


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b / den) if den > 0 else math.nan


def run_robustness(
    run_dir: Path,
    out: Path,
    spreads: Sequence[Spread],
    cars: int,
    seed: int,
    backend,
    *,
    within: float,
    period: float = 0.06,
    trial: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[RobustnessResult, dict[str, Any]]:
    """Export the run's schedule into `out`, play it on the nominal car and on `cars` cars
    drawn from `spreads` (seed) on `backend`, write cars.csv, summary.json, report.md and
    figures/robustness.png into `out`. The caller has checked `out` and the spreads."""
    from sim.run.schedule import export_schedule

    run_dir, out = Path(run_dir).resolve(), Path(out)
    scenario = str(run_dir / "scenario.toml")
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    schedule = export_schedule(run_dir, out / "schedule.csv", period, trial)
    keys = tuple(s.key for s in spreads)
    values = draw_cars(spreads, cars, seed)
    jobs = [((), ())] + [(keys, tuple(float(v) for v in row)) for row in values]
    futures = {
        backend.submit(play_car, scenario, str(schedule.resolve()), k, v): i
        for i, (k, v) in enumerate(jobs)
    }
    rows: list[dict | None] = [None] * len(jobs)
    done = 0
    for fut in backend.as_completed(list(futures)):
        kind, res = backend.outcome(fut)
        i = futures[fut]
        if kind != "ok":
            backend.cancel(futures)
            raise JetracerError(f"car {i} did not run ({kind}): {res}")
        rows[i] = res
        done += 1
        if progress is not None:
            progress(done, len(jobs))
    assert all(r is not None for r in rows)
    err = np.array(
        [math.inf if r["failed"] else r["rms_position_error"] for r in rows[1:]], dtype=float
    )
    result = RobustnessResult(
        keys=keys,
        values=values,
        error=err,
        failed=tuple(r["failed"] for r in rows[1:]),
        nominal=math.inf if rows[0]["failed"] else rows[0]["rms_position_error"],
        within=within,
    )
    wall = time.perf_counter() - t0
    summary = {
        "run": str(run_dir),
        "schedule": {"file": schedule.name, "period": period, "trial": trial or "last"},
        "seed": seed,
        "spread": [dataclasses.asdict(s) for s in spreads],
        "backend": backend.name,
        "wall_time": wall,
        "stats": result.stats(),
        "by_key": result.by_key([(sp.lo + sp.hi) / 2 for sp in spreads]),
    }
    _write_cars(out / "cars.csv", result, rows[1:])
    (out / "report.md").write_text(report(result, summary))
    from sim.figures.robustness import plot_robustness

    (out / "figures").mkdir(exist_ok=True)
    plot_robustness(out / "figures" / "robustness.png", result.keys, result.values, err, within)
    (out / "summary.json").write_text(json.dumps(_json_ready(summary), indent=2) + "\n")
    return result, summary


def _json_ready(obj: Any) -> Any:
    from sim.run.rundir import json_ready

    return json_ready(obj)


def _write_cars(path: Path, result: RobustnessResult, rows: Sequence[dict]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["car", *result.keys, "rms_position_error_m", "max_error", "failed"])
        for i, (vals, r) in enumerate(zip(result.values, rows, strict=True), start=1):
            w.writerow(
                [i, *(f"{v:.17g}" for v in vals), f"{r['rms_position_error']:.17g}",
                 f"{r['max_error']:.17g}", r["failed"] or ""]
            )  # fmt: skip


def _cm(x: float) -> str:
    return "failed" if math.isinf(x) else ("-" if math.isnan(x) else f"{100 * x:.2f}")


def report(result: RobustnessResult, summary: dict[str, Any]) -> str:
    """The markdown table: errors over the cars, then per key over its quartiles."""
    st = summary["stats"]
    lines = [
        f"# Robustness of {summary['run']}'s schedule",
        "",
        f"{st['cars']} cars (seed {summary['seed']}, {summary['backend']}, "
        f"{summary['wall_time']:.1f} s); RMS position error of the schedule played once, open "
        "loop, in cm:",
        "",
        "| nominal car | median | 90th percentile | worst | failed | within "
        f"{100 * st['within']:g} cm |",
        "|---|---|---|---|---|---|",
        f"| {_cm(st['nominal'])} | {_cm(st['median'])} | {_cm(st['p90'])} | "
        f"{_cm(st['worst'])} | {st['failed']} | {st['held']} of {st['cars']} |",
        "",
        "By key (quartile bins of the drawn values: median / worst error in cm; Spearman's "
        "rank correlation of the error with the key, and with the key's distance from the "
        "middle of its spread):",
        "",
        "| key | spearman | spearman, off centre | Q1 | Q2 | Q3 | Q4 |",
        "|---|---|---|---|---|---|---|",
    ]
    for k in summary["by_key"]:
        cells = [
            f"{b['lo']:.4g}..{b['hi']:.4g}: {_cm(b['median'])} / {_cm(b['worst'])}"
            for b in k["bins"]
        ]
        rhos = f"{k['spearman']:+.2f} | {k['spearman_off_centre']:+.2f}"
        lines.append(f"| {k['key']} | {rhos} | " + " | ".join(cells) + " |")
    lines += ["", "Spread (uniform, independent):", ""]
    lines += [f"- `{s['key']}` {s['lo']:.6g}..{s['hi']:.6g} {s['note']}".rstrip() for s in
              summary["spread"]]  # fmt: skip
    return "\n".join(lines) + "\n"
