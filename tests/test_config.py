"""Scenario files: strict validation (issue 3 item 6), defaults resolved once."""

import dataclasses
import importlib
import math
import tomllib

import pytest

from ilc.errors import JetracerError
from sim.scenario import config


def test_issue_example_parses_and_resolves():
    text = """
name = "my-ellipse"
[reference]
kind = "ellipse"
a = 2.0
b = 1.0
alpha_deg = 25.0
duration = 6.283185307
[initial_input]
v = 1.0
omega = 1.0
[ilc]
trials = 30
sectors = 4
vertices_per_sector = 1
lemma = 2
[plant]
kind = "kinematic"
control_period = 0.02
"""
    s = config.parse(tomllib.loads(text))
    assert s.name == "my-ellipse" and s.ilc.trials == 30 and s.plant.limits is False
    assert s.initial_input.omega_flip_at is None


def test_resolved_scenario_round_trips_through_toml():
    for name in config.BUILTINS:
        s = config.load(name)
        again = config.parse(tomllib.loads(config.to_toml(s.to_dict())))
        assert dataclasses.replace(again, source=s.source) == s


def test_paper_initial_inputs():
    # docs/theory.md §7: ellipse v = omega = 1; Lissajous omega = +1 then -1 at pi (T = 2 pi).
    e = config.load("ellipse").initial_input
    assert (e.v, e.omega, e.omega_flip_at) == (1.0, 1.0, None)
    li = config.load("lissajous").initial_input
    assert li.v == 1.0 and li.omega == 1.0 and li.omega_flip_at == pytest.approx(math.pi)
    # Scaled with T: the same path in twice the time starts at half the rates.
    slow = config.load("ellipse", {"reference.duration": 4 * math.pi}).initial_input
    assert slow.v == pytest.approx(0.5) and slow.omega == pytest.approx(0.5)


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"colour": 1}, "unknown key 'colour'"),
        ({"plant": {"frction": 0.5}}, "unknown key 'plant.frction'"),
        ({"plant": {"friction": -0.3}}, "plant.friction must lie in"),
        ({"plant": {"friction": "dry"}}, "plant.friction must be a number"),
        ({"plant": {"kind": "gazebo"}}, "plant.kind 'gazebo' is unknown"),
        ({"ilc": {"trials": 0}}, "ilc.trials must lie in"),
        ({"ilc": {"trials": 2.5}}, "ilc.trials must be an integer"),
        ({"ilc": {"lemma": 4}}, "ilc.lemma must be 2 or 3"),
        ({"ilc": {"sectors": 0}}, "ilc.sectors must lie in"),
        ({"reference": {"kind": "circle"}}, "reference.kind 'circle' is unknown"),
        ({"reference": {"kind": "u_shape", "a": 1.0}}, "reference.a does not apply"),
        ({"reference": {"duration": -1.0}}, "reference.duration must lie in"),
        ({"reference": {"kind": "waypoints"}}, "reference.file is required"),
        ({"plant": {"patches": [{"x_min": 0}]}}, "missing key 'plant.patches\\[0\\].x_max'"),
        ({"plant": {"kind": "mujoco", "limits": False}}, "impossible on the mujoco plant"),
        ({"allow_infeasible": "yes"}, "allow_infeasible must be true or false"),
        ({"initial_input": {"omega_flip_at": 99.0}}, "omega_flip_at must lie in"),
    ],
)
def test_bad_values_name_the_key(raw, match):
    with pytest.raises(JetracerError, match=match):
        config.parse(raw)


def test_bad_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant\nkind = 1")
    with pytest.raises(JetracerError, match="not valid TOML"):
        config.load(str(bad))
    with pytest.raises(JetracerError, match="not found"):
        config.load(str(tmp_path / "missing.toml"))
    with pytest.raises(JetracerError, match="neither a built-in"):
        config.load("no-such-scenario")


def test_dotted_overrides_and_assignments():
    assert config.parse_assignment("plant.friction=0.5") == ("plant.friction", 0.5)
    assert config.parse_assignment("ilc.gains=paper") == ("ilc.gains", "paper")
    assert config.parse_assignment("plant.friction_per_trial=[1, 0.5]")[1] == [1, 0.5]
    s = config.load("ellipse", {"plant.friction": 0.4, "ilc.trials": 3})
    assert s.plant.friction == 0.4 and s.ilc.trials == 3
    with pytest.raises(JetracerError, match="KEY=VALUE"):
        config.parse_assignment("oops")


