"""Progress lines (sim/run/progress.py) and the commands that print them."""

from __future__ import annotations

import io
import re

from sim.run.progress import Progress
from sim.run.runner import progress_printer
from sim.validation.validate import ValidationGrid, validate_model, validation_steps


def test_progress_is_silent_for_a_quick_command_and_counts_a_slow_one():
    quiet = io.StringIO()
    p = Progress("x", 3, quiet, after=1e6)
    for _ in range(3):
        p.step()
    assert quiet.getvalue() == ""
    loud = io.StringIO()
    p = Progress("validate-model", 3, loud, after=0.0, every=0.0)
    for i in range(3):
        p.step(f"circle {i}")
    assert [ln.split("  ")[0] for ln in loud.getvalue().splitlines()] == [
        "validate-model: 1/3 circle 0",
        "validate-model: 2/3 circle 1",
        "validate-model: 3/3 circle 2",
    ]


def test_validate_model_reports_every_step_it_counts():
    grid = ValidationGrid(speeds=(0.3,), deltas=(0.3,), frictions=(1.0, 0.3), step_time=0.5)
    seen: list[str] = []
    validate_model(grid=grid, progress=seen.append)
    # 2 circles (1 speed x 1 delta x 2 frictions), the speed step and the lags.
    assert len(seen) == validation_steps(grid) == 4
    assert seen[-2:] == ["speed step", "lags"]
    assert seen[0] == "circle v 0.3 m/s, delta 0.3 rad, mu 1"


def test_trial_line_says_what_its_times_measure():
    out = io.StringIO()
    show = progress_printer(out)
    show(1, 2, {"rms_error": 0.5, "rms_position_error": 0.25, "wall_time": 0.125})
    line = out.getvalue().strip()
    assert re.fullmatch(
        r"trial   1/2  rms_error 5\.000e-01  rms_position 2\.500e-01 m  "
        r"\d+\.\d\d s \(plant 0\.12 s\)",
        line,
    ), line
