"""Identification of the lag model from one trial (ilc/identify.py, jetracer-ilc identify)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_scenario

from ilc.identify import identify, period_mean_speed
from ilc.lag import LagModel, simulate

DT = 0.06  # s, the robot's control period
L = 0.15  # m


def test_period_mean_speed_is_the_exact_mean_of_the_lag():
    # A unit step through tau = 0.2 s, delay 0.03 s: v(t) = 1 - exp(-(t - d)/tau) for t > d,
    # whose mean over [0, dt] is (dt - d - tau (1 - exp(-(dt - d)/tau))) / dt (by hand).
    v = period_mean_speed(np.ones(3), DT, 0.2, 0.03)
    h = DT - 0.03
    assert v[0] == pytest.approx((h - 0.2 * (1 - math.exp(-h / 0.2))) / DT, rel=1e-12)


def test_identify_recovers_a_known_lag_model():
    # Poses simulated by the lag model itself (exact ZOH), at 60 ms: the fit must return the
    # parameters it was made with. Tolerance 1 % (the yaw fit's period mean of tan(delta) is
    # Simpson's rule, ~1e-6; the rest is the optimiser's stopping rule).
    true = LagModel(tau_v=0.22, delay_v=0.03, tau_delta=0.02, yaw_gain=0.97, wheelbase=L)
    t = np.arange(120) * DT
    v = np.clip(0.3 + 0.4 * t, 0, 1.2) + 0.1 * np.sin(2.0 * t)
    d = 0.3 * np.sin(0.7 * t) + 0.05 * np.sign(np.sin(3.1 * t))
    xs = simulate(true, np.column_stack([v, d]), DT, np.zeros(5))
    omega = v * np.tan(d) / L  # the (v, omega) command that the plant turns into delta = d
    u = np.column_stack([v, omega])
    fit = identify(xs[:, :3], np.vstack([u, u[-1:]]), DT, L)  # the last row is never used
    for name in ("tau_v", "delay_v", "tau_delta", "yaw_gain"):
        assert getattr(fit.model, name) == pytest.approx(getattr(true, name), rel=1e-2), name
    assert fit.prediction_error < 1e-3 < fit.kinematic_prediction_error


def test_kinematic_plant_has_no_lag():
    # On the kinematic plant (eq. 23, exact arcs at 60 ms) the data are the bicycle's own:
    # every time constant fits to 0 (a fit below 1 us is reported as 0, the resolution of
    # the optimiser on exact data) and the yaw gain to 1 within 1e-9.
    prep, res = run_scenario(
        "ellipse",
        {"ilc.trials": 1, "plant.integrator": "fixed", "plant.control_period": DT},
    )
    tr = res.trials[0]
    fit = identify(tr.state, tr.extras["applied_input"], DT, L)
    assert fit.model.tau_v == 0.0 and fit.model.delay_v == 0.0 and fit.model.tau_delta == 0.0
    assert fit.model.yaw_gain == pytest.approx(1.0, abs=1e-9)
    assert fit.prediction_error < 1e-6


def test_mujoco_speed_tau_agrees_with_validate_models_speed_step(cli, tmp_path):
    # Issue 12: the speed tau fitted from one 60 ms trial of the car (the paper's ellipse from
    # rest with its u_1 = (1, 1), a speed step) agrees within 15 % with the tau of
    # validate-model's straight-line speed step, rise time (10 -> 90 %) / ln 9 for a
    # first-order lag. Measured: 0.249 s against 0.236 s (+6 %).
    from sim.robots.params import PlantParams
    from sim.robots.vehicle import VehicleParams
    from sim.validation.validate import ValidationGrid, run_speed_step

    params = PlantParams(kind="mujoco", control_period=DT)
    step = run_speed_step(VehicleParams(), params, ValidationGrid())
    tau_step = step.rise_time / math.log(9.0)
    out = tmp_path / "run"
    done = cli(
        "run", "ellipse", "--plant", "mujoco", "--set", "ilc.law=dlrp", "--trials", "1",
        "--no-recording",
        "--no-figures", "--quiet", "--out", str(out),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    got = cli("identify", str(out), "--json")
    assert got.returncode == 0, got.stderr
    fit = json.loads(got.stdout)
    assert fit["model"]["tau_v"] == pytest.approx(tau_step, rel=0.15)
    # the lags explain most of what the kinematic model misses over the trial
    assert fit["prediction_error"] < 0.5 * fit["kinematic_prediction_error"]
    table = cli("identify", str(out))
    assert table.returncode == 0 and "tau_v" in table.stdout
    bad = cli("identify", str(out), "--trial", "2")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "trials 1..1" in bad.stderr


# -- identify_trials: what a real car has, fitted to several trials at once -------------------


def _lag_trials(true, n_trials=2):
    """Poses simulated by the lag model itself from rest, the servo at its trim (as the car
    stands), for commands that vary speed and steering both ways."""
    from ilc.identify import LoggedTrial

    out = []
    t = np.arange(150) * DT
    for k in range(n_trials):
        v = np.clip(0.3 + 0.4 * t, 0, 1.0 + 0.2 * k) + 0.1 * np.sin((2.0 + k) * t)
        d = 0.3 * np.sin((0.7 + 0.2 * k) * t) + 0.05 * np.sign(np.sin(3.1 * t))
        xs = simulate(
            true, np.column_stack([v, d]), DT, np.array([0, 0, 0, 0, true.steering_offset])
        )
        u = np.column_stack([v, v * np.tan(d) / L])
        out.append(LoggedTrial(xs[:, :3], np.vstack([u, u[-1:]])))
    return out


def test_identify_trials_recovers_a_known_car():
    # Data made by the lag model with every offset (trim, drive gain, dead band): the fit
    # returns the parameters it was made with (1 % as for identify; the trim to 1e-4 rad),
    # predicts both trials to 1 mm and calls the model good.
    from ilc.identify import identify_trials

    true = LagModel(0.22, 0.03, 0.02, 0.97, L, steering_offset=0.02, speed_gain=0.9, dead_band=0.05)
    fit = identify_trials(_lag_trials(true), DT, L)
    for name in ("tau_v", "delay_v", "tau_delta", "yaw_gain", "speed_gain", "dead_band"):
        assert getattr(fit.model, name) == pytest.approx(getattr(true, name), rel=1e-2), name
    assert fit.model.steering_offset == pytest.approx(0.02, abs=1e-4)
    assert max(fit.prediction_errors) < 1e-3 and fit.predicts_well
    assert fit.n_trials == 2 and fit.n_periods == 2 * 150


def _car_trials(car, friction=1.0, noise=True, seed=7):
    """Two trials of a MuJoCo car played open loop from rest: ellipse_robot's reference
    (v, omega) and the same at 0.8 x its speed, seen by issue 23's camera (2 mm and
    0.01 rad Gaussian noise per frame, seeded) when `noise`."""
    from ilc.identify import LoggedTrial
    from ilc.update import FeedforwardController
    from sim.robots.jetracer.plant import MujocoPlant
    from sim.robots.params import PlantParams
    from sim.robots.vehicle import VehicleParams
    from sim.scenario import config
    from sim.scenario.references import build_reference, time_grid

    ref = build_reference(config.load("ellipse_robot").reference)
    t = time_grid(ref.duration, DT)
    r = ref.sample(t)
    plant = MujocoPlant(VehicleParams(), PlantParams(kind="mujoco", friction=friction, car=car))
    rng = np.random.default_rng(seed)
    out = []
    for scale in (1.0, 0.8):
        u = scale * np.column_stack([r.speed, r.omega])
        played = plant.play(FeedforwardController(t, u), t, r.state[0], 1)
        pose = played.pose.copy()
        if noise:
            pose[:, :2] += rng.normal(0.0, 0.002, pose[:, :2].shape)
            pose[:, 2] += rng.normal(0.0, 0.01, len(pose))
        out.append(LoggedTrial(pose, played.applied))
    return out


def test_identify_trials_finds_the_trim_of_a_car_it_was_not_told():
    # Issue 23's first car as plant.car keys (chassis +35 %, motors -13 %, trim 0.02 rad),
    # through the camera: the fitted trim lies within 3 of its standard errors of the trim
    # the test set (measured 0.0243 +- 0.0050, +0.85 sigma), and the model predicts each
    # trial within 10 cm (measured 4.6 and 4.0 cm; the plain bicycle 73 cm RMS over both).
    from ilc.identify import identify_trials
    from sim.robots.params import CarParams

    car = CarParams(chassis_mass=1.35, motor_kv=0.003 * 0.87, steering_trim=0.02)
    fit = identify_trials(_car_trials(car), DT, L)
    b, se = fit.model.steering_offset, fit.stderr["steering_offset"]
    assert abs(b - 0.02) < 3 * se
    assert max(fit.prediction_errors) < 0.10 < fit.kinematic_prediction_error
    assert fit.predicts_well


def test_the_issues_trimmed_car_is_a_trim_not_a_yaw_gain():
    # Issue 23's second car: chassis 0.85 kg, motors +20 %, trim -0.03 rad, floor mu 0.7.
    # The four-lag fit of one trial takes the trim for a yaw gain (the issue: 0.78, 0.87 m;
    # measured 0.780 and 0.896 m here, without the camera); the full fit finds the trim
    # within 3 sigma (measured -0.0296 +- 0.0031 through the camera, +0.1 sigma) and predicts
    # each trial within 10 cm (measured 6.0 and 5.1 cm).
    from ilc.identify import identify_trials
    from sim.robots.params import CarParams

    car = CarParams(chassis_mass=0.85, motor_kv=0.003 * 1.2, steering_trim=-0.03)
    clean = _car_trials(car, friction=0.7, noise=False)
    old = identify(clean[0].pose, clean[0].command, DT, L)
    assert old.model.yaw_gain == pytest.approx(0.78, abs=0.02)
    assert old.prediction_error > 0.5
    fit = identify_trials(_car_trials(car, friction=0.7), DT, L)
    b, se = fit.model.steering_offset, fit.stderr["steering_offset"]
    assert abs(b + 0.03) < 3 * se
    assert max(fit.prediction_errors) < 0.10 and fit.predicts_well


def test_a_model_of_other_data_predicts_badly():
    # The poses of the test car's trials with the commands mirrored (the log of a car that
    # turned the other way): no lag model explains them, the heading predicted errs by more
    # than the turn it predicts (rho measured 1.066 and 1.072), and the verdict says so.
    from ilc.identify import LoggedTrial, identify_trials
    from sim.robots.params import CarParams

    car = CarParams(chassis_mass=1.35, motor_kv=0.003 * 0.87, steering_trim=0.02)
    wrong = [LoggedTrial(t.pose, t.command * np.array([1.0, -1.0])) for t in _car_trials(car)]
    fit = identify_trials(wrong, DT, L)
    assert fit.predicts_well is False and "PREDICTS BADLY" in fit.verdict


def test_what_one_constant_command_cannot_tell_apart_is_held_at_zero():
    # A steady circle of one constant command, rolling from its start (no transient): the
    # yaw rate g v tan(delta + b) / L of one delta cannot separate b from g: the trim's
    # standard error exceeds its whole range, so it is held at 0 and said so (the dead band,
    # as unknowable from one speed, fits to its bound 0), and the model still predicts the
    # trial.
    from ilc.identify import LoggedTrial, identify_trials

    true = LagModel(0.22, 0.0, 0.02, 0.97, L)
    w = 0.97 * 0.5 * math.tan(0.2) / L
    u = np.tile([0.5, 0.5 * math.tan(0.2) / L], (150, 1))
    xs = simulate(true, np.tile([0.5, 0.2], (149, 1)), DT, np.array([0, 0, 0, 0.5, 0.2]))
    fit = identify_trials([LoggedTrial(xs[:, :3], u, v0=0.5, omega0=w / 0.97)], DT, L)
    assert fit.held == ("steering_offset",) and math.isnan(fit.stderr["steering_offset"])
    assert fit.model.steering_offset == 0.0 and fit.model.dead_band == 0.0
    assert fit.prediction_errors[0] < 1e-6
