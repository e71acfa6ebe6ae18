"""The kinematic plant (eq. 23): exact ZOH arcs, RK45 with the law in the RHS, limits."""

import numpy as np

from ilc.update import FeedforwardController
from sim.robots.kinematic import KinematicPlant, arc_step
from sim.robots.params import PlantParams
from sim.robots.vehicle import VehicleParams


def test_arc_step_is_exact_circle():
    # Constant v, omega: a circle of radius v / omega; after a quarter period the car has
    # turned 90 deg and sits at (R, R) from a start at the origin heading +x.
    v, w = 0.5, 0.25
    T = (np.pi / 2) / w
    p = arc_step(np.zeros(3), v, w, T)
    np.testing.assert_allclose(p, [v / w, v / w, np.pi / 2], atol=1e-12)
    # Straight line.
    np.testing.assert_allclose(arc_step(np.zeros(3), 1.0, 0.0, 2.0), [2, 0, 0], atol=1e-15)


def test_rk45_matches_the_closed_form_for_a_smooth_input():
    # v = 1, omega = cos t gives theta = sin t exactly and x, y as quadratures of
    # cos(sin t), sin(sin t). RK45 at rtol 1e-8, atol 1e-10 (the plant's defaults) must be
    # within 1e-7 over 5 s.
    from scipy.integrate import quad

    time = np.arange(0, 101) * 0.05

    def law(t, x):
        return np.array([1.0, np.cos(t)])

    rk = KinematicPlant(params=PlantParams(control_period=0.05, integrator="rk45"))
    st, cmd, applied, sat = rk.simulate(law, time, np.zeros(3))
    np.testing.assert_allclose(st[:, 2], np.sin(time), atol=1e-7)
    x = [quad(lambda s: np.cos(np.sin(s)), 0, t, epsabs=1e-12)[0] for t in time[::20]]
    y = [quad(lambda s: np.sin(np.sin(s)), 0, t, epsabs=1e-12)[0] for t in time[::20]]
    np.testing.assert_allclose(st[::20, 0], x, atol=1e-7)
    np.testing.assert_allclose(st[::20, 1], y, atol=1e-7)
    np.testing.assert_allclose(cmd[:, 1], np.cos(time))
    assert not sat.any()


def test_steering_limit_clips_omega():
    # |delta| <= delta_max means |omega| <= v tan(delta_max) / L (docs/theory.md §2).
    veh = VehicleParams()
    plant = KinematicPlant(veh, PlantParams(integrator="fixed", limits=True))
    plant.reset(np.zeros(3), 1)
    r = plant.step(np.array([0.5, 10.0]))
    assert r.saturated
    np.testing.assert_allclose(r.applied[1], 0.5 * np.tan(veh.delta_max) / veh.wheelbase)
    np.testing.assert_allclose(r.extras["delta"], veh.delta_max)
    r = plant.step(np.array([9.0, 0.0]))
    assert r.saturated and r.applied[0] == veh.v_max


def test_unicycle_has_no_limits():
    plant = KinematicPlant(params=PlantParams(integrator="fixed"))
    plant.reset(np.zeros(3), 1)
    r = plant.step(np.array([0.5, 10.0]))
    assert not r.saturated and r.applied[1] == 10.0


def test_feedforward_controller_interpolates_between_samples():
    c = FeedforwardController(np.array([0.0, 1.0, 2.0]), np.array([[0, 0], [1, 2], [3, 4.0]]))
    np.testing.assert_allclose(c(0.5, None), [0.5, 1.0])
    np.testing.assert_allclose(c(2.0, None), [3, 4])
    np.testing.assert_allclose(c(5.0, None), [3, 4])
