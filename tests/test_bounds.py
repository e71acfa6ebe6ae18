"""Every number a scenario can set is either run or refused in one line: each numeric key
declares a physical bound on its field (listed by sim.scenario.config.bounds_table), derived lengths
(a run-up) count in the run's size, and the command line refuses what is out of bounds with
one line on stderr, exit code 2 and no run directory (docs/reliability.md, "Bounds")."""

from __future__ import annotations

import dataclasses

import pytest

from ilc.errors import JetracerError
from scenarios import cli
from sim.scenario import bounds, config


def _key_types() -> dict[str, str]:
    """{scenario key: its declared type} of every key of the key table (the README's list of
    keys), read from the dataclass fields that key_table is made of."""
    classes = {f"{name}.": cls for name, cls in config.SECTIONS.items()}
    classes["plant.patches[]."] = config.FrictionPatch
    classes["plant.car."] = config.CarParams
    types: dict[str, str] = {}
    for f in dataclasses.fields(config.Scenario):
        if f.name not in config.SECTIONS and not f.metadata.get("internal"):
            types[f.name] = str(f.type)
    for prefix, cls in classes.items():
        for f in dataclasses.fields(cls):
            types[prefix + f.name] = str(f.type)
    for cls in config.LAW_OPTIONS.values():
        for f in dataclasses.fields(cls):
            types["ilc.options." + f.name] = str(f.type)
    return {key: types[key] for key, *_ in config.key_table()}


def _numeric(tp: str) -> bool:
    """A number, a list of numbers or a matrix (Matrix: rows of numbers), not a flag."""
    return "bool" not in tp and any(t in tp for t in ("int", "float", "Matrix"))


def test_every_numeric_key_declares_a_bound():
    # The expected keys come from the key table and the fields' types, not from the bounds:
    # a numeric key added without a bound (reference.run_up was one: 1e9 s of run-up asked
    # numpy for 373 GiB) fails here.
    numeric = {key for key, tp in _key_types().items() if _numeric(tp)}
    assert len(numeric) > 60  # 80 today; guards against the walk finding nothing
    assert numeric - set(config.bounds_table()) == set()


def _refused(capsys, tmp_path, sets: list[str], words: str, scenario: str = "ellipse") -> None:
    out = tmp_path / "run"
    argv = ["run", scenario, "--trials", "1", "--no-recording", "--no-figures", "--quiet"]
    for s in sets:
        argv += ["--set", s]
    assert cli.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("jetracer-ilc: error: "), err
    assert words in err, err
    assert not out.exists()  # nothing written


