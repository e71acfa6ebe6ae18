"""Property tests that run (issue 28, item 4): random valid scenarios, simulated.

Hypothesis draws scenarios from the keys and values docs/scenarios.md documents, every
number inside the bound docs/reliability.md promises (tests/doc_bounds.py reads those from
the doc, not from `sim.scenario.config.bounds_table()`), narrowed to short trials so that an example
costs well under a second: 1-2 trials of 0.5-2 s, on both plants. For every draw:

- the reader accepts it, or refuses it with one line (a rule across keys, e.g. the printed
  gains for 3 sectors, or a reference the car cannot drive without `allow_infeasible`);
- an accepted scenario has every documented value inside its documented bound;
- simulated (sim.api.simulate, nothing written), it ends with a status of the documented
  rule (sim/run/experiment.py: converged | stalled | diverged | failed) and a one-line reason,
  or a one-line JetracerError; every trial that did not fail is finite (state, input,
  error, metrics); a failed trial is named in the status, finite up to where it stopped;
- rerun, it gives the same bits (every array, every metric but the wall time).

Left out of the draw, and why: `reference.kind = "waypoints"` (needs a file;
tests/test_fuzz.py attacks waypoint files), `design.objective = "contraction"` with
designed gains (one design costs 0.3-15 s, most of it the Lemma 2 gain check; covered by
tests/test_design.py and tests/test_objective.py), Lemma 3 with more than one vertex per
sector (seconds per design), more than 4 sectors under Lemma 3. On MuJoCo the control
period is drawn in whole 2 ms model steps (docs/theory.md §9) and the steering limit below
31 deg: other values are refused in one line (the car's timestep; its servos reach 0.75 rad
at the inner wheel), as docs/scenarios.md's key table says.

Seeded like tests/test_fuzz.py (FUZZ_SEED; JETRACER_FUZZ_SEED=<n> draws other examples):
CI runs the same examples everywhere and a failure reproduces from the log.
"""

from __future__ import annotations

import fnmatch
import math
import os

import numpy as np
import pytest
from doc_bounds import DOC_BOUNDS, bound, check
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from ilc.errors import JetracerError
from sim.api import load_scenario, simulate
from sim.scenario import config

FUZZ_SEED = int(os.environ.get("JETRACER_FUZZ_SEED", "28"))
STATUSES = {"converged", "stalled", "diverged", "failed"}  # sim/run/experiment.py docstring

#: examples per plant: 12 s and 20 s for the two tests on this rig's 2-core machine (quiet;
#: 13 s and 25 s beside other work), the rerun included
EXAMPLES = {"kinematic": 200, "mujoco": 200}

COUNTS: dict[str, dict[str, int]] = {
    p: {"drawn": 0, "refused": 0, "design_refused": 0, "simulated": 0, "trials": 0}
    for p in EXAMPLES
}


def _settings(plant: str):
    return settings(
        max_examples=EXAMPLES[plant],
        database=None,  # nothing written into the working folder
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow],
    )


def inside(key: str, lo: float, hi: float) -> st.SearchStrategy[float]:
    """Floats in [lo, hi] (the cost cap of this test) within key's documented bound."""
    b = bound(key)
    a = lo if b.lo is None else max(lo, b.lo)
    z = hi if b.hi is None else min(hi, b.hi)
    assert a <= z, (key, b)  # the cap must lie inside the documented range
    return st.floats(a, z, exclude_min=b.lo_open and a == b.lo, exclude_max=b.hi_open and z == b.hi)


def inside_int(key: str, lo: int, hi: int) -> st.SearchStrategy[int]:
    b = bound(key)
    a = lo if b.lo is None else max(lo, math.ceil(b.lo))
    z = hi if b.hi is None else min(hi, math.floor(b.hi))
    assert a <= z, (key, b)
    return st.integers(a, z)


