"""Disturbances change what they should (issue 6 item 3): a wet patch, friction drawn per
trial, speed. (Camera latency and noise: tests/test_measurement.py; payload:
tests/test_payload.py.)"""

import numpy as np
import pytest
from conftest import run_scenario

from sim.run.build import friction_draws
from sim.run.runner import prepare
from sim.scenario import config


def _patch_at_the_tip(prep, trial, half=0.3, friction=0.05):
    """A square wet patch (m) centred where the car is, in `trial`, when the reference turns
    hardest (the far tip of the ellipse, t = T/2): the car is sure to drive over it."""
    ref = prep.samples
    j = int(np.argmax(np.abs(ref.lateral_accel) * (ref.time > 1.0)))
    x, y = trial.state[j, :2]
    patch = {
        "x_min": x - half,
        "x_max": x + half,
        "y_min": y - half,
        "y_max": y + half,
        "friction": friction,
    }
    return patch, ref.time[j]


def _run(over):
    return run_scenario(
        "ellipse",
        {
            "plant.kind": "mujoco",
            "ilc.law": "dlrp",  # the paper's law (the car's default is noilc_box)
            "reference.duration": 10.0,
            "ilc.trials": 3,
            # trial 1 plays the reference's own v, omega: the car starts near the path
            "initial_input.from_reference": True,
            # the gains these thresholds were measured with: the LMI's analytic centre,
            # no designed lead or start window (the default before issue 13)
            "design.objective": "centre",
            "learning.start_window": 0.0,
            **over,
        },
    )


def test_wet_patch_raises_the_error_only_in_its_trials():
    # Ellipse at T = 10 s: at the far tip (t = T/2, kappa = a / b^2 = 2 1/m) the reference
    # turns at v^2 kappa = (2 pi b / T)^2 a / b^2 = 0.79 m/s^2, more than the 0.05 g =
    # 0.49 m/s^2 of grip of a mu = 0.05 patch there, present in trial 2 only.
    prep, dry = _run({})
    patch, t_patch = _patch_at_the_tip(prep, dry.trials[1])
    _, wet = _run({"plant.patches": [{**patch, "trials": [2]}]})
    # Trial 1 has no patch: bit-identical to the dry run (same inputs, deterministic plant).
    np.testing.assert_array_equal(wet.trials[0].state, dry.trials[0].state)
    # Trial 2: identical until the car reaches the patch, then the error grows; the
    # patch edge is 0.3 m before the centre, less than 1 s at these speeds.
    t = prep.samples.time
    before, after = t < t_patch - 1.0, t > t_patch - 0.5
    e_dry = np.linalg.norm(dry.trials[1].error[:, :2], axis=1)
    e_wet = np.linalg.norm(wet.trials[1].error[:, :2], axis=1)
    np.testing.assert_array_equal(e_wet[before], e_dry[before])
    rms = lambda e: np.sqrt(np.mean(e**2))  # noqa: E731
    # Measured: 0.782 m wet against 0.714 m dry after the tip; peak sideslip 0.21 against
    # 0.12 rad. The thresholds keep about half of each margin.
    assert rms(e_wet[after]) > rms(e_dry[after]) + 0.03, (rms(e_wet[after]), rms(e_dry[after]))
    assert wet.metrics[1]["sideslip_peak"] > dry.metrics[1]["sideslip_peak"] + 0.045


def test_friction_drawn_per_trial_is_seeded_and_in_range():
    s = config.load("ellipse", {"plant.kind": "mujoco", "plant.friction_random": [0.3, 0.9]})
    draws = friction_draws(s)
    assert len(draws) == s.ilc.trials and all(0.3 <= mu <= 0.9 for mu in draws)
    assert draws == friction_draws(s)  # deterministic for a seed
    other = friction_draws(
        config.load(
            "ellipse", {"plant.kind": "mujoco", "seed": 1, "plant.friction_random": [0.3, 0.9]}
        )
    )
    assert other != draws
    plant = prepare(s).plant
    assert [plant.params.friction_for_trial(k) for k in (1, 2, 30)] == [
        draws[0],
        draws[1],
        draws[29],
    ]
    with pytest.raises(Exception, match="friction_random must be"):
        config.load("ellipse", {"plant.friction_random": [0.9, 0.3]})


