"""`jetracer-ilc replay SCHEDULE.csv --plant mujoco`: play an external schedule open loop."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="play a schedule CSV open loop on a plant and write a run directory",
        description="Play a schedule (export's or learn's CSV: columns t, v, delta; each value "
        "held until the next) open loop on the plant for one trial, measured against the "
        "scenario's reference, and write a run directory as `run` does. A schedule with a "
        "row outside the car's limits (speed in [0, vehicle.speed_max], |delta| <= "
        "vehicle.steering_limit_deg) is refused, or with --clip played clipped to them. On "
        "the diffdrive the schedule is the robot's (t, v, omega, wheel_left, wheel_right) "
        "and its limit each wheel's top speed.",
    )
    p.add_argument("schedule", type=Path, help="schedule CSV (t, v, delta, ...)")
    p.add_argument(
        "--scenario",
        default="ellipse_robot",
        help="built-in name or .toml giving the reference, the car and the plant settings "
        "(default %(default)s)",
    )
    from sim.robots import kinds  # the registry: data only, no numerics

    p.add_argument("--plant", choices=kinds(), help="override plant.kind")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (as for run)")  # fmt: skip
    p.add_argument(
        "--trial",
        type=int,
        default=1,
        metavar="K",
        help="play the floor friction of trial K of the scenario (its plant.friction_random "
        "draw or plant.friction_per_trial entry), e.g. the trial the schedule was exported "
        "from (default 1)",
    )
    p.add_argument(
        "--clip",
        action="store_true",
        help="clip rows outside the car's limits to them (and say how much) instead of "
        "refusing the schedule",
    )
    p.add_argument(
        "--log",
        type=Path,
        metavar="LOG.csv",
        help="also write the trial's camera log alone, as a lab's tracker writes it (t, x, "
        "y, theta wrapped): one row per frame that arrived, at its capture time, through "
        "the scenario's [measurement] (noise, lost frames); without a camera, the pose at "
        "every control sample. The file `learn --trial` reads",
    )
    p.add_argument(
        "--out", type=Path, help="run directory (default runs/replay-<schedule>-<plant>)"
    )
    p.add_argument("--force", action="store_true", help="replace an earlier run in --out")
    p.add_argument("--no-recording", action="store_true", help="do not write recording.rrd")
    p.add_argument("--no-figures", action="store_true", help="do not render figures")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    import contextlib
    import dataclasses
    import sys

    import numpy as np

    from scenarios.guard import check_creatable, check_not_inside
    from sim.lab.robot_loop import (
        check_car_schedule,
        played_input,
        replay_overrides,
        wheels_of,
        with_schedule,
    )
    from sim.run.rundir import check_out_dir
    from sim.run.runner import execute, prepare
    from sim.run.schedule import load_schedule
    from sim.scenario import config

    overrides = dict(config.parse_assignment(a) for a in args.set)
    if args.plant:
        overrides["plant.kind"] = args.plant
    overrides.update(replay_overrides())
    scenario, mu = trial_friction(config.load(args.scenario, overrides), args.trial)
    check_car_schedule(scenario, "replay")  # before anything is written
    out = args.out or Path("runs") / f"replay-{args.schedule.stem}-{scenario.plant.kind}"
    check_out_dir(out, args.force)
    check_creatable(out)
    check_not_inside(out, [args.schedule], "the schedule")
    if args.log is not None:
        check_log_path(args.log, args.schedule, out, args.force)
    wheels = wheels_of(scenario)  # a differential-drive robot's wheel-speed schedule
    sched = load_schedule(args.schedule, wheels)
    if wheels is None:
        sched, clipped = within_limits(sched, scenario.vehicle, args)
    else:
        sched, clipped = within_wheel_limits(sched, args)
    prep = prepare(scenario)
    # the file as written (its name and hash for the summary); a clipped one is played
    # instead, so the file's own values may overflow on the way (v tan(delta) / L)
    with np.errstate(over="ignore", invalid="ignore") if clipped else contextlib.nullcontext():
        prep, extra = with_schedule(prep, args.schedule)
    extra["replayed_trial"] = args.trial
    if clipped is not None:
        u = played_input(sched, prep.samples.time, prep.vehicle.wheelbase, str(args.schedule))
        prep = dataclasses.replace(prep, first_input=u)
        extra["replay_clipped"] = clipped
        if wheels is not None:
            what = f"wheel speed by up to {clipped['max_wheel_excess']:.4g} rad/s"
        else:
            what = (
                f"speed by up to {clipped['max_speed_excess']:.4g} m/s, steering by up to "
                f"{clipped['max_steering_excess_deg']:.4g} deg"
            )
        limits = "the car's limits" if wheels is None else "the robot's limits"
        sys.stderr.write(
            f"replay: clipped {clipped['rows']} of {clipped['of']} rows of {args.schedule} to "
            f"{limits} ({what})\n"
        )
    summary = execute(
        prep,
        out,
        recording=not args.no_recording,
        figures=not args.no_figures,
        extra=extra,
        force=args.force,
    )
    m = summary["trials"][-1]
    if args.log is not None:
        write_tracker_log(out, args.log, scenario)
    failed = f" FAILED: {m['failed']}" if m.get("failed") else ""
    floor = f" (floor mu {mu:.4g}, trial {args.trial}'s)" if mu is not None else ""
    print(
        f"replayed {args.schedule} on {scenario.plant.kind}{floor}: rms_error "
        f"{m['rms_error']:.3e}, rms_position_error {m['rms_position_error']:.3e} m{failed} "
        f"-> {out}"
    )
    return 0


def check_log_path(log: Path, schedule: Path, out: Path, force: bool) -> None:
    """Refuse a --log that would overwrite the schedule or an earlier log (without
    --force), lie inside the run directory (which --force empties) or in a missing folder."""
    from ilc.errors import JetracerError

    log = Path(log)
    if log.resolve() == Path(schedule).resolve():
        raise JetracerError(f"--log {log} is the schedule being replayed; choose another file")
    if log.is_dir():
        raise JetracerError(f"--log {log} is a folder; give the CSV file to write")
    if not log.parent.is_dir():
        raise JetracerError(f"folder of --log {log.parent} does not exist")
    if log.exists() and not force:
        raise JetracerError(f"--log {log} exists; pass --force to replace it, or another name")
    resolved, run = log.resolve(), Path(out).resolve()
    if run in resolved.parents:
        raise JetracerError(
            f"--log {log} lies inside the run directory {out}; write it next to it instead"
        )


def write_tracker_log(out: Path, log: Path, scenario) -> None:
    """The replayed trial's camera log (sim.lab.robot_loop.tracker_log) at `log`, read back from
    the run directory `out`."""
    from sim.api import read_run
    from sim.lab.robot_loop import tracker_log, write_log

    data = read_run(out)
    extras = {k: v[-1] for k, v in data.extras.items()}
    period = scenario.measurement.period if scenario.measurement.enabled else None
    t, pose = tracker_log(data.time, data.state[-1], extras, period)
    write_log(log, t, pose)


def trial_friction(scenario, trial: int):
    """(scenario, mu): the replay's one-trial scenario playing the floor friction of trial
    `trial` of the scenario, mu; where the friction does not vary per trial, the scenario
    itself and None. The draw is sim.run.build's own (plant_params: U(low, high) from
    default_rng(seed), one per trial in trial order), so trial K's mu is the one a run of
    the scenario gave its trial K; the replay's scenario states it as friction_per_trial =
    [mu] (summary.json, scenario.toml)."""
    import copy
    import dataclasses

    from ilc.errors import JetracerError
    from ilc.fields import bound_of
    from sim.run import build
    from sim.scenario import config

    b = bound_of(config.ILCConfig, "trials")  # a run has at most that many trials
    if not b.lo <= trial <= b.hi:
        raise JetracerError(
            f"--trial must lie in {b.lo:g}..{b.hi:g} (a trial of the scenario), got {trial}"
        )
    plant = scenario.plant
    if plant.friction_random is None and plant.friction_per_trial is None:
        return scenario, None
    drawn = build.plant_params(
        dataclasses.replace(scenario, ilc=dataclasses.replace(scenario.ilc, trials=trial))
    )
    mu = float(drawn.friction_for_trial(trial))
    user = copy.deepcopy(scenario.user)
    table = user.setdefault("plant", {})
    table.pop("friction_random", None)
    table["friction_per_trial"] = [mu]
    return config.parse(user, scenario.source, scenario.base_dir), mu


def within_limits(sched, vehicle, args):
    """(schedule to play, what clipping did or None). A row outside the car's limits
    (sim.robots.vehicle.VehicleParams: v in [v_min, v_max], |delta| <= delta_max, with export's
    LIMIT_SLACK) is refused in one line naming the row, its value and the limit; with
    args.clip every such row is clipped to the limits instead."""
    import numpy as np

    from ilc.errors import JetracerError
    from sim.run.schedule import LIMIT_SLACK, Schedule

    v, d = sched.v, sched.delta
    deg = np.errstate(over="ignore")  # 1e307 rad is inf deg, said as such
    fast = v > vehicle.v_max + LIMIT_SLACK
    slow = v < vehicle.v_min - LIMIT_SLACK
    steer = np.abs(d) > vehicle.delta_max + LIMIT_SLACK
    bad = fast | slow | steer
    if not bad.any():
        return sched, None
    n, rows = int(bad.sum()), len(v)
    if not args.clip:
        i = int(np.argmax(bad))
        if fast[i]:
            what = f"v = {v[i]:.6g} m/s above vehicle.speed_max {vehicle.speed_max:g} m/s"
        elif slow[i]:
            what = f"v = {v[i]:.6g} m/s below {vehicle.v_min:g} m/s (the car does not reverse)"
        else:
            with deg:
                in_deg = np.rad2deg(d[i])
            what = (
                f"delta = {d[i]:.6g} rad ({in_deg:.4g} deg) beyond "
                f"vehicle.steering_limit_deg {vehicle.steering_limit_deg:g} deg"
            )
        raise JetracerError(
            f"schedule {args.schedule}: {n} of {rows} rows outside the car's limits; first "
            f"row {i + 1} (t = {sched.time[i]:.6g} s): {what}. Fix the schedule, or pass "
            "--clip to play it clipped to the limits"
        )
    v_c = np.clip(v, vehicle.v_min, vehicle.v_max)
    d_c = np.clip(d, -vehicle.delta_max, vehicle.delta_max)
    with deg:
        steer_excess = float(np.rad2deg(np.max(np.abs(d - d_c))))
    clipped = {
        "rows": n,
        "of": rows,
        "max_speed_excess": float(np.max(np.abs(v - v_c))),
        "max_steering_excess_deg": steer_excess,
    }
    return Schedule(sched.time, v_c, d_c), clipped


def within_wheel_limits(sched, args):
    """within_limits for a differential-drive robot's schedule (sim.run.schedule.WheelSchedule):
    a row whose wheel speeds leave the motors' range (export's LIMIT_SLACK) is refused in
    one line; with args.clip every such row is scaled into it as the robot's input map
    does (both wheels together, the curvature kept)."""
    import numpy as np

    from ilc.errors import JetracerError
    from sim.run.schedule import LIMIT_SLACK, wheel_schedule

    w_max = sched.wheels[2]
    peak = sched.peak_wheel_speed()
    bad = peak > w_max * (1 + LIMIT_SLACK)
    if not bad.any():
        return sched, None
    n, rows = int(bad.sum()), len(peak)
    if not args.clip:
        i = int(np.argmax(bad))
        raise JetracerError(
            f"schedule {args.schedule}: {n} of {rows} rows outside the robot's limits; first "
            f"row {i + 1} (t = {sched.time[i]:.6g} s): a wheel at {peak[i]:.6g} rad/s beyond "
            f"the motors' {w_max:g} rad/s. Fix the schedule, or pass --clip to play it "
            "clipped to the limits"
        )
    clipped = {"rows": n, "of": rows, "max_wheel_excess": float(np.max(peak - w_max))}
    return wheel_schedule(sched.time, sched.inputs(), sched.wheels), clipped
