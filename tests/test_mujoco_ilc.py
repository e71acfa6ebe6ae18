"""In-the-loop ILC on the MuJoCo car at robot speed (issues 6, 13), and the rectified start.

Issue 6's target: at robot speed (peak < 0.5 m/s) and mu = 1, in-the-loop ILC on MuJoCo
brings the ellipse below 5 cm RMS position error within 30 trials and stays there: no trial
of 31..50 more than 1.5 times the best. Issue 13's, with the rig's designed gains and no
hand-set learning option, from rest: below 1 cm by trial 20 and no trial of 21..50 above
1.2 times the best. Built-in scenario `ellipse_robot` (ellipse_slow on MuJoCo, every
default: the design on the car's lag model, docs/design_objective.md); the printed gains
needed learning.start_window = 0.5 s and learning.phase_lead = 0.06 s (docs/mujoco_study.md).
"""

import math

import numpy as np
import pytest
from conftest import run_scenario

from ilc.errors import JetracerError
from ilc.options import LearningOptions, start_rectification
from ilc.trial import TrialData, error_derivative
from ilc.update import DLRPLaw, GainSchedule
from sim.scenario import config

TARGET_M = 0.05  # m, RMS position error within 30 trials (issue 6)
STAY_RATIO = 1.5  # no trial of 31..50 above this times the best of 1..30 (issue 6)


def _position_rms(name, **over):
    _, res = run_scenario(name, over)
    assert not any(m.get("failed") for m in res.metrics)
    return np.array([m["rms_position_error"] for m in res.metrics])


# -- the target ----------------------------------------------------------------


TARGET_13_M = 0.01  # m, RMS position error by trial 20 (issue 13)
HOLD_RATIO_13 = 1.2  # no trial of 21..50 above this times the best (issue 13)


def test_ellipse_robot_designed_gains_reach_both_targets():
    r = _position_rms("ellipse_robot")
    assert len(r) == 50
    best = r[:30].min()
    assert best < TARGET_M, best
    assert r[30:50].max() <= STAY_RATIO * best, (r[30:50].max(), best)
    assert r[19] < TARGET_13_M, r[19]
    assert r[20:50].max() <= HOLD_RATIO_13 * r[:50].min(), (r[20:50].max(), r[:50].min())
    # Measured (docs/design_objective.md, section 5): 6.89e-3 at trial 20, max of 21..50
    # 6.82e-3, 6.18e-3 at trial 50. The run is deterministic; 5 % covers a different
    # BLAS or MuJoCo build (the trials contract errors, so rounding does not grow), and
    # the targets above hold with margin inside it.
    assert r[19] == pytest.approx(6.89e-3, rel=0.05)
    assert r[20:50].max() == pytest.approx(6.82e-3, rel=0.05)


def test_paper_speed_with_a_run_up_below_2cm_by_trial_20():
    # Issue 13: the paper's ellipse at its speed (T = 2 pi s, 1..2 m/s) on the car with a
    # run-up (reference.run_up = 1 s: the path starts at v = 0, so the design's rectified
    # start is 0), the paper's D-type law and the designed gains: below 2 cm by trial 20.
    # Measured 1.73e-2 m over the path alone (1.61e-2 over the whole trial), still falling
    # (1.67e-2 at trial 30; docs/design_objective.md, section 5); deterministic, 5 % as above.
    _, res = run_scenario(
        "ellipse",
        {"plant.kind": "mujoco", "ilc.law": "dlrp", "reference.run_up": 1.0, "ilc.trials": 20},
    )
    path = res.metrics[19]["rms_position_error_path"]
    assert path < 0.02, path
    assert path == pytest.approx(1.73e-2, rel=0.05)


def test_printed_gains_without_the_two_options_miss_the_target():
    # The paper's law with its printed gains on the same car: 3.9e-2 at trial 23, then the
    # standing-start wind-up takes it to 0.14 (3.6 x the best).
    r = _position_rms(
        "ellipse_robot",
        **{"ilc.gains": "paper", "learning.start_window": 0.0, "learning.phase_lead": 0.0},
    )
    best = r[:30].min()
    assert r[30:50].max() > STAY_RATIO * best, (r[30:50].max(), best)


# -- eq. (R): the rectified start ------------------------------------------------------

DT = 0.06
TIME = np.arange(0.0, 3.0 + DT / 2, DT)  # s


def _line(rate: np.ndarray) -> np.ndarray:
    """A reference moving at a constant rate (S, 3) from [1, 2, 0.5]: exact for any
    differentiator, so rdot_ref(0) = rate."""
    return np.array([1.0, 2.0, 0.5]) + TIME[:, None] * rate[None, :]


