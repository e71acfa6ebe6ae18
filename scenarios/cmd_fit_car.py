"""`jetracer-ilc fit-car LOG.csv --schedule S.csv [...] --out mycar.toml`: a twin of a
logged car (sim/lab/fit_car.py)."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit-car",
        help="fit the MuJoCo car's parameters to logged trials and write a car file",
        description="Fit the MuJoCo car's physical parameters (motor_kv, servo_damping, "
        "steering_trim, tyre_friction; chassis_mass and servo_kp held, the poses see only "
        "their ratios to motor_kv and servo_damping) to camera logs (t, x, y, theta) of "
        "schedules played open loop from rest: least squares on the logged poses against the "
        "MuJoCo car's under the same schedules. A parameter the logs do not resolve (standard "
        "error over 25 %% of its value, the trim's over 5 mrad, or correlation over 0.99) is "
        "held at the model's value and said so. Prints each with its standard error, the "
        "residuals and the prediction error on a held-out trial; writes the car file (the "
        'plant.car keys) that any scenario takes with --set plant.car="FILE".',
    )
    p.add_argument("logs", type=Path, nargs="+", metavar="LOG", help="camera log CSV of a trial")
    p.add_argument(
        "--schedule",
        type=Path,
        action="append",
        default=[],
        required=True,
        help="the schedule the preceding LOG played (one per LOG, in order)",
    )
    p.add_argument(
        "--scenario",
        default="ellipse_robot",
        help="built-in name or .toml of the car to fit (its model and car keys are the start; "
        "default %(default)s)",
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (as for run)")  # fmt: skip
    p.add_argument("--holdout", type=Path, help="a log left out of the fit, to predict")
    p.add_argument("--holdout-schedule", type=Path, help="the schedule the --holdout log played")
    p.add_argument(
        "--max-gap",
        type=float,
        default=0.3,
        help="s, longest run of dropped frames a log may have (default %(default)s)",
    )
    p.add_argument(
        "--target",
        action="append",
        default=[],
        metavar="KEY=SE",
        help="a standard error to reach for a fitted key (e.g. steering_trim=0.001): the "
        "report says how many logged seconds of logs like these reach it (s.e. ~ T^-1/2); "
        "default per key: the s.e. at which it alone moves the logged poses 1 cm RMS",
    )
    p.add_argument("--out", type=Path, required=True, help="car file to write (TOML)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.set_defaults(func=main)
    _intermix(p)


def _intermix(p: argparse.ArgumentParser) -> None:
    """LOG --schedule S LOG2 --schedule S2: positionals between options (argparse's
    intermixed parsing, which itself calls parse_known_args: the guard lets it)."""
    base = type(p)

    class Intermixed(base):  # type: ignore[misc, valid-type]
        _inside = False

        def parse_known_args(self, args=None, namespace=None):
            if self._inside:
                return super().parse_known_args(args, namespace)
            self._inside = True
            try:
                return self.parse_known_intermixed_args(args, namespace)
            finally:
                self._inside = False

    p.__class__ = Intermixed


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and a.samefile(b))
    except OSError:
        return False


def main(args: argparse.Namespace) -> int:
    from ilc.errors import JetracerError
    from sim.lab.fit_car import car_toml, fit_car, load_trial, parse_targets, summary_lines
    from sim.run.rundir import atomic_write
    from sim.scenario import config

    if len(args.schedule) != len(args.logs):
        raise JetracerError(
            f"fit-car got {len(args.logs)} logs and {len(args.schedule)} --schedule: give "
            "each LOG its schedule (LOG --schedule S.csv, repeated)"
        )
    if (args.holdout is None) != (args.holdout_schedule is None):
        raise JetracerError("--holdout and --holdout-schedule go together: give both or neither")
    targets = parse_targets(args.target)
    out: Path = args.out
    inputs = [*args.logs, *args.schedule]
    if args.holdout is not None:
        inputs += [args.holdout, args.holdout_schedule]
    if Path(args.scenario).suffix == ".toml":
        inputs.append(Path(args.scenario))
    for path in inputs:
        if _same(out, path):
            raise JetracerError(f"--out {out} is an input ({path}); give another file name")
    if out.suffix != ".toml":
        raise JetracerError(f"--out {out}: a car file is TOML; give a name ending in .toml")
    if out.is_dir():
        raise JetracerError(f"--out {out} is a directory; give a file name")
    if out.exists() and not args.force:
        raise JetracerError(f"--out {out} exists; --force replaces it")
    if not out.parent.is_dir():
        raise JetracerError(f"--out {out}: folder {out.parent} does not exist")
    if not os.access(out.parent, os.W_OK | os.X_OK):
        raise JetracerError(
            f"--out {out}: cannot write into {out.parent} (read-only or no permission)"
        )
    overrides = dict(config.parse_assignment(a) for a in args.set)
    scenario = config.load(args.scenario, overrides)
    from sim.robots import kinds_where, robot

    if not robot(scenario.plant.kind).fitted:  # sim/robots: the car fit-car fits
        raise JetracerError(
            f"scenario {scenario.name} runs the {scenario.plant.kind} plant: the twin is the "
            "MuJoCo car; give a MuJoCo scenario (e.g. ellipse_robot) or --set plant.kind="
            + kinds_where(lambda r: r.fitted, quote=False)
        )
    period, L = float(scenario.plant.control_period), scenario.vehicle.wheelbase
    gap = args.max_gap
    pairs = zip(args.logs, args.schedule, strict=True)
    trials = [load_trial(lg, s, period, L, gap) for lg, s in pairs]
    holdout = None
    if args.holdout is not None:
        holdout = load_trial(args.holdout, args.holdout_schedule, period, L, gap)
    result = fit_car(scenario, trials, holdout, targets=targets)
    command = "jetracer-ilc fit-car " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    atomic_write(out, lambda fh: fh.write(car_toml(result, command)))
    print("\n".join(summary_lines(result)))
    from sim.lab.steering_speed import report_lines, speed_dependence

    steering = report_lines(speed_dependence([*trials, *([holdout] if holdout else [])], L))
    if steering:
        print("\n".join(steering))
    print(f'-> {out} (use: --set plant.car="{out}")')
    return 0
