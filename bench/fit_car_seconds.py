"""How many logged seconds each parameter of `fit-car` needs for a stated uncertainty
(docs/robot_loop.md, "Seconds of logs per parameter").

A stand-in car (the MuJoCo car with a 0.02 rad steering trim, motor_kv -13 %, chassis +35 %:
issue 24's car) plays schedules from rest, logged through the camera of [measurement] keys
(2 mm / 0.01 rad of noise, 5 % of the frames lost, theta wrapped; sim.lab.fit_car.camera_log,
each log its own noise). `fit_car` fits each set of logs; its standard errors are set
against the logged seconds T, and log(s.e.) = c - b log(T) fitted by least squares per
parameter. Two ways of logging more seconds:

  cut       one log of ellipse_robot's first schedule (learn's trial 1: v = omega = 0.224,
            a 1 m circle at 0.22 m/s; 28 s) cut to 5, 10, 20, 28 s: a longer log of the
            same trial;
  repeated  the same schedules logged again (1, 2, 4 logs): that first schedule (28, 56,
            112 s) and the four calibrate schedules (33, 66, 132 s).

Theory (a least-squares fit, residuals weakly correlated): var = s^2 / sum_t j(t)^2, j(t)
the pose's sensitivity to the parameter at frame t (net of the other parameters). Repeated
logs add the same sum again: s.e. ~ T^-1/2 whatever j (b = 1/2; correlated residuals widen
s.e. by a constant factor, Newey-West, not its exponent). A longer log adds j(t) at later
t: b = a + 1/2 where j(t) ~ t^a; a = 0 for a parameter whose pose offset settles, larger
for the trim, whose heading drift grows as t (a = 1 for the heading, b = 3/2) and whose
position offset grows as t^2 while the arc is short against the circle (b = 5/2 on a
straight line).

Each row also gives the Newey-West s.e. over the report's (sim.lab.fit_car.newey_west_cov) and
the fitted trim's distance from the stand-in's 0.02 rad in either s.e.

Run: python bench/fit_car_seconds.py [--quick]   (3-4 minutes on one core; --quick:
the cut family and the ellipse repeats 1, 2 only, about 1 minute)
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

from sim.lab.calibration import calibration_runs
from sim.lab.fit_car import (
    FD_STEP,
    FITTED,
    SECONDS_EXPONENT,
    LoggedTrial,
    camera_log,
    fit_car,
    noise_stderr,
    truncated,
)
from sim.lab.robot_loop import learn_scenario, played_input
from sim.run.schedule import load_schedule
from sim.scenario import config
from sim.scenario.references import build_reference, with_run_up

#: issue 24's stand-in car: trim 0.02 rad, motor_kv -13 % (model 0.003), chassis +35 %
STAND_IN = {
    "plant.car.steering_trim": 0.02,
    "plant.car.motor_kv": 0.87 * 0.003,
    "plant.car.chassis_mass": 1.35,
}
#: the camera: 2 mm / 0.01 rad, 5 % of frames lost, frames every control period, stamped
#: with their capture time
CAMERA = {
    "measurement.enabled": True,
    "measurement.noise_xy": 0.002,
    "measurement.noise_theta": 0.01,
    "measurement.drop_rate": 0.05,
    "measurement.latency": 0.0,
}
CUTS = (5.0, 10.0, 20.0, 28.0)  # s, the ellipse trial cut
#: stated uncertainties (standard errors, the keys' units): motor_kv ~1 % and ~0.1 % of
#: its fitted 0.0021, servo_damping 10 % and 1 % of 0.032, the trim 0.1 and 0.01 mrad,
#: the grip 5 % and 1 %
TARGETS = {
    "motor_kv": (2e-5, 2e-6),
    "servo_damping": (3e-3, 3e-4),
    "steering_trim": (1e-4, 1e-5),
    "tyre_friction": (0.05, 0.01),
}
REPEATS = (1, 2, 4)


def logged(stand_in, sched_path: Path, start, period: float, wheelbase: float, k: int):
    """Log k (its own camera noise) of the schedule file played on the stand-in car."""
    s = load_schedule(sched_path)
    n = round((float(s.time[-1]) + float(s.time[-1] - s.time[-2])) / period)
    time = period * np.arange(n + 1)
    u = played_input(s, time, wheelbase, str(sched_path))
    t, pose = camera_log(stand_in, time, u, start, trial=k)
    pose = pose.copy()
    pose[:, 2] = np.unwrap(pose[:, 2])
    return LoggedTrial(Path(f"log{k}"), sched_path, t, pose, time, u)


def slope(seconds: list[float], se: list[float]) -> float:
    """b of s.e. = C T^-b, least squares on the logs (nan with fewer than 2 points)."""
    ok = [(t, e) for t, e in zip(seconds, se, strict=True) if math.isfinite(e)]
    if len(ok) < 2:
        return math.nan
    x, y = np.log([t for t, _ in ok]), np.log([e for _, e in ok])
    return float(-np.polyfit(x, y, 1)[0])


def study(
    name: str, sets: list[list[LoggedTrial]], scenario, repeated: bool = False, fits=None
) -> dict[str, float]:
    """Fit each set, print s.e. against the logged seconds and the exponent b; for
    repeated logs also the seconds fit-car's rule gives for TARGETS. The fits are appended
    to `fits`."""
    fits = [] if fits is None else fits
    print(f"\n{name}")
    print(
        "| seconds | " + " | ".join(FITTED) + " | s (residual / camera) | Newey-West / s.e. "
        "| trim's error / s.e. (plain, Newey-West) |"
    )
    print("|---" * (len(FITTED) + 4) + "|")
    seconds, se = [], {k: [] for k in FITTED}
    results = []
    for trials in sets:
        res = fit_car(scenario, trials)
        results.append(res)
        T = sum(tr.seconds for tr in trials)
        seconds.append(T)
        cells = []
        for k in FITTED:
            e = res.estimate(k)
            se[k].append(e.stderr if e.fitted else math.nan)
            cells.append(f"{e.value:.5g} +- {e.stderr:.2g}" if e.fitted else "held")
        fitted = [e for e in res.estimates if e.fitted]
        nw = ", ".join(f"{e.key} {e.stderr_nw / e.stderr:.2f}" for e in fitted)
        trim = res.estimate("steering_trim")
        off = trim.value - STAND_IN["plant.car.steering_trim"]
        z = f"{off / trim.stderr:+.1f}, {off / trim.stderr_nw:+.1f}" if trim.fitted else ""
        print(f"| {T:.1f} | " + " | ".join(cells) + f" | {res.residual_sigma:.3f} | {nw} | {z} |")
    fits.extend(results)
    b = {k: slope(seconds, se[k]) for k in FITTED}
    print("| exponent b (s.e. ~ T^-b) | " + " | ".join(f"{b[k]:.2f}" for k in FITTED) + " | |")
    if repeated:
        # fit-car's rule from the first set alone: T0 (se0 / target)^(1 / SECONDS_EXPONENT)
        print(f"\nseconds for a stated s.e., fit-car's rule from the {seconds[0]:.1f} s set:")
        print(
            "| key | target | seconds | measured s.e. at "
            + ", ".join(f"{t:.0f}" for t in seconds)
            + " s |"
        )
        print("|---|---|---|---|")
        for k in FITTED:
            for target in TARGETS[k]:
                se0 = se[k][0]
                if not math.isfinite(se0):
                    need = "held"
                elif se0 <= target:
                    need = f"reached at {seconds[0]:.0f}"
                else:
                    need = f"{seconds[0] * (se0 / target) ** (1 / SECONDS_EXPONENT):.0f}"
                got = ", ".join(f"{e:.2g}" for e in se[k])
                print(f"| {k} | {target:g} | {need} | {got} |")
    return b


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the cut family and 1, 2 repeats")
    args = ap.parse_args()
    scenario = config.load("ellipse_robot")
    veh, period = scenario.vehicle, float(scenario.plant.control_period)
    stand_in = config.load("ellipse_robot", {**STAND_IN, **CAMERA})
    with tempfile.TemporaryDirectory() as tmp:
        s1 = Path(tmp) / "s1.csv"
        learn_scenario(scenario, s1, state_path=Path(tmp) / "state.npz")
        ref = with_run_up(build_reference(scenario.reference), scenario.reference.run_up)
        start = ref.sample(np.zeros(1)).state[0]  # where learn's trial starts
        ell = [logged(stand_in, s1, start, period, veh.wheelbase, k) for k in (1, 2, 3, 4)]
        study("ellipse trial cut", [[truncated(ell[0], c)] for c in CUTS], scenario)
        reps = REPEATS[:2] if args.quick else REPEATS
        study("ellipse trial repeated", [ell[:n] for n in reps], scenario, True)
        if not args.quick:
            from sim.lab.calibration import write_runs

            runs = calibration_runs(veh, period)
            write_runs(Path(tmp) / "cal", runs, veh, "")
            cal = [
                [
                    logged(
                        stand_in,
                        Path(tmp) / "cal" / f"{r.name}.csv",
                        r.start,
                        period,
                        veh.wheelbase,
                        10 * rep + i,
                    )  # fmt: skip
                    for i, r in enumerate(runs)
                ]
                for rep in range(1, max(reps) + 1)
            ]
            fits: list = []
            study("calibrate repeated", [sum(cal[:n], []) for n in reps], scenario, True, fits)
            # servo_damping's s.e. against where and how J is taken: one calibrate set, the
            # camera's noise alone (s = 1), at the 1- and 2-set fits' cars, and at the
            # 2-set's with central-difference steps of 0.3, 1, 3 % of the model's value
            print("\nnoise-only s.e. on one calibrate set (sim.lab.fit_car.noise_stderr):")
            print("| car (fitted from) | step | " + " | ".join(FITTED) + " |")
            print("|---|---|" + "---|" * len(FITTED))
            for name, res, steps in (
                ("1 set", fits[0], (FD_STEP,)),
                ("2 sets", fits[1], (0.003, FD_STEP, 0.03)),
            ):
                values = {e.key: e.value for e in res.estimates if e.fitted}
                for step in steps:
                    got = noise_stderr(scenario, cal[0], values, step)
                    cells = " | ".join(f"{got[k]:.2g}" if k in got else "held" for k in FITTED)
                    print(f"| {name} (servo_damping {values['servo_damping']:.4f}) | {step:g} | "
                          + cells + " |")  # fmt: skip
    print(f"\nfit-car's rule (sim.lab.fit_car.SECONDS_EXPONENT): b = {SECONDS_EXPONENT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
