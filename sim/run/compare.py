"""Compare finished runs: one table row per run, error per trial side by side."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ilc.errors import JetracerError
from sim.run.rundir import load_summary

FLOOR_TRIALS = 5  # the converged error floor is the mean over the last 5 trials (issue 6)


def floor(values: list[float], n: int = FLOOR_TRIALS) -> float:
    """Mean of the last n finite values (the converged error floor)."""
    v = np.array([x for x in values if x is not None and np.isfinite(x)], float)
    return float(np.mean(v[-n:])) if len(v) else float("nan")


def row(run_dir: Path, label: str | None = None) -> dict:
    """One table row of a run directory; a run with no finished trial is refused (a
    JetracerError: there is no error to compare)."""
    s = load_summary(run_dir)
    trials = s["trials"]
    if not trials:
        raise JetracerError(
            f"{run_dir} has no finished trial (status {s['status']!r}); nothing to compare: "
            "leave it out or run it again"
        )
    rms = [t["rms_error"] for t in trials]
    pos = [t["rms_position_error"] for t in trials]
    walls = [t["wall_time"] for t in trials if _number(t.get("wall_time"))]
    reached = s["trials_to"]
    return {
        "run": label or Path(run_dir).name,
        "plant": s["plant"],
        "law": s["config"].get("ilc", {}).get("law", "dlrp"),
        "status": s["status"],
        "trials": len(trials),
        "final_rms_error": rms[-1],
        "floor_rms_error": floor(rms),
        "final_rms_position_error": pos[-1],
        "floor_rms_position_error": floor(pos),
        "trials_to_1e-2": _count(reached.get("rms_error_1e-2")),
        "trials_to_1e-3": _count(reached.get("rms_error_1e-3")),
        "trials_to_5cm": _count(reached.get("rms_position_error_5cm")),
        "trials_to_1cm": _count(reached.get("rms_position_error_1cm")),
        "wall_time_per_trial": float(np.mean(walls)) if walls else float("nan"),
        "rms_error": rms,
        "rms_position_error": pos,
    }


def _number(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and np.isfinite(x)


def _count(x: object) -> int | None:
    """A trials_to entry: a trial number, or None (not reached, or not a number)."""
    return x if isinstance(x, int) and not isinstance(x, bool) else None


def markdown_table(rows: list[dict]) -> str:
    cols = [
        ("run", "run", "{}"),
        ("plant", "plant", "{}"),
        ("law", "law", "{}"),
        ("status", "status", "{}"),
        ("trials", "trials", "{}"),
        ("final_rms_error", "final rms_error", "{:.3g}"),
        ("floor_rms_position_error", "floor pos. (m)", "{:.3g}"),
        ("trials_to_1e-2", "to 1e-2", "{}"),
        ("trials_to_1e-3", "to 1e-3", "{}"),
        ("trials_to_5cm", "to 5 cm", "{}"),
        ("trials_to_1cm", "to 1 cm", "{}"),
        ("wall_time_per_trial", "s / trial", "{:.3f}"),
    ]
    out = ["| " + " | ".join(h for _, h, _ in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for key, _, fmt in cols:
            v = r[key]
            cells.append(
                "-" if v is None or (isinstance(v, float) and np.isnan(v)) else fmt.format(v)
            )
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)