def test_key_table_documents_every_key():
    keys = {row[0] for row in config.key_table()}
    for section, cls in config.SECTIONS.items():
        for f in dataclasses.fields(cls):
            if f.init and not f.metadata.get("internal"):
                assert f"{section}.{f.name}" in keys
    from ilc.laws import LAW_OPTIONS

    for cls in LAW_OPTIONS.values():  # [ilc.options], typed by the law
        for f in dataclasses.fields(cls):
            assert f"ilc.options.{f.name}" in keys
    assert all(row[3] for row in config.key_table())


# Each rule that relates two sections has one home next to the code that would fail; the
# scenario check (sim.scenario.config.resolve) calls that function, so a scenario is refused with
# the
# owner's words before anything runs (issue 26 item 3: "every rule in one home").
ONE_HOME_RULES = {
    # the Q-filter's Butterworth below the Nyquist frequency 1 / (2 * 0.02 s) = 25 Hz
    "nyquist": (
        "ilc/options.py",
        "check_q_filter_cutoff",
        (30.0, 0.02),
        {"ilc.options.q_filter_cutoff_hz": 30.0},
        "below the Nyquist frequency",
    ),
    # camera frames every 10 ms on the 20 ms loop: every other frame never seen
    "camera period": (
        "sim/robots/measurement.py",
        "check_frame_period",
        (0.01, 0.02),
        {"measurement.enabled": True, "plant.integrator": "fixed", "measurement.period": 0.01},
        "must be >= plant.control_period",
    ),
    # the lag fit of trial 1 needs 8 samples (ilc.identify.MIN_N); 2 pi s at 1 s has 7
    "identify": (
        "ilc/laws.py",
        "check_lag_options",
        ("noilc_box", "lag", None, 7),
        {"plant.kind": "mujoco", "plant.control_period": 1.0},
        "identifies the car's lags from trial 1",
    ),
    "sector keys": (
        "ilc/sectors.py",
        "make_partition",
        (4, 2, [0.5, 2.0, 3.5, 5.0]),
        {"ilc.vertices_per_sector": 2, "ilc.vertex_angles": [0.5, 2.0, 3.5, 5.0]},
        "vertices_per_sector or vertex_angles, not both",
    ),
}


@pytest.mark.parametrize("rule", list(ONE_HOME_RULES))
def test_a_rule_is_checked_in_one_place_the_owner_s(rule):
    from pathlib import Path

    from ilc.laws import NoilcBoxOptions

    owner, fn, args, over, phrase = ONE_HOME_RULES[rule]
    root = Path(config.__file__).resolve().parents[2]  # sim/scenario/config.py -> the checkout
    module = importlib.import_module(owner.removesuffix(".py").replace("/", "."))
    check = getattr(module, fn)
    assert getattr(config, fn) is check  # the scenario check calls the owner's function
    args = tuple(NoilcBoxOptions() if a is None else a for a in args)
    with pytest.raises(JetracerError) as own:
        check(*args)
    with pytest.raises(JetracerError) as scenario:
        config.load("ellipse", over)
    # the same one line: "<scenario>: <the owner's message>"
    assert str(scenario.value).endswith(": " + str(own.value)), (scenario.value, own.value)
    assert phrase in str(own.value) and "\n" not in str(own.value)
    homes = [
        str(p.relative_to(root))
        for pkg in ("ilc", "sim", "scenarios")
        for p in sorted((root / pkg).rglob("*.py"))
        if phrase in p.read_text()
    ]
    assert homes == [owner], homes


def test_one_default_of_the_vertices_per_sector():
    # The paper's single polytope (N = 1) has 4 vertices, at pi/4, 3pi/4, 5pi/4, 7pi/4; with
    # more sectors one vertex, the centre. The scenario and the design (ilc.design,
    # `jetracer-ilc design`) take it from one place, ilc.sectors.default_vertices_per_sector.
    from ilc.sectors import make_partition

    single = make_partition(1).sectors[0].vertices
    assert single == pytest.approx([math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4])
    assert [len(s.vertices) for s in make_partition(4).sectors] == [1, 1, 1, 1]
    for n, m in ((1, 4), (2, 1), (4, 1)):
        assert config.load("ellipse", {"ilc.sectors": n}).ilc.vertices_per_sector == m


def test_the_camera_plant_refuses_fast_frames_with_the_scenario_s_rule():
    # A plant built without a scenario (the Python API) keeps the rule: the same function.
    from sim.robots.kinematic import KinematicPlant
    from sim.robots.measurement import MeasuredPlant, check_frame_period
    from sim.robots.params import MeasurementParams, PlantParams
    from sim.robots.vehicle import VehicleParams

    with pytest.raises(JetracerError) as own:
        check_frame_period(0.01, 0.02)
    plant = KinematicPlant(VehicleParams(), PlantParams(control_period=0.02))
    with pytest.raises(JetracerError) as built:
        MeasuredPlant(plant, MeasurementParams(enabled=True, period=0.01))
    assert str(built.value) == str(own.value)