def test_rectification_shape_matches_eq_r():
    rate = np.array([0.224, -0.1, 0.449])  # m/s, m/s, rad/s
    h = 0.54  # s, 9 samples, so t = h/3 and t = h lie on the grid
    phi = start_rectification(TIME, _line(rate), h)
    t = TIME[:, None]
    expected = np.where(t < h, -rate * t * (1 - t / h) ** 2, 0.0)
    np.testing.assert_allclose(phi, expected, rtol=0, atol=1e-15)
    # phi(0) = 0, zero from h on, largest |rate| h 4/27 at t = h/3
    assert np.all(phi[0] == 0) and np.all(phi[TIME >= h - 1e-12] == 0)
    np.testing.assert_allclose(np.abs(phi).max(axis=0), np.abs(rate) * h * 4 / 27, rtol=1e-9)
    j = int(np.argmax(np.abs(phi[:, 0])))
    assert math.isclose(TIME[j], h / 3, abs_tol=1e-9)


def test_rectified_reference_leaves_at_rest_and_joins_the_path():
    # d/dt (y_ref + phi) at t = 0 is 0 for every channel (the car's initial rate), and the
    # rectified reference equals y_ref from h on. The one-sided second-order difference at 0
    # is off by (dt^2 / 3) f''' = 2 dt^2 |rate| / h^2 for phi (f''' = -6 rate / h^2; the
    # quadratic reference is differentiated exactly): at most 4e-6 here.
    time = np.arange(0.0, 2.0 + 1e-4, 1e-3)
    rate = np.array([0.3, 0.2, -0.5])
    ref = np.array([0.0, 0.0, 0.1]) + np.column_stack(
        [rate[0] * time + 0.1 * time**2, rate[1] * time, rate[2] * time + 0.05 * time**2]
    )
    h = 0.5
    rect = ref + start_rectification(time, ref, h)
    slope0 = np.gradient(rect, time, axis=0, edge_order=2)[0]
    dt = time[1] - time[0]
    assert np.all(np.abs(slope0) <= 1.01 * 2 * dt**2 * np.abs(rate) / h**2), slope0
    assert np.array_equal(rect[time >= h], ref[time >= h])


def test_law_learns_from_the_rectified_error():
    # A still trial exactly on the reference (e_k = 0): the plain law learns nothing; with
    # start_window the correction is K2_s d/dt phi, phi of eq. (R).
    K1 = np.zeros((1, 2, 3))
    K2 = np.array([[[0.3, 0.0, 0.0], [0.0, 0.0, 0.4]]])
    sched = GainSchedule(K1, K2)
    rate = np.array([0.2, 0.0, 0.4])
    ref = _line(rate)
    u = np.tile([0.2, 0.4], (len(TIME), 1))
    prev = TrialData(TIME, ref.copy(), u, np.zeros_like(ref))
    assert np.array_equal(DLRPLaw(sched).feedforward(prev, ref)[0], u)
    law = DLRPLaw(sched, options=LearningOptions(start_window=0.9))
    assert law.options.active
    dphi = error_derivative(start_rectification(TIME, ref, 0.9), TIME)
    np.testing.assert_allclose(law.feedforward(prev, ref)[0], u + dphi @ K2[0].T, atol=1e-15)
    # the controller passes the reference through
    np.testing.assert_allclose(law.controller(prev, ref)(0.12, ref[2]), u[2] + (dphi @ K2[0].T)[2])
    with pytest.raises(ValueError, match="reference"):
        law.feedforward(prev)


def test_start_window_is_checked():
    with pytest.raises(JetracerError, match="start_window"):
        LearningOptions(start_window=-0.1)
    with pytest.raises(JetracerError, match="start_window"):
        start_rectification(TIME, _line(np.ones(3)), TIME[-1])
    with pytest.raises(JetracerError, match="ilc.options.start_window must be >= 0"):
        config.load("ellipse_slow", {"learning.start_window": -1.0})  # the old spelling
    with pytest.raises(JetracerError, match="ilc.options.start_window must be >= 0"):
        config.load("ellipse_slow", {"ilc.options.start_window": -1.0})
    with pytest.raises(JetracerError, match="shorter than the trial"):
        config.load("ellipse_slow", {"ilc.options.start_window": 28.0})
    with pytest.raises(JetracerError, match="unknown key 'ilc.options.start_windows'"):
        config.load("ellipse_slow", {"ilc.options.start_windows": 0.5})
    assert config.load("ellipse_slow").ilc.options.start_window is None  # the design's
