"""The ILC experiment loop on the kinematic plant: the paper's Sec. 5 reproduced.

Issue 3's targets (ellipse below 5e-3 at trial 30 and falling trial over trial, Fig. 7;
Lissajous below 2e-2, Fig. 11) hold with a wide margin; the tests pin the measured values
with the gains this rig designs for 4 sectors, each tolerance justified where it is set
(issue 16), and tell the paper's printed gains apart from them.
"""

from pathlib import Path

import numpy as np
import pytest
from conftest import run_scenario

from sim.run.experiment import classify
from sim.run.runner import prepare
from sim.scenario import config


def _run(name, **over):
    return run_scenario(name, over)[1]


def _rms(res):
    return np.array([m["rms_error"] for m in res.metrics])


RESULTS_DOC = Path(__file__).resolve().parent.parent / "docs" / "results.md"


def _doc_row(label: str) -> dict[str, str]:
    """The row `label` of docs/results.md's kinematic table (`python bench/paper_tables.py
    kinematic`), {column header: cell}."""
    text = RESULTS_DOC.read_text().split("## The paper's Sec. 5 on the kinematic plant", 1)[1]
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if cells[0] == label:
            return dict(zip(head, cells, strict=True))
    raise AssertionError(f"docs/results.md has no row {label!r}")


def assert_doc_row(label: str, res) -> None:
    """The doc's row shows what this run gives, as bench/paper_tables.py formats it (3
    significant digits, trials to each level; not the wall time)."""
    rms = _rms(res)
    pos = np.array([m["rms_position_error"] for m in res.metrics])

    def first(values, level):
        below = np.flatnonzero(values <= level)
        return str(below[0] + 1) if len(below) else "-"

    want = {
        "status": res.status,
        "trials": str(len(rms)),
        "final rms_error": f"{rms[-1]:.3g}",
        "floor pos. (m)": f"{np.mean(pos[-5:]):.3g}",
        "to 1e-2": first(rms, 1e-2),
        "to 1e-3": first(rms, 1e-3),
        "to 5 cm": first(pos, 0.05),
        "to 1 cm": first(pos, 0.01),
    }
    row = _doc_row(label)
    assert {k: row[k] for k in want} == want


@pytest.fixture(scope="module")
def ellipse_rk45():
    return _run("ellipse")


def test_ellipse_converges_like_fig7(ellipse_rk45):
    rms = _rms(ellipse_rk45)
    assert len(rms) == 30
    assert ellipse_rk45.status == "converged"
    # Fig. 7's shape: decay trial over trial (a rise of at most 5 % allowed, the jumps the
    # paper attributes to sector switching; measured: no rise at all, max ratio 0.971).
    assert np.all(rms[1:] <= 1.05 * rms[:-1]), np.max(rms[1:] / rms[:-1])
    # Trial 1 is the paper's open-loop u_1 (v = omega = 1): it depends on the reference and
    # the plant only, not on the gains; 1.2462 measured, RK45's tolerances move it < 1e-4.
    assert rms[0] == pytest.approx(1.2462, rel=1e-4)
    # The paper prints no value for Fig. 7. Measured with the designed gains on this main:
    # 6.83e-6 at trial 30 (RK45 with the law inside the solver); near the floor that the
    # solver's tolerances and the 20 ms reference grid set, so 15 % (as test_objective).
    assert rms[-1] == pytest.approx(6.83e-6, rel=0.15)
    assert_doc_row("ellipse (T = 2 pi, RK45)", ellipse_rk45)


def test_paper_gains_converge_but_far_slower_than_the_designed_ones(ellipse_rk45):
    # The paper's printed quadrant gains (Sec. 4) on the same run: 5.90e-4 at trial 30,
    # 86x the designed gains' error (measured); 15 % as above. The fig7 test above would
    # not pass with them, so it tells the two apart.
    paper_run = _run("ellipse", **{"ilc.gains": "paper"})
    assert_doc_row("ellipse, paper gains (RK45)", paper_run)
    paper = _rms(paper_run)
    assert paper[-1] == pytest.approx(5.90e-4, rel=0.15)
    assert paper[-1] > 50 * _rms(ellipse_rk45)[-1]


