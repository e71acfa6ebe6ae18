"""The Python API: the few calls a script or a notebook needs (docs/python_api.md).

    from sim.api import load_scenario, read_run, run, simulate

    scenario = load_scenario("ellipse_robot", {"ilc.trials": 5, "plant.friction": 0.8})
    run_dir = run(scenario, "runs/wet-floor")        # writes the run directory as the CLI
    data = read_run(run_dir)                         # reads it back (finished or killed)
    data.rms_position_error                          # (K,) m, one value per trial

    result = simulate(scenario)                      # the trials in memory, nothing written

Everything a user can get wrong (an unknown key, a bad value, an infeasible reference, an
earlier run in the folder) raises `JetracerError` with a message that says what to do.
Arrays keep the project's axes (trial, sample, channel); see `RunData`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ilc.errors import JetracerError
from sim.run.experiment import ExperimentResult
from sim.scenario.config import Scenario

Progress = Callable[[int, int, dict], None]  # (trial k, trials in all, metrics of trial k)

__all__ = [
    "JetracerError",
    "RunData",
    "Scenario",
    "builtin_scenarios",
    "load_scenario",
    "read_run",
    "run",
    "simulate",
]


def builtin_scenarios() -> tuple[str, ...]:
    """Names of the built-in scenarios, the files scenarios/<name>.toml, sorted
    (`load_scenario` takes them or a .toml path)."""
    from sim.scenario.config import BUILTINS

    return tuple(BUILTINS)


def load_scenario(source: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """A scenario from a built-in name or a TOML file, with dotted-key overrides applied
    before validation, as `--set` does: {"plant.kind": "mujoco", "ilc.trials": 5}. Every
    default is resolved; the result is frozen (change it by loading again with other
    overrides)."""
    from sim.scenario.config import load

    return load(str(source), dict(overrides or {}))


def run(
    scenario: Scenario,
    out: str | Path,
    *,
    recording: bool = True,
    figures: bool = True,
    force: bool = False,
    progress: Progress | None = None,
) -> Path:
    """Run the scenario's trials and write the run directory `out` as `jetracer-ilc run`
    does (scenario.toml, summary.json, trials.npz, recording.rrd, figures/); returns `out`.
    An earlier run in `out` is replaced only with force=True. `progress` is called after
    every trial; sim.run.runner.progress_printer() prints the CLI's line."""
    from sim.run.rundir import check_out_dir
    from sim.run.runner import execute, prepare

    out = Path(out)
    check_out_dir(out, force)
    from sim.recording import writer

    if recording and writer.wanted(scenario):
        writer.prestart()  # the writer's imports overlap the design, as in the command line
    execute(
        prepare(scenario),
        out,
        recording=recording,
        figures=figures,
        force=force,
        progress=progress,
    )
    return out


def simulate(scenario: Scenario) -> ExperimentResult:
    """Run the scenario's trials in memory and write nothing: the result holds every
    trial (ilc.trial.TrialData: time (S,), state (S, 3), input (S, 2), error (S, 3),
    extras), one metrics dict per trial, and the status with its reason."""
    from sim.run.runner import prepare, run_prepared

    return run_prepared(prepare(scenario))


@dataclass(frozen=True)
class RunData:
    """A run directory read back. Axes (trial, sample, channel): time (S,) s; reference
    (S, 3) [x, y, theta] m, m, rad; state (K, S, 3) likewise; input (K, S, 2) [v, omega]
    m/s, rad/s as the law gave it; error (K, S, 3) = reference - state (eq. 3); extras
    {name: (K, S, ...)} the plant's channels (applied_input, saturated, slip, ...);
    summary: summary.json as a dict (status, config, certificate, metrics per trial)."""

    path: Path
    summary: dict
    time: np.ndarray
    reference: np.ndarray
    state: np.ndarray
    input: np.ndarray
    error: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def status(self) -> str:
        """converged | stalled | diverged | failed, or running / interrupted."""
        return str(self.summary["status"])

    @property
    def metrics(self) -> list[dict]:
        """One dict per finished trial (trial, rms_error, rms_position_error, ...)."""
        return list(self.summary["trials"])

    def metric(self, name: str) -> np.ndarray:
        """Metric `name` per trial (K,), NaN where a trial has none."""
        return np.array(
            [np.nan if m.get(name) is None else m[name] for m in self.metrics], dtype=float
        )

    @property
    def rms_error(self) -> np.ndarray:
        """(K,) RMS over time of ||[e_x, e_y, e_theta]|| per trial (m and rad mixed)."""
        return self.metric("rms_error")

    @property
    def rms_position_error(self) -> np.ndarray:
        """(K,) m, RMS over time of the position error per trial."""
        return self.metric("rms_position_error")


def read_run(path: str | Path) -> RunData:
    """Read a run directory back: finished, still running or killed (then its finished
    trials). Not a run directory: JetracerError."""
    from sim.run.rundir import load_summary, load_trials

    path = Path(path)
    summary = load_summary(path)
    z = load_trials(path)
    extras = {k.removeprefix("extra_"): v for k, v in z.items() if k.startswith("extra_")}
    return RunData(
        path, summary, z["time"], z["reference"], z["state"], z["input"], z["error"], extras
    )
