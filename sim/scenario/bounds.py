"""What a scenario may ask for: names that stay names, and the resources of one run and one
sweep, all checked before anything is allocated or written.

The physical bound of each number is declared on its field (`ilc.fields.param(...,
bound=Bound(...))`, next to its default and unit) and applied by the scenario reader
(sim/scenario/config.py); `sim.scenario.config.bounds_table()` lists them all.
"""

from __future__ import annotations

import math
import re

from ilc.errors import JetracerError
from ilc.laws import LAWS

#: longest run or sweep name (a directory name on every file system, with room for suffixes)
NAME_MAX = 100
_NAME_OK = re.compile(r"[A-Za-z0-9._+=,@-]+")

#: samples of one trial: duration / control_period + 1
MAX_TRIAL_SAMPLES = 1_000_000
#: trials x samples of one run: the signals it keeps (about 35 channels on the MuJoCo car,
#: 8 bytes each: 2e6 x 280 B = 0.56 GB at most)
MAX_RUN_SAMPLES = 2_000_000
#: runs of one sweep (each is a run directory and a row)
MAX_SWEEP_RUNS = 10_000
#: samples of one trial for a law on a lifted model (ilc.lifted): G is dense, (3 N) x (2 N)
#: numbers, and the update factors the (2 N) x (2 N) matrix G'QG + R. Measured: 2001 samples
#: ran 2 kinematic noilc trials in 6.7 s at 0.6 GB peak; memory grows as N^2 and the factor's
#: work as N^3, so 3000 samples is about 1.3 GB and 20 s (an hour on the MuJoCo car's 60 ms
#: loop asked numpy for 161 GiB)
MAX_LIFTED_SAMPLES = 3000
#: the laws that learn on a lifted model (ilc.laws.LAWS, LawEntry.lifted)
LIFTED_LAWS = tuple(name for name, law in LAWS.items() if law.lifted)


def check_name(name: object, what: str = "name") -> str:
    """A run or sweep name: a name, not a path (it becomes a directory under runs/)."""
    if not isinstance(name, str) or not name:
        raise JetracerError(f"{what} must be a non-empty string, got {name!r}")
    if len(name) > NAME_MAX:
        raise JetracerError(f"{what} is {len(name)} characters long; at most {NAME_MAX}")
    if name in (".", "..") or name.startswith("."):
        raise JetracerError(f"{what} {name!r} must not start with '.' (it names a directory)")
    if not _NAME_OK.fullmatch(name):
        bad = next(c for c in name if not _NAME_OK.fullmatch(c))
        raise JetracerError(
            f"{what} {name!r} holds {bad!r}: a name is letters, digits and . _ + = , @ - "
            "(no '/', spaces or control characters: it names a directory under runs/)"
        )
    return name


def check_run_size(trials: int, duration: float, control_period: float, run_up: float = 0.0) -> int:
    """Samples per trial of a run, refused above MAX_TRIAL_SAMPLES or MAX_RUN_SAMPLES. A trial
    lasts the path's `duration` plus its `run_up` (s; sim.scenario.references.with_run_up)."""
    samples = math.floor((duration + run_up) / control_period) + 1
    if samples > MAX_TRIAL_SAMPLES:
        length = f"{duration:g} s" if not run_up else f"{duration:g} s + a run-up of {run_up:g} s"
        fix = "reference.duration or reference.run_up" if run_up else "reference.duration"
        raise JetracerError(
            f"a trial of {length} at plant.control_period {control_period:g} s has "
            f"{samples} samples; at most {MAX_TRIAL_SAMPLES}: shorten {fix} or lengthen the "
            "period"
        )
    if trials * samples > MAX_RUN_SAMPLES:
        raise JetracerError(
            f"{trials} trials x {samples} samples = {trials * samples} exceeds the "
            f"{MAX_RUN_SAMPLES} samples a run may keep; run fewer trials (ilc.trials) or "
            "shorter ones"
        )
    return samples


def check_lifted_size(law: str, samples: int) -> None:
    """A law on a lifted model (LIFTED_LAWS) refused above MAX_LIFTED_SAMPLES a trial."""
    if law in LIFTED_LAWS and samples > MAX_LIFTED_SAMPLES:
        others = [repr(n) for n, e in LAWS.items() if e.learns and not e.lifted]
        raise JetracerError(
            f"law {law!r} learns on a dense lifted model of the trial's {samples} samples (its "
            f"memory grows as their square); at most {MAX_LIFTED_SAMPLES}: lengthen "
            "plant.control_period, shorten the trial, or choose ilc.law = "
            f"{', '.join(others[:-1])} or {others[-1]}"
        )


#: control periods in a lag model's speed delay (delay_v / dt): one state of the delay line
#: each (ilc.lag.discrete_model), so a lifted model holds N x (5 + h)^2 numbers of A alone
MAX_DELAY_SAMPLES = 50
#: control periods in the design model's slowest lag (tau + delay) / dt: the design objective
#: tries every lead up to it, each on a state of that many delay states. Measured on the
#: MuJoCo lag box (0.29 s): 290 at a 1 ms period took 9 s to design, 580 at 0.5 ms 35 s
MAX_LAG_SAMPLES = 300


def check_lag_samples(where: str, lag: float, delay: float, dt: float) -> None:
    """A lag model of `lag` = tau + delay s (its slowest channel) with a speed delay of
    `delay` s on the control period dt, refused above MAX_LAG_SAMPLES or MAX_DELAY_SAMPLES."""
    if delay / dt > MAX_DELAY_SAMPLES:
        raise JetracerError(
            f"{where}.delay_v {delay:g} s is {delay / dt:.0f} periods of plant.control_period "
            f"{dt:g} s, each a state of the lag model; at most {MAX_DELAY_SAMPLES}: lengthen "
            "the period or shorten the delay"
        )
    if lag / dt > MAX_LAG_SAMPLES:
        raise JetracerError(
            f"{where}: a lag of {lag:g} s (tau + delay) is {lag / dt:.0f} periods of "
            f"plant.control_period {dt:g} s; at most {MAX_LAG_SAMPLES} (the design tries "
            "a lead for each): lengthen the period"
        )


def check_sweep_size(runs: int, what: str = "the sweep") -> None:
    if runs > MAX_SWEEP_RUNS:
        raise JetracerError(
            f"{what} asks for {runs} runs; at most {MAX_SWEEP_RUNS}: split the sweep or use "
            "fewer values"
        )