def matrix(key: str, rows: int, cols: int, lo: float, hi: float):
    """A rows x cols list of lists, every entry in the documented bound (`every entry`)."""
    return st.lists(
        st.lists(inside(key, lo, hi), min_size=cols, max_size=cols),
        min_size=rows,
        max_size=rows,
    )


@st.composite
def law_options(draw, law: str, period: float, duration: float) -> dict:
    """[ilc.options] of `law` (docs/scenarios.md, keys ilc.options.*)."""
    o: dict = {}
    if law == "dlrp":
        if draw(st.booleans()):
            o["ilc.options.gain_scale"] = draw(inside("ilc.options.gain_scale", 0.0, 3.0))
        if draw(st.booleans()):
            o["ilc.options.forgetting"] = draw(inside("ilc.options.forgetting", 0.0, 0.5))
        if draw(st.booleans()):
            o["ilc.options.phase_lead"] = draw(st.floats(0.0, min(0.1, duration / 2)))
        if draw(st.booleans()):  # below Nyquist, 1 / (2 period)
            o["ilc.options.q_filter_cutoff_hz"] = draw(
                inside("ilc.options.q_filter_cutoff_hz", 0.2, 0.4 / period)
            )
            o["ilc.options.q_filter_order"] = draw(inside_int("ilc.options.q_filter_order", 1, 4))
        o["ilc.options.project_inputs"] = draw(st.booleans())
    elif law in ("p", "pd"):
        o["ilc.options.gamma_p"] = draw(matrix("ilc.options.gamma_p", 2, 3, -2.0, 2.0))
        if law == "pd":
            o["ilc.options.gamma_d"] = draw(matrix("ilc.options.gamma_d", 2, 3, -2.0, 2.0))
        if draw(st.booleans()):
            o["ilc.options.feedback"] = draw(matrix("ilc.options.feedback", 2, 3, -2.0, 0.0))
        o["ilc.options.frame"] = draw(st.sampled_from(["body", "world"]))
        o["ilc.options.lead"] = draw(inside_int("ilc.options.lead", 0, 3))
    elif law == "noilc":
        o["ilc.options.q"] = draw(
            st.lists(inside("ilc.options.q", 0.0, 10.0), min_size=3, max_size=3)
        )
        o["ilc.options.r"] = draw(
            st.lists(inside("ilc.options.r", 1e-4, 1.0), min_size=2, max_size=2)
        )
        o["ilc.options.linearize"] = draw(st.sampled_from(["reference", "previous"]))
        o["ilc.options.limits"] = draw(st.booleans())
    elif law == "feedback":
        o["ilc.options.lookahead_min"] = draw(inside("ilc.options.lookahead_min", 0.05, 1.0))
        o["ilc.options.lookahead_time"] = draw(inside("ilc.options.lookahead_time", 0.05, 1.0))
        o["ilc.options.search_window"] = draw(inside("ilc.options.search_window", 0.1, 2.0))
    # noilc_box: its options' bounds are not documented (docs/reliability.md defers to the
    # code), so it runs with its defaults
    return o


