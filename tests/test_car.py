"""The car's physical parameters as scenario keys (plant.car, sim.robots.params.CarParams; issue 23
item 2): applied to the MJCF through MjSpec, their documented defaults the model's, their
effect on the lags the formulas of sim/models/jetracer.xml predict, and nothing changed
when they are absent."""

import dataclasses
import math
import re
import tomllib

import mujoco
import numpy as np
import pytest

from ilc.errors import JetracerError
from ilc.update import FeedforwardController
from sim.robots.jetracer.plant import MujocoPlant
from sim.robots.params import DEFAULT_MODEL_PATH, CarParams, PlantParams
from sim.robots.vehicle import VehicleParams
from sim.scenario import config
from sim.validation.validate import ValidationGrid, run_lags, run_speed_step
from tests.conftest import run_cli

VEH = VehicleParams()
# the test car of issue 23: chassis +35 %, motors -13 %, trim 0.02 rad
TEST_CAR = CarParams(chassis_mass=1.35, motor_kv=0.003 * 0.87, steering_trim=0.02)


def _plant(car: CarParams | None) -> MujocoPlant:
    return MujocoPlant(VEH, PlantParams(kind="mujoco", car=car))


def _trial(car: CarParams | None) -> np.ndarray:
    t = np.arange(120) * 0.06
    u = np.column_stack([np.full(len(t), 0.4), 0.4 * np.sin(t / 3)])
    return _plant(car).play(FeedforwardController(t, u), t, np.zeros(3), 1).pose


def test_documented_defaults_are_the_model_files():
    # Each key's meaning gives the model's value in brackets; read here from the MJCF itself
    # through MjSpec (the elements named in apply_car), not from the plant.
    spec = mujoco.MjSpec.from_file(str(DEFAULT_MODEL_PATH))
    servo = next(a for a in spec.actuators if a.name == "servo_fl")
    motor = next(a for a in spec.actuators if a.name == "motor_rl")
    chassis = spec.body("chassis")
    model = {
        "chassis_mass": chassis.mass,
        "chassis_com_x": chassis.ipos[0],
        "chassis_com_y": chassis.ipos[1],
        "chassis_com_z": chassis.ipos[2],
        "motor_kv": motor.gainprm[0],
        "motor_torque": motor.forcerange[1],
        "servo_kp": servo.gainprm[0],
        "servo_damping": spec.joint("steer_fl").damping[0],
        "servo_torque": servo.forcerange[1],
        "steering_trim": servo.biasprm[0] / servo.gainprm[0],
        "wheel_radius": spec.geom("tyre_rl").size[0],
        "tyre_friction": 1.0,  # a factor on the floor's mu: 1 is the model's own contact
    }
    for f in dataclasses.fields(CarParams):
        value = float(re.search(r"\((-?[0-9.]+)[;)]", f.metadata["doc"]).group(1))
        assert value == pytest.approx(model[f.name], abs=1e-12), f.name
    assert dataclasses.asdict(_plant(None).car) == pytest.approx(model)


def test_absent_keys_and_the_models_own_values_give_the_same_bits():
    # Without plant.car the MJCF is compiled from the file as before; an empty [plant.car]
    # or one that sets every key to the model's value goes through MjSpec: the same trial,
    # bit for bit.
    plain = _trial(None)
    assert np.array_equal(plain, _trial(CarParams()))
    assert np.array_equal(plain, _trial(_plant(None).car))
    assert not np.array_equal(plain, _trial(CarParams(chassis_mass=1.0001)))


def test_trim_mass_motor_and_radius_act_as_the_model_says():
    grid = ValidationGrid()

    def lags(car):
        params = PlantParams(kind="mujoco", car=car)
        return run_lags(VEH, params, run_speed_step(VEH, params, grid))

    base, test, big = lags(None), lags(TEST_CAR), lags(CarParams(wheel_radius=0.036))
    # trim: the servo's force kp (ctrl + trim - q) holds the wheels at q = trim on a straight
    # command (jetracer.xml, servos; measured 0.0199998 rad)
    assert test.trim == pytest.approx(0.02, abs=1e-5) and abs(base.trim) < 1e-9
    # speed lag (M r^2 + I_spin) / (2 kv) (jetracer.xml, rear drive): the 63 % time of the
    # step agrees with it within 3 % (measured 1.9 % and 2.0 %: the first-order formula
    # leaves out the tyres' slip), and the ratio of the two cars' lags is the ratio of
    # M_eff / kv within 0.5 % (measured 0.1 %)
    for r in (base, test):
        assert r.tau_v == pytest.approx(r.tau_v_predicted, rel=0.03)
    assert test.tau_v / base.tau_v == pytest.approx(
        test.tau_v_predicted / base.tau_v_predicted, rel=5e-3
    )
    # steering lag: jetracer.xml's knuckle comment measured 63 % of a 0.02 rad step in 18 ms
    assert base.tau_delta == pytest.approx(0.018, abs=1e-3)
    assert base.tau_delta_predicted == pytest.approx(0.032 / 2.0)
    # wheel radius: the drive converts with the file's 0.033 m, so the steady speed scales
    # with r / 0.033 (measured 1.0793 against 0.9891 x 0.036 / 0.033 = 1.0790)
    assert big.speed_gain / base.speed_gain == pytest.approx(0.036 / 0.033, rel=1e-3)


