"""Issue 12's targets on the MuJoCo car at the paper's speed (ellipse, T = 2 pi s, peak
2 m/s; 60 ms control, 2 ms physics) with the car's default law (noilc_box, lag model
identified from trial 1), the cheapest cases; the rest are in bench/learning_at_speed.py and
docs/learning_at_speed.md.

The runs are deterministic; the tolerances (10 % of the measured value) cover the rounding
differences between BLAS builds, which the contact dynamics amplify from trial to trial.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import run_scenario

CAR = {"plant.kind": "mujoco"}
DOC = Path(__file__).resolve().parent.parent / "docs" / "learning_at_speed.md"


def assert_doc_targets_row(target: str, err: list[float]) -> None:
    """docs/learning_at_speed.md's targets table (bench/learning_at_speed.py targets) prints,
    for `target`, the per-trial errors (cm, 2 decimals) this run measured, to its rounding."""
    section = DOC.read_text().split("## Targets (issue 12)", 1)[1]
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == target:
            printed = [float(x) for x in cells[4].split()[: len(err)]]
            assert all(
                abs(100 * e - d) <= 0.005 + 1e-9 for e, d in zip(err, printed, strict=True)
            ), (
                target,
                [round(100 * e, 3) for e in err],
                printed,
            )
            return
    raise AssertionError(f"{DOC.name} has no target row {target!r}")


def _path_errors(over: dict) -> tuple[list[float], object]:
    prep, res = run_scenario("ellipse", {**CAR, **over})
    return [m["rms_position_error_path"] for m in res.metrics], prep


def test_default_law_on_the_car_is_noilc_box_on_the_identified_lag_model():
    prep, _ = run_scenario("ellipse", {**CAR, "ilc.trials": 1})
    assert (prep.scenario.ilc.law, prep.scenario.ilc.model) == ("noilc_box", "lag")
    # the paper's law stays selectable
    over = {**CAR, "ilc.trials": 1, "ilc.law": "dlrp", "ilc.gains": "paper"}
    prep, _ = run_scenario("ellipse", over)
    assert (prep.scenario.ilc.law, prep.scenario.ilc.model) == ("dlrp", "unicycle")


def test_from_rest_below_5_cm_by_trial_4():
    # Issue 12: from rest below 5 cm by trial 4. Measured 2.94 cm (trial 1: 94.2 cm, the
    # kinematic commands flown from rest).
    err, _ = _path_errors({"ilc.trials": 4})
    assert err[3] < 0.05
    assert err[3] == pytest.approx(0.0293, rel=0.1)
    assert err[0] == pytest.approx(0.942, rel=0.1)
    assert_doc_targets_row("ellipse, rest: trial 4", err)


def test_run_up_below_1_cm_on_the_path_by_trial_5():
    # Issue 12: with a 1 s run-up below 1 cm on the path by trial 5. Measured 0.14 cm (0.64
    # before noilc_box flew trial 2 from its identified model's own commands).
    err, prep = _path_errors({"ilc.trials": 5, "reference.run_up": 1.0})
    assert err[4] < 0.01
    assert err[4] == pytest.approx(0.0014, rel=0.1)
    assert_doc_targets_row("ellipse, 1 s run-up: trial 5 (path)", err)
    # the law identified the car's speed lag from trial 1 (validate-model's step: 0.236 s)
    assert prep.law.identified.tau_v == pytest.approx(0.236, rel=0.15)


def test_rolling_start_learns_to_millimetres():
    # Issue 12's measurement beside the rig: with a rolling start noilc reaches ~4 mm on the
    # car; the default law measured 1.65 mm by trial 4.
    err, _ = _path_errors({"ilc.trials": 4, "plant.start": "rolling"})
    assert err[3] < 0.004
    assert err[3] == pytest.approx(0.00165, rel=0.1)


def test_the_wet_tip_at_paper_speed_asks_twice_the_grip_it_has():
    # Why the wet-patch target cannot be met at paper speed: at the ellipse's tip the path
    # turns at v^2 kappa = (2 pi b / T)^2 a / b^2 = 2 m/s^2, the mu = 0.1 patch holds
    # 0.1 g = 0.981 m/s^2: 2.04 x its grip (hand computation), reported by the check.
    from sim.run.runner import prepare
    from sim.scenario import config

    tip = {"x_min": -2.4, "x_max": -1.3, "y_min": -1.4, "y_max": -0.3, "friction": 0.1}
    prep = prepare(config.load("ellipse", {**CAR, "plant.patches": [tip]}))
    check = prep.feasibility.patch_lateral_accel
    assert check is not None and not check.ok
    assert check.value == pytest.approx(2.0 / 0.981, rel=1e-3)