@st.composite
def scenarios(draw, plant: str) -> dict:
    """--set overrides of the built-in `ellipse` (docs/scenarios.md, key by key)."""
    o: dict = {"plant.kind": plant, "seed": draw(inside_int("seed", 0, 2**63 - 1))}
    kind = draw(st.sampled_from(["ellipse", "lissajous", "u_shape"]))
    o["reference.kind"] = kind
    duration = draw(inside("reference.duration", 0.5, 2.0))
    o["reference.duration"] = duration
    # sizes: the car drives the path in `duration` s; MuJoCo paths are kept small so that
    # most are within its limits (the rest run with allow_infeasible or are refused)
    size = (0.05, 3.0) if plant == "kinematic" else (0.05, 0.6)
    if kind in ("ellipse", "lissajous"):
        o["reference.a"] = draw(inside("reference.a", *size))
        o["reference.b"] = draw(inside("reference.b", *size))
    if kind == "ellipse":
        o["reference.alpha_deg"] = draw(st.floats(-180.0, 180.0))
    if kind == "lissajous":
        o["reference.delta"] = draw(st.floats(-math.pi, math.pi))
    run_up = draw(st.one_of(st.just(0.0), inside("reference.run_up", 0.0, 0.5)))
    o["reference.run_up"] = run_up
    o["allow_infeasible"] = draw(st.sampled_from([True, True, True, False]))
    # trial 1's input
    if draw(st.booleans()):
        o["initial_input.from_reference"] = True
    else:
        if draw(st.booleans()):
            o["initial_input.v"] = draw(inside("initial_input.v", -100.0, 100.0))
        if draw(st.booleans()):
            o["initial_input.omega"] = draw(st.floats(-3.0, 3.0))
    # the learning law and its design
    o["ilc.trials"] = draw(inside_int("ilc.trials", 1, 2))
    law = draw(st.sampled_from(["dlrp", "p", "pd", "noilc", "noilc_box", "feedback"]))
    o["ilc.law"] = law
    o["ilc.tolerance"] = draw(st.floats(1e-4, 1.0))
    if law == "dlrp":
        o["ilc.gains"] = draw(st.sampled_from(["paper", "designed"]))
        o["ilc.schedule_on"] = draw(st.sampled_from(["measured", "reference"]))
        if o["ilc.gains"] == "paper":
            o["ilc.sectors"] = draw(st.sampled_from([1, 4, 3]))  # 3: refused (paper: 1 or 4)
        else:
            o["design.objective"] = "centre"
            lemma = draw(st.sampled_from([int(c) for c in bound("ilc.lemma").choices]))
            o["ilc.lemma"] = lemma
            o["ilc.sectors"] = draw(inside_int("ilc.sectors", 1, 4 if lemma == 3 else 6))
            if lemma == 2:
                o["ilc.vertices_per_sector"] = draw(inside_int("ilc.vertices_per_sector", 1, 2))
    # the plant
    if plant == "kinematic":
        period = draw(inside("plant.control_period", 0.01, 0.1))
    else:  # whole MuJoCo steps of 2 ms (docs/theory.md §9): 20 to 100 ms
        period = 0.002 * draw(st.integers(10, 50))
        assert bound("plant.control_period").holds(period)
    o["plant.control_period"] = period
    # the camera
    if draw(st.booleans()):
        o["measurement.enabled"] = True
        o["measurement.period"] = draw(st.floats(period, min(2 * period, duration / 2)))
        o["measurement.noise_xy"] = draw(st.floats(0.0, 0.01))
        o["measurement.noise_theta"] = draw(st.floats(0.0, 0.02))
        o["measurement.latency"] = draw(st.floats(0.0, min(0.1, duration / 2)))
    o.update(draw(law_options(law, period, duration + run_up)))
    o["plant.friction"] = draw(inside("plant.friction", 0.0, 10.0))
    o["plant.start"] = draw(st.sampled_from(["rest", "rolling"]))
    # MuJoCo: at most 31 deg, the car model's steering servos reach 0.75 rad at the inner
    # wheel, 31.9 deg of bicycle steering (a larger limit is refused in one line, as
    # docs/scenarios.md says)
    steer_max = 45.0 if plant == "kinematic" else 31.0
    o["vehicle.steering_limit_deg"] = draw(inside("vehicle.steering_limit_deg", 10.0, steer_max))
    if plant == "kinematic":
        # a camera needs the sampled loop (docs/learning_options.md): rk45 is then refused
        choices = (
            ["fixed", "fixed", "fixed", "rk45"] if "measurement.enabled" in o else ["rk45", "fixed"]
        )
        o["plant.integrator"] = draw(st.sampled_from(choices))
        o["plant.limits"] = draw(st.booleans())
    else:
        o["tyre.model"] = draw(st.sampled_from(["native", "dugoff"]))
        if draw(st.booleans()):
            # up to the documented 50 kg and 1 m off the deck: a car that tips or sinks
            # must end as a clean failure, not a traceback
            o["payload.mass"] = draw(inside("payload.mass", 0.0, 50.0))
            for axis in "xyz":
                o[f"payload.offset_{axis}"] = draw(inside(f"payload.offset_{axis}", -1.0, 1.0))
        mu = st.one_of(st.none(), st.just("random"), st.just("patch"))
        choice = draw(mu)
        if choice == "random":
            lo = draw(inside("plant.friction_random", 0.0, 2.0))
            o["plant.friction_random"] = [lo, draw(inside("plant.friction_random", lo, 10.0))]
        elif choice == "patch":
            x0, y0 = draw(st.floats(-1.0, 0.5)), draw(st.floats(-1.0, 0.5))
            o["plant.patches"] = [
                {
                    "x_min": x0,
                    "x_max": x0 + 0.5,
                    "y_min": y0,
                    "y_max": y0 + 0.5,
                    "friction": draw(inside("plant.patches[].friction", 0.0, 10.0)),
                }
            ]
    return o


