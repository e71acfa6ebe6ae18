"""Bad input under attack (issue 16): names that would be paths, extreme finite values,
resources beyond their cap and keys a plant would ignore are refused before anything is
allocated or written, with one line naming the rule; the contract of the README's
reliability section (docs/reliability.md)."""

import pytest

from ilc.errors import JetracerError
from sim import bounds, config
from sim.sweep import parse_sweep

# (override, words the one-line message must hold)
REFUSED = [
    ({"name": "../../escape"}, "name '../../escape' must not start with '.'"),
    ({"name": "runs/../x"}, "holds '/'"),
    ({"name": "/etc/x"}, "holds '/'"),
    ({"name": ".."}, "must not start with '.'"),
    ({"name": "a\x00b"}, "holds '\\x00'"),
    ({"name": "two\nlines"}, "holds '\\n'"),
    ({"name": "x" * 300}, "300 characters long; at most 100"),
    ({"name": ""}, "non-empty"),
    ({"learning.q_filter_order": 500}, "ilc.options.q_filter_order must lie in [1, 10]"),
    ({"learning.q_filter_cutoff_hz": 1e-300}, "ilc.options.q_filter_cutoff_hz must lie in"),
    ({"learning.phase_lead": 1e308}, "ilc.options.phase_lead must be shorter than the trial"),
    ({"learning.gain_scale": 1e308}, "ilc.options.gain_scale must lie in"),
    (
        {"measurement.enabled": True, "plant.integrator": "fixed", "measurement.latency": 1e308},
        "measurement.latency must be shorter than the trial",
    ),
    (
        {"measurement.enabled": True, "plant.integrator": "fixed", "measurement.latency": 1000.0},
        "measurement.latency must be shorter than the trial (6.283 s)",
    ),
    ({"payload.offset_x": 1e308}, "payload.offset_x must lie in [-1, 1]"),
    ({"reference.duration": 1e308}, "reference.duration must lie in"),
    ({"reference.duration": 1e12}, "reference.duration must lie in"),
    ({"plant.control_period": 1e-9}, "plant.control_period must lie in [0.0001, 1]"),
    ({"seed": -1}, "seed must lie in [0, "),
    ({"ilc.trials": 1_000_000_000_000}, "ilc.trials must lie in [1, 10000]"),
    ({"ilc.sectors": 1_000_000}, "ilc.sectors must lie in [1, 360]"),
    ({"reference.duration": 3600.0, "plant.control_period": 1e-3}, "samples; at most 1000000"),
    ({"ilc.trials": 10_000, "plant.control_period": 0.001}, "exceeds the 2000000 samples"),
    ({"plant.friction_per_trial": [0.5, 0.4]}, "plant.friction_per_trial applies to the mujoco"),
    ({"plant.friction_random": [0.3, 1.0]}, "plant.friction_random applies to the mujoco"),
    ({"plant.model": "no.xml"}, "plant.model applies to the mujoco plant"),
    (
        {"plant.patches": [{"x_min": 0, "x_max": 1, "y_min": 0, "y_max": 1, "friction": 0.1}]},
        "plant.patches apply to the mujoco plant",
    ),
]


@pytest.mark.parametrize(("override", "words"), REFUSED, ids=[str(i) for i in range(len(REFUSED))])
def test_refused_with_one_line_naming_the_rule(override, words):
    with pytest.raises(JetracerError) as err:
        config.load("ellipse", override)
    assert words in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "override",
    [
        {"plant.control_period": 0.1},  # valid with the camera off (was refused)
        {"name": "ellipse_robot-v2.1+fast=12,x@y"},
        {"seed": 0},
        {"learning.q_filter_order": 10, "learning.q_filter_cutoff_hz": 1e-3},
        {"payload.offset_x": 1.0},
    ],
)
def test_accepted_at_the_bound(override):
    config.load("ellipse", override)


def test_every_bound_names_a_scenario_key():
    keys = {k for k, *_ in config.key_table()}
    for key in bounds.BOUNDS:
        assert key in keys or key.replace("plant.patches.", "plant.patches[].") in keys, key


def test_mujoco_keys_still_accepted_on_mujoco():
    s = config.load("ellipse_friction_random", {"ilc.trials": 2})
    assert s.plant.friction_random == (0.3, 1.0)


@pytest.mark.parametrize(
    ("raw", "words"),
    [
        ({"name": "..", "base": "ellipse"}, "sweep name '..' must not start with '.'"),
        ({"name": "a/b", "base": "ellipse"}, "holds '/'"),
        ({"base": "ellipse", "repeats": 1_000_000_000}, "repeats asks for 1000000000 runs"),
        (
            {
                "base": "ellipse",
                "grid": {
                    "plant.friction": [0.1 + i / 1000 for i in range(1000)],
                    "ilc.trials": list(range(1, 1001)),
                },
            },
            "the sweep asks for 1000000 runs; at most 10000",
        ),
        (
            {
                "base": "ellipse",
                "random": {"f": {"key": "plant.friction", "dist": "uniform", "low": 0.1,
                                 "high": 1.0, "count": 10**9, "seed": 0}},
            },
            "random.f.count asks for 1000000000 runs",
        ),
    ],
)  # fmt: skip
def test_sweep_size_and_name_refused_before_planning(raw, words):
    with pytest.raises(JetracerError) as err:
        parse_sweep(raw, "s.toml", ".")
    assert words in str(err.value) and "\n" not in str(err.value)
