"""What the open-loop schedule drops: a scenario's law in the loop against its feedforward
part (sim.lab.robot_loop.FeedforwardPart: what `jetracer-ilc learn` does with the robot, the
schedule played open loop), trial by trial, on the scenario's own plant.

    python bench/feedforward_part.py ellipse_robot --trials 20 [--set KEY=VALUE ...]

Prints the RMS position error (cm) per trial of each and the ratio; no timing.
"""

from __future__ import annotations

import argparse

import numpy as np

from sim.lab.robot_loop import FeedforwardPart
from sim.run.experiment import run_experiment
from sim.run.runner import prepare
from sim.scenario import config


def position_errors(scenario, feedforward: bool) -> tuple[np.ndarray, str]:
    prep = prepare(scenario)
    law = FeedforwardPart(prep.law, prep.vehicle) if feedforward else prep.law
    ref = prep.samples
    res = run_experiment(
        prep.plant, law, ref.time, ref.state, prep.first_input, scenario.ilc.trials,
        tolerance=scenario.ilc.tolerance,
    )  # fmt: skip
    return np.array([m["rms_position_error"] for m in res.metrics]), res.status


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario")
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args()
    over = dict(config.parse_assignment(a) for a in args.set)
    scenario = config.load(args.scenario, {**over, "ilc.trials": args.trials})
    loop, s_loop = position_errors(scenario, feedforward=False)
    ff, s_ff = position_errors(scenario, feedforward=True)
    print(f"{args.scenario}, law {scenario.ilc.law}, {args.trials} trials; RMS position error, cm")
    print("trial  in the loop  feedforward part  ratio")
    for k, (a, b) in enumerate(zip(loop, ff, strict=True), 1):
        print(f"{k:5d}  {100 * a:11.3f}  {100 * b:16.3f}  {b / a:5.2f}")
    print(f"status: in the loop {s_loop}, feedforward part {s_ff}")


if __name__ == "__main__":
    main()