def test_tyre_friction_scales_the_floor_mu():
    p = MujocoPlant(VEH, PlantParams(kind="mujoco", friction=0.5, car=CarParams(tyre_friction=0.8)))
    p.reset(np.zeros(3), trial=1)
    tyres = [p.model.geom(f"tyre_{w}").id for w in ("fl", "fr", "rl", "rr")]
    assert p.model.geom_friction[tyres, 0] == pytest.approx([0.4] * 4, abs=0)


def test_car_table_and_car_file_in_a_scenario(tmp_path):
    car = tmp_path / "mycar.toml"
    car.write_text("chassis_mass = 1.35\nsteering_trim = 0.02\n")
    f = tmp_path / "s.toml"
    f.write_text('base = "ellipse_robot"\n[plant]\ncar = "mycar.toml"\n')
    s = config.load(str(f))
    assert s.plant.car == CarParams(chassis_mass=1.35, steering_trim=0.02)
    inline = config.load("ellipse_robot", {"plant.car.chassis_mass": 1.35})
    assert inline.plant.car == CarParams(chassis_mass=1.35)
    # the resolved scenario states the car in full and reads back to the same scenario
    again = config.parse(tomllib.loads(config.to_toml(s.to_dict())))
    assert again.plant == s.plant
    # a run directory's scenario.toml keeps the file, made absolute
    assert f'car = "{car}"' in config.scenario_file(s)
    assert config.load("ellipse_robot").plant.car is None


@pytest.mark.parametrize(
    ("sets", "match"),
    [
        ({"plant.car.mass": 1.0}, "unknown key 'plant.car.mass'"),
        ({"plant.car.chassis_mass": 500.0}, "plant.car.chassis_mass"),
        ({"plant.car.steering_trim": 0.5}, "plant.car.steering_trim"),
        ({"plant.car.motor_kv": -1.0}, "plant.car.motor_kv must lie in"),
        ({"plant.car.servo_kp": "stiff"}, "plant.car.servo_kp must be a number"),
        ({"plant.car": "nosuch.toml"}, "car file .*nosuch.toml not found"),
        ({"plant.kind": "kinematic", "plant.car.chassis_mass": 1.2}, "applies to the mujoco"),
    ],
)
def test_bad_car_keys_name_the_key(sets, match):
    with pytest.raises(JetracerError, match=match):
        config.load("ellipse_robot", sets)


def test_bad_car_file_one_line_exit_2(tmp_path):
    car = tmp_path / "car.toml"
    car.write_text("chassis_mas = 1.3\n")
    out = tmp_path / "out"
    r = run_cli("run", "ellipse_robot", "--set", f'plant.car="{car}"', "--out", str(out))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "unknown key 'chassis_mas'" in r.stderr
    assert not out.exists()


def test_a_heavier_car_is_a_different_car_in_the_lag_model_sense():
    # the whole car's CoG site follows the chassis' mass (sideslip is measured there)
    p = _plant(CarParams(chassis_mass=2.0))
    m = p.model
    com = (2.0 * -0.021 + 0.12 * 0.075 + 0.08 * -0.075) / 2.2  # jetracer.xml header's sum
    assert m.site("cog").pos[0] == pytest.approx(com, abs=1e-12)
    assert float(np.sum(m.body_mass)) == pytest.approx(2.2)
    assert math.isclose(m.body_inertia[m.body("chassis").id][0], 2 * 0.00267)


def test_validate_model_refuses_a_bad_car_in_one_line(tmp_path):
    for args in (
        ["--set", "plant.car.steering_trim=5"],
        ["--set", "plant.friction=0.5"],
        ["--car", str(tmp_path / "none.toml")],
    ):
        r = run_cli("validate-model", *args, "--out", str(tmp_path / "out"))
        assert r.returncode == 2 and "Traceback" not in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "out").exists()


def test_the_friction_check_sees_the_tyres_grip():
    """The reference's friction-circle check (docs/theory.md's mu g bound on the lateral
    acceleration v^2 kappa) uses the contact's mu, tyre_friction x the floor's, as the
    plant does. ellipse_fast's ellipse (a = 2 m, b = 1 m, T = 12 s) needs, at the ends of
    its major axis, v^2 kappa = a (2 pi / T)^2 = 0.548 m/s^2 = 0.0559 g; a grip of 0.05
    on a mu = 1 floor cannot give it, 0.06 can."""
    from sim.run import build, runner

    def fast(grip: float):
        return config.load("ellipse_fast", {"plant.car.tyre_friction": grip})

    with pytest.raises(JetracerError, match="infeasible.*lateral_accel"):
        runner.prepare(fast(0.05))
    assert build.design_friction(fast(0.06)) == pytest.approx(0.06)
    assert build.design_friction(config.load("ellipse_fast")) == 1.0
    wet = config.load("ellipse_wet", {"plant.car.tyre_friction": 0.5})
    floor = [p.friction for p in config.load("ellipse_wet").plant.patches]
    assert [p.friction for p in build.feasibility_patches(wet)] == [0.5 * f for f in floor]
