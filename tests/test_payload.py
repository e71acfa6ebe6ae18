"""A payload on the MuJoCo car (sim/robots/jetracer/plant.Payload, add_payload)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from conftest import mujoco_plant

from ilc.errors import JetracerError
from sim.robots.jetracer.plant import DEFAULT_MODEL_PATH, Payload
from sim.robots.jetracer.tyre import TyreParams
from sim.robots.vehicle import G, VehicleParams
from sim.validation.validate import SingleTrack, ValidationGrid, run_circle, run_tyre_circle

VEH = VehicleParams()
GRID = ValidationGrid()
DUGOFF = TyreParams(model="dugoff")
BOX = Payload(mass=0.3, offset_x=0.05, offset_y=0.02, offset_z=0.07,
              size_x=0.10, size_y=0.06, size_z=0.04)  # fmt: skip


def test_total_mass_and_centre_of_gravity():
    # sim/models/jetracer.xml header: 1.2 kg with the CoG at (-0.015, 0, 0.030) m in the chassis
    # frame. With 0.3 kg at (0.05, 0.02, 0.07) m the car weighs 1.5 kg and its CoG is the
    # mass-weighted mean; the plant moves site 'cog' there (sideslip is measured at it) and
    # l_r (cog_distance) follows. Exact up to rounding.
    p = mujoco_plant(VEH, payload=BOX)
    m = p.model
    chassis = m.body("chassis").id
    assert m.body_subtreemass[chassis] == pytest.approx(1.5, abs=1e-12)
    cog = (1.2 * np.array([-0.015, 0.0, 0.030]) + 0.3 * np.array([0.05, 0.02, 0.07])) / 1.5
    np.testing.assert_allclose(m.site_pos[m.site("cog").id], cog, atol=1e-12)
    assert p.cog_distance == pytest.approx(cog[0] + 0.075, abs=1e-12)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.subtree_com[chassis], d.site_xpos[m.site("cog").id], atol=1e-12)


def test_inertia_equals_a_welded_body():
    # Parallel-axis theorem, checked independently: the same box as its own body welded to
    # the chassis (MjSpec, MuJoCo's composite inertia) gives the same joint-space mass
    # matrix as the plant's edited chassis inertial, at an arbitrary tilted pose.
    spec = mujoco.MjSpec.from_file(str(DEFAULT_MODEL_PATH))
    box = spec.body("chassis").add_body(name="payload", pos=[BOX.offset_x, BOX.offset_y,
                                                              BOX.offset_z])  # fmt: skip
    box.ipos = [0.0, 0.0, 0.0]  # the box's centre at its body origin (MjSpec: set it)
    box.mass = BOX.mass
    box.inertia = BOX.inertia.tolist()
    box.explicitinertial = True
    ref = spec.compile()
    p = mujoco_plant(VEH, payload=BOX)
    qpos = ref.qpos0.copy()
    qpos[3:7] = np.array([0.9, 0.2, -0.3, 0.25]) / np.linalg.norm([0.9, 0.2, -0.3, 0.25])
    qpos[7:] = [0.3, 0.2, 1.0, -2.0, 0.5, 4.0][: len(qpos) - 7]
    mass = []
    for m in (ref, p.model):
        d = mujoco.MjData(m)
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        mass.append(full)
    np.testing.assert_allclose(mass[1], mass[0], rtol=1e-10, atol=1e-14)


def test_settles_on_the_new_loads():
    # At rest the four normal forces carry (1.2 + 0.3) g, the front axle l_r / L of it.
    p = mujoco_plant(VEH, payload=BOX)
    f = p.reset(np.zeros(3), 1).extras["normal_force"]
    assert f.sum() == pytest.approx(1.5 * G, rel=2e-3)
    assert f[0] + f[1] == pytest.approx(p.cog_distance / p.wheelbase * 1.5 * G, rel=5e-3)
    assert f[0] > f[1]  # the payload sits left of the centre line


def test_still_drives_a_circle():
    # Native tyres, 0.5 kg on the deck: still the kinematic circle at low speed (the
    # issue-#4 band of 3 percent).
    p = mujoco_plant(VEH, payload=Payload(mass=0.5))
    c = run_circle(p, 0.3, 0.3, GRID)
    assert c.failed is None
    assert abs(c.radius_error) <= 0.03


def test_payload_shifts_the_understeer_gradient():
    # K_us = m (l_r / C_f - l_f / C_r) / L rises with mass put ahead of the neutral-steer
    # point (L C_f / (C_f + C_r) = 0.056 m ahead of the rear axle, x = -0.019 m) and falls
    # with mass behind it. With the tyre model at 2 m/s, delta = 0.1 (0.2 g, linear range)
    # a heavier payload ahead (x = +0.06) must turn the car less, one behind (x = -0.06)
    # more, each as the single-track model says within 2 percent.
    runs = {}
    for name, payload in (
        ("none", Payload()),
        ("front 0.3", Payload(mass=0.3, offset_x=0.06)),
        ("front 0.6", Payload(mass=0.6, offset_x=0.06)),
        ("rear 0.6", Payload(mass=0.6, offset_x=-0.06)),
    ):
        p = mujoco_plant(VEH, tyre=DUGOFF, payload=payload)
        st = SingleTrack.of(p, DUGOFF)
        c = run_tyre_circle(p, st, 2.0, 0.1, GRID)
        assert c.steady and c.lateral_accel_mu_g < 0.3
        assert abs(c.yaw_rate_error) <= 0.02, name
        runs[name] = (st.understeer_gradient, c.circle.yaw_rate)
    k = {n: v[0] for n, v in runs.items()}
    r = {n: v[1] for n, v in runs.items()}
    assert k["none"] < k["front 0.3"] < k["front 0.6"] and k["rear 0.6"] < k["none"]
    assert r["none"] > r["front 0.3"] > r["front 0.6"] and r["rear 0.6"] > r["none"]


def test_bad_payloads():
    with pytest.raises(JetracerError, match="payload.mass must be >= 0"):
        Payload(mass=-0.1)
    with pytest.raises(JetracerError, match="payload.offset_x must be a finite number"):
        Payload(mass=0.1, offset_x=math.inf)
    with pytest.raises(JetracerError, match="payload.size_z must be >= 0"):
        Payload(mass=0.1, size_z=-1.0)


def test_config_section_builds_the_payload():
    from sim.run.build import true_plant
    from sim.scenario.config import parse

    s = parse({"plant": {"kind": "mujoco"}, "payload": {"mass": 0.25, "offset_x": -0.02}})
    assert s.payload == Payload(mass=0.25, offset_x=-0.02)  # the section is the runtime object
    p = true_plant(s)
    assert p.payload == Payload(mass=0.25, offset_x=-0.02)
    assert p.model.body_subtreemass[p.model.body("chassis").id] == pytest.approx(1.45)
    with pytest.raises(JetracerError, match="payload applies to the mujoco plant"):
        parse({"payload": {"mass": 0.25}})
