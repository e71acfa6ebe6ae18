"""The steering characteristic against speed (sim/lab/steering_speed.py) from calibrate's
constant-steering circles logged by a 2 mm / 0.01 rad camera, against the kinematic radius
check of validate-model (sim/validation/validate.py run_circle: the same car's steady
circle, noise-free rear-axle poses, 3 s settled): the paper's "velocity-dependent steering
angle relation" (Sec. 6.2)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from sim.lab.calibration import calibration_runs
from sim.lab.fit_car import LoggedTrial, camera_log
from sim.lab.robot_loop import played_input
from sim.lab.steering_speed import report_lines, speed_dependence
from sim.run import build
from sim.scenario import config
from sim.validation.validate import SingleTrack, ValidationGrid, run_circle

CAMERA = {
    "measurement.enabled": True,
    "measurement.noise_xy": 0.002,
    "measurement.noise_theta": 0.01,
    "measurement.drop_rate": 0.05,
}


def circles(keys: dict) -> tuple[list, float, tuple[float, float]]:
    """calibrate's circle_left and circle_right on the car of `keys`, through the camera;
    and validate-model's driven steering angle atan(L / R) at its two speeds."""
    s = config.load("ellipse_robot", keys)
    cam = config.load("ellipse_robot", {**keys, **CAMERA})
    L = s.vehicle.wheelbase
    trials = []
    runs = {r.name: r for r in calibration_runs(s.vehicle, 0.06)}
    for name in ("circle_left", "circle_right"):
        run = runs[name]
        time = 0.06 * np.arange(len(run.schedule.time) + 1)
        u = played_input(run.schedule, time, L, name)
        t, pose = camera_log(cam, time, u, run.start, trial=1)
        pose[:, 2] = np.unwrap(pose[:, 2])
        trials.append(LoggedTrial(Path(name), Path(name), t, pose, time, u))
    plant = build.true_plant(s)
    steer = float(runs["circle_left"].schedule.delta[0])
    v_lo, v_hi = (float(v) for v in np.unique(runs["circle_left"].schedule.v)[1:])
    ref = tuple(
        math.atan(L / run_circle(plant, v, steer, ValidationGrid()).radius) for v in (v_lo, v_hi)
    )
    return trials, L, ref


def single_track(keys: dict, speeds: tuple[float, float]) -> tuple[float, float]:
    """The driven steering angle atan(L kappa) at the rear axle at these rear-axle speeds,
    from the linear single-track model with the drive's yaw damping (SingleTrack: Rajamani
    2012 ch. 3 plus the rear motors' yaw moment), calibrate's 18 deg through the Ackermann
    axle angle: the theory, no simulation."""
    s = config.load("ellipse_robot", keys)
    st = SingleTrack.of(build.true_plant(s), s.tyre)
    steer = st.axle_steer(0.6 * s.vehicle.delta_max)
    out = []
    for v_rear in speeds:
        v = v_rear  # the CoG speed that gives this rear-axle speed (fixed point)
        for _ in range(30):
            r, beta = st.steady_state(v, steer)
            vr = math.hypot(v * math.cos(beta), v * math.sin(beta) - st.l_r * r)
            v *= v_rear / vr
        out.append(math.atan((st.l_f + st.l_r) * r / vr))
    return out[0], out[1]


@pytest.mark.parametrize("keys", [{}, {"tyre.model": "dugoff"}], ids=["native", "tyre"])
def test_steering_against_speed_matches_the_radius_check(keys):
    trials, L, (d_lo, d_hi) = circles(keys)
    res = speed_dependence(trials, L)
    assert [(c.trial, np.sign(c.lo.delta_cmd)) for c in res] == [(1, 1.0), (2, -1.0)]
    expected = d_hi - d_lo  # rad, left turn; the right one mirrors it
    for c, sign in zip(res, (1.0, -1.0), strict=True):
        # camera noise alone: se(R) ~ 2 mm / sqrt(N) on N ~ 74 and 30 frames of 5 and 3 rad of
        # arc, i.e. 0.15-0.35 mrad of delta_eff each; the estimate within 3 of its s.e.
        assert 0.1e-3 < c.lo.delta_eff_se < 0.4e-3 and 0.1e-3 < c.hi.delta_eff_se < 0.5e-3
        assert abs(c.difference - sign * expected) < 3.0 * c.difference_se
        # and each speed's angle against the radius check's (no trim on these cars)
        assert abs(sign * c.lo.delta_eff - d_lo) < 3.0 * c.lo.delta_eff_se
        assert abs(sign * c.hi.delta_eff - d_hi) < 3.0 * c.hi.delta_eff_se
    if keys:
        # Dugoff tyres (docs/tyre_model.md): understeer of 0.81 deg from 0.5 to 2 m/s^2,
        # 40 x its s.e.: resolved
        assert expected < -0.01
        assert all(c.differs and c.understeer_gradient > 0 for c in res)
        # the single-track model: -0.819 deg (-0.207 deg of it K_us = 0.0020 s^2/m, the rest
        # the drive's yaw damping); it leaves out the front forces' cos(delta) projection,
        # 4-5 % at 0.31 rad (TyreGrid's docstring): 5 % of it, plus 3 s.e.
        lo, hi = single_track(keys, (res[0].lo.speed, res[0].hi.speed))
        for c, sign in zip(res, (1.0, -1.0), strict=True):
            assert abs(sign * c.difference - (hi - lo)) < 0.05 * abs(hi - lo) + 3 * c.difference_se
    else:
        # native soft contacts creep, nearly kinematic (docs/theory.md): 0.02 deg of
        # understeer, about 1 s.e. of one lap each: the check must not claim more
        assert -0.5e-3 < expected < 0
        assert all(abs(c.z) < 3.0 for c in res)
        # the creep as theory: every contact slides sideways at v_c = a_y T / 2 (T = solref[0]
        # = 0.02 s, MuJoCo's default; docs/theory.md), which leaves the yaw rate alone at
        # the rear axle and turns the steered front by v_c (1 - cos d) / cos d: kappa falls
        # by v kappa (T / 2) tan(d / 2), delta_eff by sin d cos d of that relative change,
        # -0.027 deg from 0.48 to 0.95 m/s. The radius check gives 0.79 x that (a first-order
        # rule for a soft contact of elliptic cone and impratio 10): 0.6-1.0 x, and the
        # camera's estimate within 3 s.e. of it
        d = res[0].lo.delta_cmd
        kap = math.tan(d) / L
        creep = (
            -math.sin(d)
            * math.cos(d)
            * 0.01
            * math.tan(d / 2)
            * kap
            * (res[0].hi.speed - res[0].lo.speed)
        )
        assert 0.6 < expected / creep < 1.0
        for c, sign in zip(res, (1.0, -1.0), strict=True):
            assert abs(sign * c.difference - creep) < 3.0 * c.difference_se
    text = "\n".join(report_lines(res))
    assert "z = " in text
    if keys:
        assert text.count("differs beyond its uncertainty") == 2


def test_no_circles_no_report():
    trials, L, _ = circles({})
    straight = trials[0]
    u = straight.u.copy()
    u[:, 1] = 0.0
    assert speed_dependence([dataclasses.replace(straight, u=u)], L) == ()
    assert report_lines(()) == []
