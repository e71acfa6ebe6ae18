"""The tables of docs/learning_at_speed.md from real runs (MuJoCo car, 60 ms control, 2 ms
physics; deterministic; ~10 minutes on one core).

    python bench/learning_at_speed.py targets   # issue 12's targets, default law
    python bench/learning_at_speed.py causes    # start x model x slip on the paper's ellipse
    python bench/learning_at_speed.py launch    # the launch cap's trade-off (rest start)
    python bench/learning_at_speed.py cost      # the update's cost against the trial's

Every row is one `jetracer-ilc run` whose command is printed beside it; the numbers are
RMS position errors in cm (on the path alone where the run has a run-up).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from sim.run.runner import prepare, run_prepared
from sim.scenario import config

T20 = {"ilc.trials": 20}
RUN_UP = {"reference.run_up": 1.0}
# The wet patch of the ellipse_wet scenario: mu = 0.1 on the far tip, where kappa = 2 1/m.
TIP_PATCH = {"x_min": -2.4, "x_max": -1.3, "y_min": -1.4, "y_max": -0.3, "friction": 0.1}


def command(name: str, over: dict) -> str:
    """The `jetracer-ilc run` command line of a row."""

    def toml(v) -> str:
        if isinstance(v, str):
            return v  # bare words are strings for --set
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list | tuple):
            return "'" + str(list(v)).replace("'", '"').replace("True", "true") + "'"
        if isinstance(v, dict):
            inner = ", ".join(f"{k} = {w}" for k, w in v.items())
            return "'{" + inner + "}'"
        return f"{v:g}" if isinstance(v, float) else str(v)

    parts = [f"jetracer-ilc run {name} --plant mujoco"]
    for k, v in over.items():
        if k == "ilc.trials":
            parts.append(f"--trials {v}")
        elif k == "plant.patches":
            parts.append("--set 'plant.patches=[" + ", ".join(toml(p)[1:-1] for p in v) + "]'")
        else:
            parts.append(f"--set {k}={toml(v)}")
    return " ".join(parts)


def run(name: str, over: dict) -> dict:
    """Per-trial path errors (m), the setup and the wall times of one run."""
    full = {"plant.kind": "mujoco", **over}
    prep = prepare(config.load(name, full))
    t0 = time.perf_counter()
    res = run_prepared(prep)
    wall = time.perf_counter() - t0
    err = np.array([m["rms_position_error_path"] for m in res.metrics])
    return {
        "err": err,
        "wall": wall,
        "law": prep.scenario.ilc.law,
        "model": getattr(prep.law, "model_name", "unicycle"),
        "cmd": command(name, over),
        "status": res.status,
        "prep": prep,
    }


def at(err: np.ndarray, k: int) -> float:
    return float(err[k - 1]) if len(err) >= k else math.nan


def floor16(err: np.ndarray) -> float:
    return float(np.mean(err[15:20])) if len(err) >= 20 else math.nan


def after_best(err: np.ndarray) -> float:
    """Largest error after the best trial, over the best (1.0: never worse)."""
    j = int(np.argmin(err))
    return float(np.max(err[j:]) / err[j])


def cm(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{100 * x:.2f}"


TARGETS = [
    # (label, scenario, overrides, trial, limit (m), what)
    ("ellipse, rest: trial 4", "ellipse", T20, 4, 0.05),
    ("ellipse, rest: floor (16-20)", "ellipse", T20, "floor", 0.02),
    ("ellipse, 1 s run-up: trial 5 (path)", "ellipse", {**T20, **RUN_UP}, 5, 0.01),
    ("ellipse, 1 s run-up: trial 20 (path)", "ellipse", {**T20, **RUN_UP}, 20, 0.002),
    ("run-up, mu = 0.5: trial 20", "ellipse", {**T20, **RUN_UP, "plant.friction": 0.5}, 20, 0.005),
    (
        "run-up, mu ~ U(0.5, 1.0) per trial: trial 20",
        "ellipse",
        {**T20, **RUN_UP, "plant.friction_random": [0.5, 1.0]},
        20,
        0.01,
    ),
    (
        "run-up, wet tip (mu = 0.1): trial 20",
        "ellipse",
        {**T20, **RUN_UP, "plant.patches": [TIP_PATCH]},
        20,
        0.05,
    ),
    ("u_shape (T = 20 s), rest: trial 10", "u_shape", {"ilc.trials": 10}, 10, 0.005),
    ("ellipse_slow (T = 28 s), rest: trial 10", "ellipse_slow", {"ilc.trials": 10}, 10, 0.005),
]


def targets() -> None:
    print("| target | limit (cm) | measured (cm) | met | per trial (cm) | command |")
    print("|---|---|---|---|---|---|")
    cache: dict[str, dict] = {}
    for label, name, over, k, limit in TARGETS:
        key = repr((name, over))
        if key not in cache:
            cache[key] = run(name, over)
        r = cache[key]
        value = floor16(r["err"]) if k == "floor" else at(r["err"], k)
        extra = ""
        if k == "floor":
            extra = f" (after the best at most {after_best(r['err']):.2f}x it)"
        trials = " ".join(cm(e) for e in r["err"])
        print(
            f"| {label}{extra} | {cm(limit)} | {cm(value)} | {'yes' if value < limit else 'no'} "
            f"| {trials} | `{r['cmd']}` |"
        )
        sys.stdout.flush()


CAUSES = [
    ("rest", {}),
    ("rolling", {"plant.start": "rolling"}),
    ("1 s run-up", RUN_UP),
]
MODELS = [
    ("noilc_box", "lag", {}),
    ("noilc_box", "bicycle", {"ilc.model": "bicycle"}),
    ("noilc", "unicycle", {"ilc.law": "noilc", "ilc.options": {"r": [0.1, 0.1]}}),
    ("noilc", "lag", {"ilc.law": "noilc", "ilc.model": "lag", "ilc.options": {"r": [0.1, 0.1]}}),
    ("dlrp (paper gains)", "unicycle", {"ilc.law": "dlrp", "ilc.gains": "paper"}),
]
SLIP = [("native contacts", {}), ("Dugoff tyres", {"tyre.model": "dugoff"})]


def causes() -> None:
    print("| start | law | model | tyres | trial 1 | trial 5 | trial 10 | trial 20 | command |")
    print("|---|---|---|---|---|---|---|---|---|")
    for start, s_over in CAUSES:
        for law, model, m_over in MODELS:
            for tyres, t_over in SLIP:
                if tyres != "native contacts" and law != "noilc_box":
                    continue  # slip on/off is shown with the default law
                over = {**T20, **s_over, **m_over, **t_over}
                r = run("ellipse", over)
                e = r["err"]
                print(
                    f"| {start} | {law} | {model} | {tyres} | {cm(at(e, 1))} | {cm(at(e, 5))} "
                    f"| {cm(at(e, 10))} | {cm(at(e, 20))} | `{r['cmd']}` |"
                )
                sys.stdout.flush()


def launch() -> None:
    print(
        "| launch_accel (m/s^2) | cap at kappa = 2 (m/s) | trial 4 | floor 16-20 | after best "
        "| command |"
    )
    print("|---|---|---|---|---|---|")
    for a in (3.0, 4.9, 6.5, 8.0):
        over = {**T20, "ilc.options": {"launch_accel": a}}
        r = run("ellipse", over)
        e = r["err"]
        print(
            f"| {a:g} | {math.sqrt(a / 2):.2f} | {cm(at(e, 4))} | {cm(floor16(e))} "
            f"| {after_best(e):.2f} | `{r['cmd']}` |"
        )
        sys.stdout.flush()


def cost() -> None:
    """The update's wall time against the trial's physics (wall) time and its duration."""
    print("| scenario | samples | update (s) | physics per trial (s) | trial duration (s) |")
    print("|---|---|---|---|---|")
    for name, over in (("ellipse", {"ilc.trials": 4}), ("ellipse_slow", {"ilc.trials": 4})):
        prep = prepare(config.load(name, {"plant.kind": "mujoco", **over}))
        law, upd = prep.law, []
        orig = law.controller

        def timed(prev, reference, orig=orig, upd=upd):
            t0 = time.perf_counter()
            out = orig(prev, reference)
            upd.append(time.perf_counter() - t0)
            return out

        object.__setattr__(law, "controller", timed)
        res = run_prepared(prep)
        walls = [m["wall_time"] for m in res.metrics]
        # the first update identifies the model and builds G: report it apart
        print(
            f"| {name} | {len(prep.samples.time)} | first {upd[0]:.2f}, then "
            f"{np.median(upd[1:]):.3f} | {np.median(walls):.2f} "
            f"| {prep.samples.time[-1]:.2f} |"
        )


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "targets"
    {"targets": targets, "causes": causes, "launch": launch, "cost": cost}[what]()
