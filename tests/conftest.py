"""Helpers shared by the tests: the CLI in a subprocess, a scenario run in-process, and
driving a plant step by step."""

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from sim.run.design_cache import ENV_DIR
from sim.run.runner import prepare, run_prepared
from sim.scenario import config

# The design cache (sim/run/design_cache.py) of the whole suite: a fresh folder, never the
# user's, so no result of the suite depends on designs cached before it ran. Set before any
# test runs; CLI subprocesses inherit it.
_CACHE = tempfile.mkdtemp(prefix="jetracer-ilc-test-cache-")
os.environ[ENV_DIR] = _CACHE


def pytest_sessionfinish(session, exitstatus) -> None:
    shutil.rmtree(_CACHE, ignore_errors=True)


def run_cli(*args: str) -> subprocess.CompletedProcess:
    """`jetracer-ilc ARGS` as a user runs it (python -m scenarios), output captured."""
    return subprocess.run(
        [sys.executable, "-m", "scenarios", *args], capture_output=True, text=True, timeout=600
    )


def child_pids(pid: int) -> list[int]:
    """The live child processes of `pid` (Linux /proc): a run's recording writer process
    (sim/recording/writer.py)."""
    kids = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return kids


def wait_for_exit(pids: list[int], timeout: float = 60) -> None:
    """Wait until every process of `pids` has exited (gone, or a zombie nobody reaped)."""
    deadline = time.monotonic() + timeout
    for pid in pids:
        while time.monotonic() < deadline:
            try:
                state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except (OSError, IndexError):
                break
            if state == "Z":
                break
            time.sleep(0.02)
        else:
            raise AssertionError(f"process {pid} still running after {timeout} s")


def run_scenario(name: str, overrides: dict | None = None):
    """(prepared, result) of a built-in or TOML scenario with dotted-key overrides, in
    process, nothing written."""
    prep = prepare(config.load(name, overrides or {}))
    return prep, run_prepared(prep)


def drive(plant, inputs, pose0=(0.0, 0.0, 0.0), trial=1):
    """Reset, then step through `inputs` ((n, 2) array); stops at a failure."""
    out = [plant.reset(np.asarray(pose0, float), trial)]
    for u in inputs:
        out.append(plant.step(np.asarray(u, float)))
        if out[-1].failed:
            break
    return out


def wavy_inputs(n: int = 40) -> np.ndarray:
    """A non-trivial input sequence at the 60 ms period: speed ramp and alternating turns."""
    t = 0.06 * np.arange(n)
    return np.c_[0.3 + 0.5 * np.minimum(t, 1.0), 1.5 * np.sin(2.0 * t)]


@pytest.fixture
def cli():
    return run_cli


def paper_ellipse_experiment(n_trials: int = 3, dt: float = 0.05):
    """(reference samples, result) of a small, fast experiment: the paper's ellipse on the
    fixed-step kinematic plant with the paper's quadrant gains and u_1: v = omega = 1
    (docs/theory.md §7)."""
    from ilc.paper import paper_quadrant_gains
    from ilc.update import DLRPLaw, GainSchedule
    from sim.robots.kinematic import KinematicPlant
    from sim.robots.params import PlantParams
    from sim.run.experiment import run_experiment
    from sim.scenario.references import ellipse, time_grid

    ref = ellipse()
    t = time_grid(ref.duration, dt)
    samples = ref.sample(t)
    plant = KinematicPlant(params=PlantParams(control_period=dt, integrator="fixed"))
    law = DLRPLaw(GainSchedule(*paper_quadrant_gains()))
    return samples, run_experiment(plant, law, t, samples.state, np.ones((len(t), 2)), n_trials)


def mujoco_plant(vehicle, tyre=None, payload=None, **plant):
    """The MuJoCo plant with [plant] keys `plant` (kind mujoco), a TyreParams and a Payload."""
    from sim.robots.jetracer.plant import MujocoPlant
    from sim.robots.params import PlantParams

    if "model_path" in plant:
        plant["model"] = str(plant.pop("model_path"))
    return MujocoPlant(vehicle, PlantParams(kind="mujoco", **plant), tyre, payload)
