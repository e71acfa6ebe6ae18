"""`jetracer-ilc validate-model`: the MuJoCo JetRacer against the kinematic bicycle."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate-model",
        help="check the MuJoCo model against the kinematic bicycle",
        description="Drive the MuJoCo JetRacer in steady-state circles over a grid of speed, "
        "steering angle and floor friction, and one straight-line speed step; compare the "
        "turning radius, yaw rate and sideslip with the kinematic bicycle (eq. 23-24). "
        "With --tyre also the Dugoff tyre-force car (sim/robots/jetracer/tyre.py) in steady "
        "circles against the linear single-track model (yaw rate, sideslip, saturation). "
        "Exit code 1 when a target is missed.",
    )
    p.add_argument(
        "--plant",
        default=None,
        metavar="KIND",
        help="the full-dynamics robot to check (a plant.kind of sim/robots with full "
        "dynamics; default the MuJoCo car): the differential drive, diffdrive, is checked "
        "against the unicycle (turning in place, circles over speed and yaw rate, a speed step)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument(
        "--out", type=Path, help="write validate_model.png and validate_model.json into DIR"
    )
    p.add_argument("--model", type=Path, help="MJCF file (default sim/models/jetracer.xml)")
    p.add_argument(
        "--car",
        metavar="CAR.toml",
        help="the car's physical parameters: a car file of plant.car keys (docs/scenarios.md)",
    )
    p.add_argument(
        "--set",
        dest="car_set",
        action="append",
        default=[],
        metavar="plant.car.KEY=VALUE",
        help="one car key (repeatable; after --car), e.g. --set plant.car.chassis_mass=1.35",
    )
    p.add_argument(
        "--tyre",
        action="store_true",
        help="also validate the dugoff tyre model (default [tyre] parameters) against the "
        "linear single-track model; adds validate_tyre.png and the JSON key tyre_understeer",
    )
    p.set_defaults(func=main)


def _fmt(x: float, spec: str) -> str:
    return "nan" if not math.isfinite(x) else format(x, spec)


def _print_tyre(result) -> None:
    st = result.single_track
    print(
        f"tyre model {result.tyre.model}: single-track m = {st.mass:.3f} kg, l_f = "
        f"{st.l_f:.3f} m, l_r = {st.l_r:.3f} m, C_f = {st.c_front:g}, C_r = {st.c_rear:g} "
        f"N/rad per axle, K_us = {st.understeer_gradient:.4f} s^2/m, drive yaw damping "
        f"{st.yaw_damping(1.0):.4f} N m s/rad at 1 m/s"
    )
    print(
        f"{'v':>5} {'delta':>5} {'mu':>4}  {'a_y/mug':>7} {'r':>7} {'r_st':>7} {'err%':>7} "
        f"{'r_text':>7} {'beta':>7} {'beta_st':>7} {'use':>5}  note"
    )
    for c in result.tyre_circles:
        k = c.circle
        note = k.failed or ("" if c.steady else "not steady")
        print(
            f"{k.v:5.2f} {k.delta:5.2f} {k.mu:4.2f}  {_fmt(c.lateral_accel_mu_g, '7.3f')} "
            f"{_fmt(k.yaw_rate, '7.4f')} {c.yaw_rate_single_track:7.4f} "
            f"{_fmt(100 * c.yaw_rate_error, '+7.2f')} {c.yaw_rate_textbook:7.4f} "
            f"{_fmt(k.sideslip_deg, '7.3f')} {c.sideslip_single_track_deg:7.3f} "
            f"{_fmt(c.grip_use, '5.2f')}  {note}"
        )


def _robot(kind: str):
    """The registry's entry of --plant KIND: a full-dynamics robot."""
    from ilc.errors import JetracerError
    from sim.robots import kinds_where, robot

    entry = robot(kind)
    if not entry.dynamics:
        raise JetracerError(
            f"validate-model --plant {kind}: it checks a full-dynamics robot against its "
            f"kinematic model; use {kinds_where(lambda r: r.dynamics, quote=False)}"
        )
    return entry


def _validate_robot(args: argparse.Namespace, entry) -> int:
    """validate-model of a robot with its own check (Robot.validation): its report, JSON
    and exit code 1 when a target is missed. --car, --set and --tyre are the car's."""
    import importlib

    from ilc.errors import JetracerError

    given = [
        o for o, v in (("--car", args.car), ("--set", args.car_set), ("--tyre", args.tyre)) if v
    ]
    if given:
        raise JetracerError(
            f"validate-model {' '.join(given)} applies to the car; --plant {entry.kind} takes "
            "--model, --json and --out"
        )
    module, _, name = entry.validation.partition(":")
    model = None if args.model is None else str(args.model)
    lines, doc, passed = getattr(importlib.import_module(module), name)(model)
    doc = {"plant": entry.kind, **doc}
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "validate_model.json").write_text(json.dumps(doc, indent=1) + "\n")
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        print("\n".join(lines))
    return 0 if passed else 1


