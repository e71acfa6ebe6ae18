"""Wall time of one kinematic ILC trial (issue 3): T = 2 pi s at a 20 ms control period.

Target: fixed-step mode well under 20 ms per trial. Prints the median over repetitions of a
trial driven by the paper's law (4 sectors) after one learning update, and RK45 for scale.
Run: python bench/bench_kinematic.py
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from ilc.paper import paper_quadrant_gains
from ilc.update import DLRPLaw, FeedforwardController, GainSchedule
from sim.robots.kinematic import KinematicPlant
from sim.robots.params import PlantParams
from sim.run.experiment import run_trial
from sim.scenario.references import ellipse, time_grid


def main(reps: int = 50) -> None:
    ref = ellipse()
    t = time_grid(ref.duration, 0.02)
    r = ref.sample(t)
    law = DLRPLaw(GainSchedule(*paper_quadrant_gains()))
    u1 = np.ones((len(t), 2))
    for integrator, n in (("fixed", reps), ("rk45", max(3, reps // 10))):
        plant = KinematicPlant(params=PlantParams(integrator=integrator))
        first = run_trial(
            plant,
            law.controller(run_trial(plant, FeedforwardController(t, u1), t, r.state), r.state),
            t,
            r.state,
        )
        controller = law.controller(first, r.state)
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            run_trial(plant, controller, t, r.state)
            times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        print(
            f"{integrator:5s}: one trial of {len(t)} samples (T = 2 pi s, 20 ms): "
            f"median {1e3 * med:.2f} ms over {n} runs "
            f"({1e6 * med / len(t):.1f} us per control period)"
        )


if __name__ == "__main__":
    main()