def _one_line(exc: JetracerError) -> None:
    text = str(exc)
    assert text and "\n" not in text and "\r" not in text, repr(text)


def _finite_trial(tr) -> None:
    """A trial that did not fail: every signal finite."""
    for name in ("time", "state", "input", "error"):
        assert np.all(np.isfinite(getattr(tr, name))), name


def _same(a, b) -> None:
    """Two results of one scenario: the same bits (wall times aside)."""
    assert (a.status, a.reason) == (b.status, b.reason)
    assert len(a.trials) == len(b.trials)
    for ta, tb in zip(a.trials, b.trials, strict=True):
        for name in ("time", "state", "input", "error"):
            assert np.array_equal(getattr(ta, name), getattr(tb, name), equal_nan=True), name
        assert ta.extras.keys() == tb.extras.keys()
        for k in ta.extras:
            assert np.array_equal(ta.extras[k], tb.extras[k], equal_nan=True), k
        assert ta.failed == tb.failed
    for ma, mb in zip(a.metrics, b.metrics, strict=True):
        ma, mb = dict(ma), dict(mb)
        ma.pop("wall_time"), mb.pop("wall_time")
        assert ma.keys() == mb.keys()
        for k in ma:
            x, y = ma[k], mb[k]
            same = x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
            assert same, (k, x, y)


def _run(plant: str, overrides: dict) -> None:
    c = COUNTS[plant]
    c["drawn"] += 1
    try:
        s = load_scenario("ellipse", overrides)
    except JetracerError as exc:
        _one_line(exc)
        c["refused"] += 1
        return
    assert check(s.to_dict()) > 0
    try:
        r = simulate(s)
    except JetracerError as exc:  # the design or the law refuses it
        _one_line(exc)
        c["design_refused"] += 1
        return
    c["simulated"] += 1
    c["trials"] += len(r.trials)
    c[r.status] = c.get(r.status, 0) + 1
    assert r.status in STATUSES
    assert r.reason and "\n" not in r.reason
    assert 1 <= len(r.trials) == len(r.metrics) <= s.ilc.trials
    for k, (tr, m) in enumerate(zip(r.trials, r.metrics, strict=True), start=1):
        assert m["trial"] == k
        if tr.failed is None:
            _finite_trial(tr)
            if "sector" in tr.extras:  # the sector in force: 0..N-1 (docs/theory.md §1)
                sec = tr.extras["sector"]
                assert np.all((sec >= 0) & (sec < s.ilc.sectors) & (sec == np.round(sec)))
            for key in ("rms_error", "max_error", "rms_position_error", "final_error"):
                assert math.isfinite(m[key]), (key, m[key])
        else:  # a failed trial ends the run, and the status says which one
            assert k == len(r.trials) and r.status == "failed"
            assert f"trial {k} failed" in r.reason and "\n" not in tr.failed
            done = np.all(np.isfinite(tr.state), axis=1)  # measured samples, then NaN
            n = len(done) if done.all() else int(np.argmin(done))
            assert done[:n].all() and not done[n:].any()
    if r.status != "failed":
        assert all(tr.failed is None for tr in r.trials)
    _same(r, simulate(s))  # deterministic: the same seed gives the same bits


