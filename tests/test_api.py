"""The Python API (sim/api.py) and the example script that shows it (examples/)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.api import JetracerError, builtin_scenarios, load_scenario, read_run, run, simulate

REPO = Path(__file__).resolve().parent.parent


def test_example_script_runs_and_prints_what_the_run_directories_hold(tmp_path):
    script = REPO / "examples" / "quickstart.py"
    proc = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "out")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert [line.split(":")[0] for line in lines] == ["paper", "half_gain"]
    for line, label in zip(lines, ("paper", "half_gain"), strict=True):
        data = read_run(tmp_path / "out" / label)
        printed = [float(x) for x in line.rsplit(":", 1)[1].split()]
        np.testing.assert_allclose(printed, data.rms_position_error, atol=5e-5)  # 4 decimals
        # The paper's Fig. 6: the error falls from trial to trial (also at half gain).
        assert np.all(np.diff(data.rms_position_error) < 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # nothing else written


def test_run_then_read_run_gives_the_trials_simulate_gives(tmp_path):
    """Runs are deterministic: the written and read-back trials equal the in-memory ones."""
    scenario = load_scenario("ellipse", {"ilc.trials": 2, "plant.integrator": "fixed"})
    assert scenario.ilc.trials == 2 and scenario.plant.integrator == "fixed"
    data = read_run(run(scenario, tmp_path / "run", recording=False, figures=False))
    result = simulate(scenario)
    np.testing.assert_array_equal(data.state, np.stack([t.state for t in result.trials]))
    np.testing.assert_array_equal(data.error, np.stack([t.error for t in result.trials]))
    assert data.state.shape == (2, len(data.time), 3) and data.input.shape[-1] == 2
    assert data.status == result.status
    np.testing.assert_array_equal(data.rms_error, [m["rms_error"] for m in result.metrics])
    assert "applied_input" in data.extras
    with pytest.raises(JetracerError, match="holds an earlier run"):
        run(scenario, tmp_path / "run")


def test_user_errors_are_jetracer_errors(tmp_path):
    assert "ellipse_robot" in builtin_scenarios()
    with pytest.raises(JetracerError, match="unknown key 'plant.frction'"):
        load_scenario("ellipse", {"plant.frction": 0.5})
    with pytest.raises(JetracerError, match="not a run directory"):
        read_run(tmp_path)
