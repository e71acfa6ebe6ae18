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
    from sim.params import PlantParams
    from sim.validate import ValidationGrid, run_speed_step
    from sim.vehicle import VehicleParams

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