# (--set values, words of the one line). Each was a traceback or a silent run before.
REFUSED = [
    # a run-up of 1e9 s: 5e10 samples a trial; the run-size check did not count the run-up
    (["reference.run_up=1e9"], "reference.run_up must lie in [0, 3600]"),
    # within its bound the run-up still counts: (6.28 + 3600) s / 1 ms = 3.6e6 samples
    (
        ["reference.run_up=3600.0", "plant.control_period=0.001"],
        "a trial of 6.28319 s + a run-up of 3600 s at plant.control_period 0.001 s has "
        "3606284 samples; at most 1000000: shorten reference.duration or reference.run_up",
    ),
    # frame 0 arrives at t = latency (sim/robots/measurement.py): a latency of a trial or more means
    # no frame ever arrives; refused also with the camera off, where it was silently taken
    (["measurement.latency=1e6"], "measurement.latency must be shorter than the trial"),
    # the lagged model holds delay_v / dt samples of delay: 1e9 s asked for 149 GiB
    (['ilc.law="noilc_box"', "ilc.options.delay_v=1e9"], "ilc.options.delay_v must lie in"),
    # search_window / dt samples each side: 1e308 s overflowed int()
    (['ilc.law="feedback"', "ilc.options.search_window=1e308"], "search_window must lie in"),
    # the heading weight of the box NOILC: 1e308 made every input of trial 2 NaN
    (['ilc.law="noilc_box"', "ilc.options.q_theta=1e308"], "ilc.options.q_theta must lie in"),
    # learning gains of order one per second: 1e9 is a typo (the error grew to 2e8)
    (['ilc.law="p"', "ilc.options.gamma_p=[[1e9, 0, 0], [0, 0, 0.5]]"], "gamma_p[0][0] must"),
    # the error read `lead` samples on, held at the trial's end: 400 > the trial's 315
    (['ilc.law="p"', "ilc.options.lead=400"], "ilc.options.lead must be fewer samples than"),
    # a lifted model is dense, (3 N) x (2 N): an hour on the car's 60 ms loop asked numpy
    # for 161 GiB; refused above 3000 samples (sim.scenario.bounds.MAX_LIFTED_SAMPLES)
    (
        ['plant.kind="mujoco"', "reference.duration=3600.0"],
        "law 'noilc_box' learns on a dense lifted model of the trial's 60001 samples",
    ),
    # the lag fit of trial 1 needs 8 samples (ilc.identify): 2 pi s at 1 s has 7; it failed
    # after the run directory was made
    (
        ['plant.kind="mujoco"', "plant.control_period=1.0"],
        "identifies the car's lags from trial 1, which needs 8 samples; this trial has 7",
    ),
    # a speed delay reaching the last sample (6.25 s on the 0.05 s grid of 2 pi s): no
    # command moves the car, the normal matrix is singular (a LinAlgError traceback)
    (
        ['ilc.law="noilc_box"', 'plant.integrator="fixed"', "plant.control_period=0.05"]
        + ["ilc.options.delay_v=6.25"],
        "delay_v must be shorter than the trial's last sample (6.25 s)",
    ),
    # one LMI block per vertex: 16 in one sector took 47 s (Lemma 2) and over 400 s (Lemma 3)
    # to design, 64 per sector in 4 sectors 400 s, before a word was printed
    # 45 sectors x 8 vertices: 117 s of LMIs before sector 32 was found infeasible
    (
        ["ilc.sectors=45", "ilc.vertices_per_sector=8"],
        "the design's size (the sum of each sector's vertices squared) is 2880; at most 360",
    ),
    (
        ["ilc.sectors=1", "ilc.vertex_angles=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]"],
        "sector 0 holds 9 of the vertex_angles; at most 8 per sector",
    ),
    # the lag model holds one state per period of speed delay: the MuJoCo box's 0.03 s at
    # 0.1 ms is 300 states, and the design's leads (0.29 s / 0.1 ms) each solve on them;
    # it ran for minutes before the plant refused the period
    (
        ['plant.kind="mujoco"', 'ilc.law="dlrp"', "plant.control_period=0.0001"],
        "design.delay_v 0.03 s is 300 periods of plant.control_period 0.0001 s",
    ),
    (
        ['ilc.law="noilc_box"', 'plant.integrator="fixed"', "plant.control_period=0.005"]
        + ["ilc.options.delay_v=0.3"],
        "ilc.options.delay_v 0.3 s is 60 periods of plant.control_period 0.005 s",
    ),
    # an integer choice keeps its message: the paper has Lemma 2 and Lemma 3
    (["ilc.lemma=7"], "ilc.lemma must be 2 or 3"),
]


@pytest.mark.parametrize(("sets", "words"), REFUSED, ids=[r[0][-1] for r in REFUSED])
def test_refused_in_one_line_and_nothing_written(capsys, tmp_path, sets, words):
    _refused(capsys, tmp_path, sets, words)


def test_run_size_counts_the_run_up():
    # samples of a trial = (duration + run-up) / period + 1: 1 s + 9 s at 0.01 s is 1001
    assert bounds.check_run_size(1, 1.0, 0.01, 9.0) == 1001
    # and 1 s + 1000 s at 1 ms is 1001001 > 1e6 (MAX_TRIAL_SAMPLES): the run-up is to blame
    with pytest.raises(JetracerError, match="1001001 samples.*or reference.run_up"):
        bounds.check_run_size(1, 1.0, 0.001, 1000.0)
    # trials x samples: 2000 trials of 1001 samples exceed the 2e6 a run keeps
    with pytest.raises(JetracerError, match="2000 trials x 1001 samples"):
        bounds.check_run_size(2000, 1.0, 0.01, 9.0)


def test_times_are_checked_against_the_whole_trial_with_its_run_up():
    # The trial lasts the path's 2 pi s plus the run-up: a 7 s phase lead fits a trial with a
    # 2 s run-up (8.28 s) and not one without (the update reads edot_k(t + tau)).
    config.load("ellipse", {"reference.run_up": 2.0, "ilc.options.phase_lead": 7.0})
    with pytest.raises(JetracerError, match=r"phase_lead must be shorter than the trial \(6.283"):
        config.load("ellipse", {"ilc.options.phase_lead": 7.0})


def test_extreme_but_physical_values_are_accepted():
    # An hour of run-up on a 0.1 s loop fits the size limits (36064 samples): it runs.
    s = config.load("ellipse", {"reference.run_up": 3600.0, "plant.control_period": 0.1})
    assert s.reference.run_up == 3600.0
    # a latency of 5 s on a 10 s trial: frames arrive late, but they arrive
    over = {"measurement.enabled": True, "plant.integrator": "fixed", "reference.duration": 10.0}
    config.load("ellipse", {**over, "measurement.latency": 5.0})
