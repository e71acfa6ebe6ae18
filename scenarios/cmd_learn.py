"""`jetracer-ilc learn SCENARIO --trial LOG.csv --out NEXT.csv`: the real robot in the loop."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "learn",
        help="learn the robot's next schedule from a logged trial (the real-robot loop)",
        description="One turn of the learning loop with the real robot (docs/robot_loop.md). "
        "Without --trial: write trial 1's schedule and start a state file. With --trial: read "
        "the logged trial (CSV with columns t, x, y, theta at the camera's rate, t = 0 when the "
        "schedule starts), run one update of the scenario's law and write the next schedule "
        "in export's format (t, v, delta, delta_left, delta_right, wheel_speed at "
        "plant.control_period, clipped to the car's limits; on the diffdrive t, v, omega, "
        "wheel_left, wheel_right, both wheels scaled into the motors' range).",
    )
    p.add_argument("scenario", help="built-in name or path to a .toml scenario")
    p.add_argument("--trial", type=Path, metavar="LOG.csv", help="the logged trial")
    p.add_argument(
        "--schedule",
        type=Path,
        metavar="SCHEDULE.csv",
        help="the schedule that was played (checked against the state file; without a "
        "state file it is the input the law learns from)",
    )
    p.add_argument("--out", type=Path, required=True, metavar="NEXT.csv", help="next schedule")
    p.add_argument(
        "--state",
        type=Path,
        metavar="STATE.npz",
        help="what the law keeps between trials (default: learn_state.npz beside --out)",
    )
    p.add_argument(
        "--max-gap",
        type=float,
        default=None,
        metavar="S",
        help="longest gap between logged frames, s (default 0.3)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key (as for run; the state file remembers the result)",
    )
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from sim.lab.robot_loop import MAX_GAP, learn_scenario
    from sim.scenario import config

    scenario = config.load(args.scenario, dict(config.parse_assignment(a) for a in args.set))
    res = learn_scenario(
        scenario,
        args.out,
        trial_log=args.trial,
        played=args.schedule,
        state_path=args.state,
        max_gap=MAX_GAP if args.max_gap is None else args.max_gap,
    )
    head = (
        "start"
        if not res.metrics
        else (
            f"trial {res.learned_from}: rms_error {res.metrics['rms_error']:.3e}, "
            f"rms_position_error {res.metrics['rms_position_error']:.3e} m"
        )
    )
    settled = f"; {res.settled}" if res.settled else ""
    print(
        f"{head} -> {res.out}: schedule of trial {res.next_trial} "
        f"({res.saturated} of {res.samples} samples clipped to the limits); state {res.state}"
        f"{settled}"
    )
    return 0
