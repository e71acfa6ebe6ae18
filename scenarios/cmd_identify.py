"""`jetracer-ilc identify RUN_DIR`: the car's lag model (ilc/identify.py) fitted to one trial."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "identify",
        help="fit the car's lag model to one trial of a run",
        description="Fit the lag model (first-order speed with delay, first-order steering, "
        "yaw gain; the kinematic bicycle otherwise) by least squares to one trial's commands "
        "and its poses at the control period, as a camera rig has them. Prints the "
        "parameters with their standard errors, the fit residuals and the open-loop "
        "prediction error beside the kinematic model's.",
    )
    p.add_argument("run_dir", type=Path, help="a run directory (jetracer-ilc run --out)")
    p.add_argument("--trial", type=int, default=1, help="trial to fit (1-based, default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=main)


def identify_run(run_dir: Path, trial: int = 1):
    """(Identified, control period) of trial `trial` of a run directory."""
    import numpy as np

    from ilc.errors import JetracerError
    from ilc.identify import identify
    from sim import config
    from sim.references import build_reference, with_run_up
    from sim.rundir import load_trials

    run_dir = Path(run_dir)
    toml = run_dir / "scenario.toml"
    if not toml.is_file():
        raise JetracerError(f"{run_dir} is not a run directory (no scenario.toml)")
    s = config.load(str(toml))
    z = load_trials(run_dir)  # a finished run's trials.npz or a stopped run's finished trials
    n = z["state"].shape[0]
    if not 1 <= trial <= n:
        raise JetracerError(f"{run_dir} has trials 1..{n}, not {trial}; pick one of them")
    pose = z["state"][trial - 1]
    key = "extra_applied_input" if "extra_applied_input" in z else "input"
    command = z[key][trial - 1]
    v0 = w0 = 0.0
    if s.plant.start == "rolling":
        ref = with_run_up(build_reference(s.reference), s.reference.run_up)
        start = ref.sample(np.array([0.0]))
        v0, w0 = float(start.speed[0]), float(start.omega[0])
    dt = float(s.plant.control_period)
    return identify(pose, command, dt, s.vehicle.wheelbase, v0, w0), dt


def main(args: argparse.Namespace) -> int:
    from sim.rundir import json_ready

    ident, dt = identify_run(args.run_dir, args.trial)
    if args.json:
        print(json.dumps(json_ready({"trial": args.trial, **ident.to_dict()}), indent=1))
        return 0
    m, se = ident.model, ident.stderr

    def pm(name: str, value: float, scale: float, unit: str) -> str:
        err = se[name]
        tail = "at its bound" if math.isnan(err) else f"+- {scale * err:.2g}"
        return f"  {name:<10} {scale * value:10.4g} {unit:<3} {tail}"

    lines = [
        f"lag model of trial {args.trial} ({ident.n_periods} periods of {1e3 * dt:g} ms):",
        pm("tau_v", m.tau_v, 1e3, "ms"),
        pm("delay_v", m.delay_v, 1e3, "ms"),
        pm("tau_delta", m.tau_delta, 1e3, "ms"),
        pm("yaw_gain", m.yaw_gain, 1.0, ""),
        f"  wheelbase  {m.wheelbase:10.4g} m   (the scenario's)",
        f"fit residual: speed {ident.speed_residual:.3g} m/s, yaw rate "
        f"{ident.yaw_residual:.3g} rad/s (RMS per period)",
        f"open-loop prediction error: {ident.prediction_error:.3g} m RMS "
        f"(kinematic bicycle: {ident.kinematic_prediction_error:.3g} m)",
    ]
    print("\n".join(lines))
    return 0
