"""`jetracer-ilc identify RUN_DIR`: the car's lag model (ilc/identify.py) fitted to the
logged trials of a run, all at once: lags, yaw gain, steering trim, speed gain and dead
band, with standard errors, each trial's open-loop prediction error and whether the model
predicts well enough to learn from."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify",
        help="fit the car's lag model to the trials of a run",
        description="Fit the lag model (first-order speed with delay behind a drive of gain k "
        "and dead band c0, first-order steering with a trim, yaw gain; the kinematic bicycle "
        "otherwise) by least squares to the commands of the run's trials and their poses at "
        "the control period, as a camera rig has them; every trial at once unless --trial "
        "picks some. Prints the parameters with their standard errors, the fit residuals, "
        "each trial's open-loop prediction error beside the kinematic model's, and the "
        "verdict: the model predicts badly when on some trial its error is as large as the "
        "motion it predicts (docs/learning_at_speed.md).",
    )
    p.add_argument("run_dir", type=Path, help="a run directory (jetracer-ilc run --out)")
    p.add_argument(
        "--trial",
        type=int,
        action="append",
        help="a trial to fit (1-based; repeat for several; default every trial of the run)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=main)


def identify_run(run_dir: Path, trials: list[int] | None = None):
    """(Identified, control period, trial numbers) of the trials `trials` (default all) of a
    run directory, fitted at once (ilc.identify.identify_trials)."""
    import numpy as np

    from ilc.errors import JetracerError
    from ilc.identify import LoggedTrial, identify_trials
    from sim.run.rundir import load_trials
    from sim.scenario import config
    from sim.scenario.references import build_reference, with_run_up

    run_dir = Path(run_dir)
    toml = run_dir / "scenario.toml"
    if not toml.is_file():
        raise JetracerError(f"{run_dir} is not a run directory (no scenario.toml)")
    s = config.load(str(toml))
    z = load_trials(run_dir)  # a finished run's trials.npz or a stopped run's finished trials
    n = z["state"].shape[0]
    picked = list(range(1, n + 1)) if not trials else list(dict.fromkeys(trials))
    for k in picked:
        if not 1 <= k <= n:
            raise JetracerError(f"{run_dir} has trials 1..{n}, not {k}; pick some of them")
    key = "extra_applied_input" if "extra_applied_input" in z else "input"
    v0 = w0 = 0.0
    if s.plant.start == "rolling":
        ref = with_run_up(build_reference(s.reference), s.reference.run_up)
        start = ref.sample(np.array([0.0]))
        v0, w0 = float(start.speed[0]), float(start.omega[0])
    logged = [LoggedTrial(z["state"][k - 1], z[key][k - 1], v0, w0) for k in picked]
    dt = float(s.plant.control_period)
    return identify_trials(logged, dt, s.vehicle.wheelbase), dt, picked


def main(args: argparse.Namespace) -> int:
    from sim.run.rundir import json_ready

    ident, dt, picked = identify_run(args.run_dir, args.trial)
    if args.json:
        doc = {"trials": picked, **ident.to_dict()}
        print(json.dumps(json_ready(doc), indent=1))
        return 0
    m, se = ident.model, ident.stderr

    def pm(name: str, value: float, scale: float, unit: str) -> str:
        err = se[name]
        if name in ident.held:
            tail = "held at 0: these trials cannot tell it apart (vary the command)"
        else:
            tail = "at its bound" if math.isnan(err) else f"+- {scale * err:.2g}"
        return f"  {name:<16} {scale * value:10.4g} {unit:<4} {tail}"

    named = ", ".join(map(str, picked)) if len(picked) <= 8 else f"{picked[0]}..{picked[-1]}"
    lines = [
        f"lag model of trial{'s' if len(picked) > 1 else ''} {named} ({ident.n_periods} "
        f"periods of {1e3 * dt:g} ms):",
        pm("tau_v", m.tau_v, 1e3, "ms"),
        pm("delay_v", m.delay_v, 1e3, "ms"),
        pm("speed_gain", m.speed_gain, 1.0, ""),
        pm("dead_band", m.dead_band, 1e3, "mm/s"),
        pm("tau_delta", m.tau_delta, 1e3, "ms"),
        pm("yaw_gain", m.yaw_gain, 1.0, ""),
        pm("steering_offset", m.steering_offset, 1.0, "rad"),
        f"  {'wheelbase':<16} {m.wheelbase:10.4g} m    (the scenario's)",
        f"fit residual: speed {ident.speed_residual:.3g} m/s, yaw rate "
        f"{ident.yaw_residual:.3g} rad/s (RMS per period)",
        "open-loop prediction error per trial, m RMS (rho: over the motion predicted; "
        "kinematic bicycle):",
    ]
    for k, e, r, rk in zip(
        picked,
        ident.prediction_errors,
        ident.prediction_ratios,
        ident.kinematic_prediction_ratios,
        strict=True,
    ):
        lines.append(f"  trial {k:>4}: {e:.3g} m (rho {r:.3g}; kinematic rho {rk:.3g})")
    lines.append(f"verdict: {ident.verdict}")
    print("\n".join(lines))
    return 0