@seed(FUZZ_SEED)
@_settings("kinematic")
@given(scenarios("kinematic"))
def test_random_kinematic_scenarios_run_finite_or_fail_cleanly(overrides):
    _run("kinematic", overrides)


@seed(FUZZ_SEED)
@_settings("mujoco")
@given(scenarios("mujoco"))
def test_random_mujoco_scenarios_run_finite_or_fail_cleanly(overrides):
    _run("mujoco", overrides)


def test_failed_trial_sector_channel_is_nan_past_the_failure():
    # Found by the MuJoCo property test (a strict xfail until sim/run/experiment.py set the
    # sector NaN where the state is): a 50 kg payload 1 m to the left of the car (within
    # the documented payload bounds) tips it at t = 0. The trial fails (clean, status
    # "failed"); every other channel past the last measured sample is NaN
    # (sim/run/experiment.py run_trial), the sector channel must be too.
    s = load_scenario(
        "ellipse",
        {
            "plant.kind": "mujoco",
            "reference.duration": 1.0,
            "reference.a": 0.5,
            "reference.b": 0.5,
            "allow_infeasible": True,
            "ilc.trials": 1,
            "ilc.law": "dlrp",
            "ilc.gains": "paper",
            "payload.mass": 50.0,
            "payload.offset_y": 1.0,
            "payload.offset_z": 0.5,
        },
    )
    r = simulate(s)
    tr = r.trials[-1]
    assert r.status == "failed" and tr.failed  # the car tipped: a clean failure
    measured = np.all(np.isfinite(tr.state), axis=1)
    assert not measured.all()
    sec = tr.extras["sector"]
    assert np.all(np.isnan(sec[~measured])), sec[~measured][:3]


def test_examples_were_simulated():
    # The property is not vacuous: most draws were accepted and simulated on each plant
    # (runs after the two tests above, in file order; skipped when run alone). At
    # FUZZ_SEED = 28: kinematic 200 drawn, 23 refused by the reader, 14 by the design or
    # the reference check, 163 simulated (218 trials); MuJoCo 200 drawn, 2 + 18 refused,
    # 180 simulated (214 trials), 53 of them failed cleanly (the car tipped).
    if not COUNTS["kinematic"]["drawn"] or not COUNTS["mujoco"]["drawn"]:
        pytest.skip("run with the two property tests above")
    for plant, c in COUNTS.items():
        assert c["simulated"] >= c["drawn"] // 2, (plant, c)
    # and the clean-failure branch ran
    assert COUNTS["mujoco"].get("failed", 0) >= 1, COUNTS["mujoco"]


def test_documented_bounds_are_read_and_can_fail():
    # tests/doc_bounds.py reads docs/reliability.md's table: it finds the rows (every key
    # it names is a scenario key), and its judge refuses a value outside a bound.
    keys = {k for k, *_ in config.key_table()}
    for pattern in DOC_BOUNDS:
        assert any(fnmatch.fnmatchcase(k, pattern) for k in keys), pattern
    assert len(DOC_BOUNDS) >= 35
    d = config.load("ellipse", {"ilc.options.gain_scale": 100.0}).to_dict()
    assert check(d) > 20
    for key, value in [
        ("ilc.options.gain_scale", 100.5),  # [0, 100]
        ("ilc.options.forgetting", 1.0),  # [0, 1)
        ("ilc.trials", 0),  # [1, 10000]
        ("seed", 2**63),  # [0, 2^63 - 1]
        ("ilc.lemma", 4),  # 2 or 3
    ]:
        parts = key.split(".")
        bad = {**d}
        node = bad
        for part in parts[:-1]:
            node[part] = dict(node[part])
            node = node[part]
        node[parts[-1]] = value
        with pytest.raises(AssertionError):
            check(bad)