def _car(path: str | None, sets: list[str]):
    """The CarParams of --car and --set plant.car.KEY=VALUE (checked as a scenario's)."""
    from ilc.errors import JetracerError
    from sim.scenario import config

    if path is None and not sets:
        return None
    table = dict(config.read_car_file(path)) if path is not None else {}
    for text in sets:
        key, value = config.parse_assignment(text)
        if not key.startswith("plant.car.") or key.count(".") != 2:
            raise JetracerError(f"validate-model --set takes plant.car.KEY=VALUE, got '{text}'")
        table[key.removeprefix("plant.car.")] = value
    return config.parse({"plant": {"kind": "mujoco", "car": table}}, "validate-model").plant.car


def main(args: argparse.Namespace) -> int:
    from sim.robots.params import PlantParams, TyreParams
    from sim.run.progress import Progress
    from sim.validation.validate import validate_model, validation_steps

    if args.out is not None:
        from scenarios.guard import check_creatable

        check_creatable(args.out)  # before the computation, not after it (/proc included)
    if args.plant is not None:
        entry = _robot(args.plant)
        if entry.validation:  # a robot with its own check (sim.robots.Robot.validation)
            return _validate_robot(args, entry)
    model = None if args.model is None else str(args.model)
    params = PlantParams(kind="mujoco", model=model, car=_car(args.car, args.car_set))
    tyre = TyreParams(model="dugoff") if args.tyre else None
    progress = Progress("validate-model", validation_steps(tyre=tyre))
    result = validate_model(params=params, tyre=tyre, progress=progress.step)
    doc = result.to_json()
    figures = []
    if args.out is not None:
        from sim.figures.validate import plot_tyre_validation, plot_validation

        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "validate_model.json").write_text(json.dumps(doc, indent=1) + "\n")
        figures.append(plot_validation(result, args.out / "validate_model.png"))
        if result.tyre_circles:
            from sim.validation.validate import TyreGrid

            figures.append(plot_tyre_validation(result, args.out / "validate_tyre.png", TyreGrid()))
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(
            f"{'v':>5} {'delta':>5} {'mu':>4}  {'R':>7} {'R_kin':>7} {'err%':>8} "
            f"{'yaw/kin':>7} {'speed':>6} {'beta':>6} {'beta_kin':>8}  note"
        )
        for c in result.circles:
            note = c.failed or ("slides" if c.grip_use >= 1 else "")
            print(
                f"{c.v:5.2f} {c.delta:5.2f} {c.mu:4.2f}  {_fmt(c.radius, '7.3f')} "
                f"{c.radius_kinematic:7.3f} {_fmt(100 * c.radius_error, '+8.2f')} "
                f"{_fmt(c.yaw_rate_ratio, '7.3f')} {_fmt(c.speed, '6.3f')} "
                f"{_fmt(c.sideslip_deg, '6.2f')} {c.sideslip_kinematic_deg:8.2f}  {note}"
            )
        s = result.speed_step
        print(
            f"speed step to {s.v_cmd:g} m/s: rise time {s.rise_time:.3f} s (10-90 %), steady "
            f"{s.steady_speed:.3f} m/s ({100 * s.steady_speed / s.v_cmd:.1f} % of command), "
            f"overshoot {100 * s.overshoot:.2f} %"
        )
        lag = result.lags
        print(
            f"lags of this car: speed tau {1e3 * lag.tau_v:.0f} ms (predicted (M r^2 + I_spin) "
            f"/ (2 kv) = {1e3 * lag.tau_v_predicted:.0f} ms), speed gain {lag.speed_gain:.3f}; "
            f"steering tau {1e3 * lag.tau_delta:.1f} ms (damping / kp = "
            f"{1e3 * lag.tau_delta_predicted:.1f} ms), trim {lag.trim:+.4f} rad"
        )
        if result.tyre_circles:
            _print_tyre(result)
        for t in result.targets:
            print(f"{'PASS' if t.passed else 'FAIL'}: {t.name}: {t.detail}")
        for figure in figures:
            print(f"figure: {figure}")
    return 0 if all(t.passed for t in result.targets) else 1
