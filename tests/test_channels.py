"""The channel registry (sim/robots/channels.py): plants report exactly what they declare, in the
registered shapes; trials.npz and the recording name their columns from the registry."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import drive, wavy_inputs

from ilc.trial import INPUT_NAMES, STATE_NAMES, TrialData
from sim.robots.channels import (
    EXPERIMENT_CHANNELS,
    GROUPS,
    SIGNALS,
    WHEELS,
    group_columns,
    layout,
    trial_signals,
)
from sim.robots.jetracer.plant import MujocoPlant
from sim.robots.kinematic import KinematicPlant
from sim.robots.measurement import MeasuredPlant, MeasurementParams
from sim.robots.params import PlantParams
from sim.robots.vehicle import VehicleParams


def test_registry_is_consistent():
    for key, s in SIGNALS.items():
        assert s.key == key and s.group in GROUPS
        width = s.shape[0] if s.shape else 1
        assert len(s.channels) == len(s.units) == width, key
    names = [c for s in SIGNALS.values() for c in s.channels]
    assert len(names) == len(set(names)), "a channel name is registered twice"
    # the theory's names (ilc.trial) are the error's and the input's columns
    assert SIGNALS["error"].channels == tuple(f"e_{n}" for n in STATE_NAMES)
    assert SIGNALS["input"].channels == INPUT_NAMES
    assert SIGNALS["wheel_speed"].channels == tuple(f"wheel_speed_{w}" for w in WHEELS)
    assert set(EXPERIMENT_CHANNELS) <= set(SIGNALS)


PLANTS = {
    "kinematic": lambda: KinematicPlant(params=PlantParams(integrator="fixed")),
    "mujoco": lambda: MujocoPlant(VehicleParams(), PlantParams(kind="mujoco")),
    "kinematic+camera": lambda: MeasuredPlant(
        KinematicPlant(params=PlantParams(integrator="fixed")), MeasurementParams()
    ),
}


@pytest.mark.parametrize("kind", PLANTS)
def test_plant_reports_what_it_declares(kind):
    plant = PLANTS[kind]()
    assert all(key in SIGNALS for key in plant.channels), plant.channels
    for res in drive(plant, wavy_inputs(5)):
        assert set(res.extras) == set(plant.channels)
        for key, value in res.extras.items():
            assert np.shape(value) == SIGNALS[key].shape, key


def test_trials_npz_extras_are_registered_signals(tmp_path):
    from sim.run.runner import execute, prepare
    from sim.scenario import config

    prep = prepare(config.load("ellipse", {"ilc.trials": 2, "plant.integrator": "fixed"}))
    execute(prep, tmp_path / "run", recording=False, figures=False)
    with np.load(tmp_path / "run" / "trials.npz") as npz:
        extras = {k.removeprefix("extra_"): npz[k] for k in npz.files if k.startswith("extra_")}
        n_samples = len(npz["time"])
    # what the kinematic plant declares and what the experiment adds (the law has sectors)
    assert set(extras) == {*prep.plant.channels, *EXPERIMENT_CHANNELS}
    for key, arr in extras.items():
        assert arr.shape == (2, n_samples, *SIGNALS[key].shape), key


def test_group_columns_order_and_unregistered_extras():
    n = 4
    t = np.arange(n) * 0.1
    extras = {
        "wheel_speed": np.arange(4 * n, dtype=float).reshape(n, 4),
        "applied_input": np.ones((n, 2)),
        "zz_new": np.full(n, 2.0),  # unregistered scalar
        "delta": np.full((n, 2), 3.0),  # registered scalar, logged with a wrong shape
        "true_pose": np.zeros((n, 3)),
        "per_trial": np.zeros(3),  # not per sample: skipped
    }
    trial = TrialData(t, np.zeros((n, 3)), np.ones((n, 2)), np.zeros((n, 3)), extras)
    groups = group_columns(trial)
    assert list(groups) == ["error", "input", "other"]
    names, values = groups["input"]
    assert names == ["v", "omega", "v_applied", "omega_applied", *SIGNALS["wheel_speed"].channels]
    np.testing.assert_array_equal(values[:, 4:], extras["wheel_speed"])
    # "other": sorted by key, nothing dropped (a registered key of another shape included)
    names, values = groups["other"]
    assert names == ["delta_0", "delta_1", "true_pose_0", "true_pose_1", "true_pose_2", "zz_new"]
    assert values.shape == (n, 6)
    assert [s.key for s, _ in trial_signals(trial)][-3:] == ["delta", "true_pose", "zz_new"]


def test_layout_of_declared_channels():
    kin = layout(("delta", *EXPERIMENT_CHANNELS))
    assert kin == {
        "error": ["e_x", "e_y", "e_theta"],
        "input": ["v", "omega", "v_applied", "omega_applied", "delta", "saturated"],
        "sector": ["sector"],
    }
    assert layout(()) == {"error": ["e_x", "e_y", "e_theta"], "input": ["v", "omega"]}


@pytest.mark.parametrize(
    "overrides",
    [
        {},  # kinematic, RK45: the integrated trial reports no steering channel
        {"plant.integrator": "fixed"},  # kinematic, stepped: delta per step
        {"plant.kind": "mujoco"},  # the car's default law: no heading sectors
        {"plant.kind": "mujoco", "ilc.law": "dlrp"},  # the paper's law: sectors
    ],
    ids=["kinematic-rk45", "kinematic-fixed", "mujoco-default-law", "mujoco-dlrp"],
)
def test_recording_opens_with_the_layout_of_the_channels_logged(tmp_path, overrides):
    # The blueprint is built before trial 1 from the channels the plant declares and the
    # law adds; a trial that logs others makes the recorder build and send a second one
    # (a blueprint store of its own in the file). One store: what was declared is what
    # the trials log, for each plant, integrator and kind of law.
    from rerun.chunk import RrdReader

    from sim.run.runner import execute, prepare
    from sim.scenario import config

    prep = prepare(config.load("ellipse", {"ilc.trials": 1, **overrides}))
    execute(prep, tmp_path / "run", recording=True, figures=False)
    assert len(list(RrdReader(tmp_path / "run" / "recording.rrd").blueprints())) == 1
