"""The ILC experiment loop on the kinematic plant: the paper's Sec. 5 reproduced.

Targets (issue 3): ellipse, 30 trials, rms_error of trial 30 below 5e-3 and falling trial
over trial (a rise of at most 5 percent between consecutive trials allowed, the jumps the
paper attributes to sector switching, Fig. 7); Lissajous, 30 trials, unicycle: below 2e-2
(Fig. 11). Both with the gains this rig designs for 4 sectors (Lemma 2).
"""

import numpy as np
import pytest
from conftest import run_scenario

from sim import config
from sim.experiment import classify
from sim.runner import prepare


def _run(name, **over):
    return run_scenario(name, over)[1]


def _rms(res):
    return np.array([m["rms_error"] for m in res.metrics])


@pytest.fixture(scope="module")
def ellipse_rk45():
    return _run("ellipse")


def test_ellipse_converges_like_fig7(ellipse_rk45):
    rms = _rms(ellipse_rk45)
    assert len(rms) == 30
    assert rms[-1] < 5e-3, rms[-1]
    assert np.all(rms[1:] <= 1.05 * rms[:-1]), np.max(rms[1:] / rms[:-1])
    assert ellipse_rk45.status == "converged"


def test_lissajous_unicycle_converges_like_fig11():
    rms = _rms(_run("lissajous"))
    assert rms[-1] < 2e-2, rms[-1]
    assert rms[-1] < 0.01 * rms[0]


def test_fixed_step_matches_rk45_convergence(ellipse_rk45):
    # ZOH at 20 ms against RK45 with the law inside the solver: the learned trajectory
    # differs by the hold, so the error level differs a little, not the convergence.
    fixed = _rms(_run("ellipse", **{"plant.integrator": "fixed"}))
    assert fixed[-1] < 5e-3
    np.testing.assert_allclose(fixed[:5], _rms(ellipse_rk45)[:5], rtol=0.1)


def test_u_shape_at_robot_speed_converges():
    # Sec. 6.2 at T = 20 s: peak speed 0.40 m/s (< 0.5 m/s, the paper's robot regime).
    prep = prepare(config.load("u_shape"))
    assert prep.samples.speed.max() < 0.5
    # Trial 1 drives straight at the mean path speed (omega = 0), 2.4 m RMS off the path.
    # With the designed gains the run reaches 1 cm RMS position error at trial 37 (README);
    # 50 trials leave margin for solver-dependent gain digits.
    res = _run("u_shape", **{"ilc.trials": 50, "plant.integrator": "fixed"})
    pos = np.array([m["rms_position_error"] for m in res.metrics])
    assert pos[-1] < 0.01, pos[-1]
    assert np.all(pos[1:] <= 1.05 * pos[:-1])
    assert res.status == "converged"


def test_lissajous_with_the_steering_limit_is_flagged_and_measured():
    # NOTES.md fact 5: the loop tips need ~67.6 deg; the JetRacer steers 30 deg.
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