def test_lissajous_unicycle_converges_like_fig11():
    liss = _run("lissajous")
    assert_doc_row("lissajous (T = 2 pi, unicycle, RK45)", liss)
    rms = _rms(liss)
    # Fig. 11 (the unicycle: the JetRacer cannot steer the loop tips, NOTES fact 5):
    # 3.546 at trial 1 (u_1 of Sec. 5.2), 6.42e-5 at trial 30 measured (RK45). 15 %: the
    # error sits at RK45's own floor, where gains that differ by 1e-11 (the design solved
    # through cvxpy, then handed to Clarabel directly) moved it from 7.22e-5 to 6.42e-5.
    assert rms[0] == pytest.approx(3.546, rel=1e-3)
    assert rms[-1] == pytest.approx(6.42e-5, rel=0.15)


def test_fixed_step_matches_rk45_convergence(ellipse_rk45):
    # ZOH at 20 ms against RK45 with the law inside the solver: the learned trajectory
    # differs by the hold, so the error level differs a little, not the convergence.
    fixed_run = _run("ellipse", **{"plant.integrator": "fixed"})
    assert_doc_row("ellipse, fixed step 20 ms", fixed_run)
    fixed = _rms(fixed_run)
    np.testing.assert_allclose(fixed[:5], _rms(ellipse_rk45)[:5], rtol=0.1)
    # Fixed step and deterministic: 1.175e-4 at trial 30 measured; 5 % covers another
    # BLAS or platform (the hold's floor is what remains: 17x RK45's).
    assert fixed[-1] == pytest.approx(1.175e-4, rel=0.05)


def test_u_shape_at_robot_speed_converges():
    # Sec. 6.2 at T = 20 s: peak speed 0.40 m/s (< 0.5 m/s, the paper's robot regime).
    prep = prepare(config.load("u_shape"))
    assert prep.samples.speed.max() < 0.5
    # Trial 1 drives straight at the mean path speed (omega = 0), 2.36 m RMS off the path.
    # Measured with the designed gains (fixed step): below 1 cm RMS position error from
    # trial 6 on, 2.09e-5 m at trial 50, never a rise above 1.0 (max ratio 0.994). The
    # paper's printed gains reach 1 cm only at trial 28 (8.2e-5 m at trial 50) and the
    # former analytic-centre gains at trial 37 (1.0e-4 m at trial 50), so both fail here.
    # 5 % on the floor as the fixed-step pins above (the designed gains' solver digits).
    res = _run("u_shape", **{"ilc.trials": 50, "plant.integrator": "fixed"})
    pos = np.array([m["rms_position_error"] for m in res.metrics])
    assert pos[0] == pytest.approx(2.3596838451571287, rel=1e-9)  # no gains involved yet
    assert int(np.argmax(pos < 0.01)) + 1 == 6
    assert pos[-1] == pytest.approx(2.0887660627986314e-5, rel=0.05)
    assert np.all(pos[1:] <= pos[:-1])
    assert res.status == "converged"


def test_lissajous_with_the_steering_limit_is_flagged_and_measured():
    # docs/theory.md §5 item 5: the loop tips need ~67.6 deg; the JetRacer steers 30 deg.
    from ilc.errors import JetracerError

    with pytest.raises(JetracerError, match="steering 67.6 deg exceeds the limit 30 deg"):
        prepare(config.load("lissajous", {"plant.limits": True}))
    res = _run(
        "lissajous",
        **{
            "plant.limits": True,
            "allow_infeasible": True,
            "ilc.trials": 10,
            "plant.integrator": "fixed",
        },
    )
    sat = np.array([m["saturated_fraction"] for m in res.metrics])
    # Trial 1 (v = 1, omega = +-1) is within the limits; every learned trial hits them
    # (speed 4.1 m/s > 2.5 m/s and 67.6 deg > 30 deg are needed) ...
    assert sat[0] == 0 and np.all(sat[1:] > 0.5)
    # ... and the paper's Lissajous tolerance is out of reach: the error grows instead.
    assert res.metrics[-1]["rms_error"] > res.metrics[0]["rms_error"] > 2e-2
    assert res.status == "diverged"