def test_speed_raises_slip_and_mismatch():
    # The same path driven in 28 s (robot speed) and in 2 pi s (the paper's 2 m/s peak):
    # faster means more lateral acceleration, more slip and a larger kinematic residual.
    def first_trial(duration):
        over = {"plant.kind": "mujoco", "ilc.trials": 1, "reference.duration": duration}
        return run_scenario("ellipse", over)[1].metrics[0]

    slow, fast = first_trial(28.0), first_trial(2 * np.pi)
    # The reference's peak lateral acceleration, by hand: s = 2 pi t / T, acc = -(2 pi/T)^2
    # pos, largest at the tip of the long semi-axis a = 2 m: 2 (2 pi / T)^2 = 0.1007 m/s^2
    # at T = 28 s, 2.0 at T = 2 pi. Measured: 0.0965 (the car cuts inside, -4.2 %) and 2.379
    # (+19 %: at 2 m/s trial 1 swings wide out of the start). 5 % on the slow one; the fast
    # one pinned to 1e-3 (deterministic; a change of the contact or the drive moves it more).
    assert slow["lateral_accel_peak"] == pytest.approx(2 * (2 * np.pi / 28.0) ** 2, rel=0.05)
    assert fast["lateral_accel_peak"] == pytest.approx(2.3789, rel=1e-3)
    # docs/theory.md §9: the soft contacts creep sideways at a_c solref / 2, an apparent slip
    # angle a_c solref / (2 v); with a_c ~ v^2 that is ~ v, so the rms slip angle grows with
    # the speed ratio 28 / (2 pi) = 4.456. Measured 2.340e-3 and 1.0363e-2 rad: 4.429 (0.6 %
    # below), so 2 %.
    ratio = fast["slip_angle_rms"] / slow["slip_angle_rms"]
    assert ratio == pytest.approx(28.0 / (2 * np.pi), rel=0.02)
    # The kinematic model's residual (sim/run/metrics.py: how far each period moved from eq. 23's
    # arc under the applied input, per second): measured 0.03619 and 0.35505 (9.81x),
    # pinned to 1e-3 each as above.
    assert slow["kinematic_residual_rms"] == pytest.approx(0.036192, rel=1e-3)
    assert fast["kinematic_residual_rms"] == pytest.approx(0.35505, rel=1e-3)


def test_what_depends_on_mu_is_sized_for_the_worst_draw():
    # With plant.friction_random the run-wide settings that depend on mu take the lowest
    # of the trials' draws: the reference's lateral-acceleration limit mu g and
    # noilc_box's launch cap 0.5 mu g (ilc/laws.py), here with mu = min(draws) < the
    # nominal plant.friction = 1.
    from sim.run.build import design_friction

    s = config.load(
        "ellipse",
        {
            "plant.kind": "mujoco",
            "plant.friction_random": [0.3, 0.9],
            "ilc.law": "noilc_box",
            "ilc.model": "lag",
            "ilc.trials": 5,
        },
    )
    worst = min(friction_draws(s))
    assert design_friction(s) == worst and worst < s.plant.friction
    prep = prepare(s)
    assert prep.law.safeguards.launch_accel == pytest.approx(0.5 * worst * 9.81, rel=1e-15)
    lateral = prep.feasibility.to_dict()["checks"]["lateral_accel"]
    assert lateral["limit"] == pytest.approx(worst * 9.81, rel=1e-12)
    per_trial = config.load(
        "ellipse", {"plant.kind": "mujoco", "plant.friction_per_trial": [0.8, 0.4, 0.7]}
    )
    assert design_friction(per_trial) == 0.4
    assert design_friction(config.load("ellipse")) == 1.0