def test_status_rule():
    m = [{"trial": 1, "rms_error": 1.0}, {"trial": 2, "rms_error": 0.005}]
    assert classify(m, 1e-2)[0] == "converged"
    assert classify(m, 1e-3)[0] == "stalled"
    assert classify([*m, {"trial": 3, "rms_error": 2.0}], 1e-2)[0] == "diverged"
    assert classify([*m, {"trial": 3, "rms_error": float("nan")}], 1e-2)[0] == "diverged"
    assert classify([*m, {"trial": 3, "rms_error": 0.1, "failed": "x"}], 1e-2)[0] == "failed"


class _FailsAtFirstStep:
    """A kinematic car whose first step fails (NaN pose), as a diverging plant reports it."""

    def __init__(self) -> None:
        from sim.robots.kinematic import KinematicPlant
        from sim.robots.params import PlantParams

        self.inner = KinematicPlant(params=PlantParams(control_period=0.02, integrator="fixed"))
        self.name, self.control_period = "fails", 0.02
        self.channels = self.inner.channels

    def world(self):
        return self.inner.world()

    def reset(self, pose0, trial, motion=None):
        return self.inner.reset(pose0, trial)

    def step(self, u):
        import dataclasses as dc

        res = self.inner.step(u)
        return dc.replace(res, pose=np.full(3, np.nan), failed="diverged (test)")


def test_a_failed_trial_is_judged_with_the_car_held_where_it_failed():
    # The reference x = t along the x axis; the car fails on its first step (t = 0.02 s).
    # Held at its start pose (0, 0, 0) to the end, its error is (t_j, 0, 0): the RMS over
    # the grid t_j = 0.02 j, j = 0..99, is 0.02 sqrt(sum j^2 / 100) = 0.02 sqrt(3283.5)
    # = 1.14604 m (sum j^2 = 99 100 199 / 6 = 328350), where the finite samples alone
    # (t = 0 only) gave 0.0.
    from ilc.update import DLRPLaw, GainSchedule
    from sim.run.experiment import run_experiment

    time = np.arange(100) * 0.02
    ref = np.column_stack([time, np.zeros(100), np.zeros(100)])
    law = DLRPLaw(GainSchedule(np.zeros((2, 3)), np.zeros((2, 3))))
    with np.errstate(invalid="ignore"):  # as the runner runs it: NaN rows past the failure
        res = run_experiment(_FailsAtFirstStep(), law, time, ref, np.tile([1.0, 0.0], (100, 1)), 3)
    m = res.metrics[0]
    expected = 0.02 * np.sqrt(328350 / 100)
    assert m["rms_position_error"] == pytest.approx(expected, rel=1e-12)
    assert m["rms_error"] == pytest.approx(expected, rel=1e-12)  # theta error 0
    assert m["final_error"] == pytest.approx(1.98, rel=1e-12)
    assert m["failed"] == "diverged (test) at t = 0.020 s"
    assert res.status == "failed" and len(res.metrics) == 1


def test_status_is_judged_on_the_true_pose_where_the_trials_have_it():
    # A camera's noise is no tracking error: a run whose true error is at the tolerance is
    # "converged" however noisy its measured error, and the reason names the metric.
    m = [
        {"trial": 1, "rms_error": 1.0, "rms_error_true": 1.0},
        {"trial": 2, "rms_error": 0.05, "rms_error_true": 0.004},
    ]
    status, reason = classify(m, 1e-2)
    assert status == "converged" and reason.startswith("rms_error_true (true pose) 0.004")
    assert (
        classify([{k: v for k, v in r.items() if k != "rms_error_true"} for r in m], 1e-2)[0]
        == "stalled"
    )
