"""Property-based attack on every input (issue 16): scenario keys and values, `--set`
strings and the files a command reads (waypoint CSVs, summary.json, trials files). The
contract, for every input hypothesis draws: a JetracerError of one line (the CLI prints it
and exits 2, nothing written), or a valid result; never another exception (a traceback).
A scenario the reader accepts is valid when every value lies inside the bounds the user is
promised in docs/reliability.md (tests/doc_bounds.py reads them from there, not from the
code's own `bounds_table()`).

Seeded: every test draws from hypothesis' generator seeded with FUZZ_SEED, so CI runs the
same examples on every machine and a failure reproduces from the log alone (no example
database: nothing is written into the working folder). The seed is fixed rather than
derived from each test's source (hypothesis' `derandomize`) so that it is one number,
written here, that a user can change: `JETRACER_FUZZ_SEED=<n> pytest tests/test_fuzz.py`
draws a fresh set of examples under the same contract."""

from __future__ import annotations

import math
import os
import string

import numpy as np
from doc_bounds import check as check_documented
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from ilc.errors import JetracerError
from sim.run.rundir import load_summary, load_trials
from sim.scenario import config
from sim.scenario.references import waypoints

#: the seed of every example drawn here (module docstring); JETRACER_FUZZ_SEED overrides it.
FUZZ_SEED = int(os.environ.get("JETRACER_FUZZ_SEED", "28"))
_SETTINGS = settings(
    max_examples=150,
    database=None,  # nothing written into the working folder
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def fuzz(test):
    """150 examples drawn from the generator seeded with FUZZ_SEED."""
    return seed(FUZZ_SEED)(_SETTINGS(test))


# every scenario key (from the schema itself, so a new key is attacked too)
KEYS = [k for k, *_ in config.key_table() if "[]" not in k]

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.sampled_from([0, -1, 1, 1e-300, 1e308, -1e308, 2**63, 500, 1e12, 1e-9]),
)
names = st.text(
    alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), min_size=0, max_size=120
)
values = st.one_of(
    numbers,
    st.booleans(),
    names,
    st.lists(numbers, max_size=4),
    st.sampled_from(["paper", "designed", "mujoco", "kinematic", "noilc", "fixed", ".."]),
)


def _one_line(exc: JetracerError) -> None:
    text = str(exc)
    assert text and "\n" not in text and "\r" not in text, repr(text)


def _within_bounds(s: config.Scenario) -> None:
    """Every documented value of an accepted scenario inside its documented bound (nested
    ilc.options entries and list entries included) and its name a name."""
    check_documented(s.to_dict())


@fuzz
@given(st.dictionaries(st.sampled_from(KEYS), values, min_size=1, max_size=4))
def test_scenario_overrides_are_refused_in_one_line_or_valid(overrides):
    try:
        s = config.load("ellipse", overrides)
    except JetracerError as exc:
        _one_line(exc)
        return
    _within_bounds(s)


@fuzz
@given(st.text(alphabet=string.printable + "\x00é∞", max_size=60))
def test_set_strings_are_refused_in_one_line_or_valid(text):
    try:
        key, value = config.parse_assignment(text)
        s = config.load("ellipse_robot", {key: value})
    except JetracerError as exc:
        _one_line(exc)
        return
    _within_bounds(s)


@fuzz
@given(st.binary(max_size=400) | st.text(alphabet="0123456789.,-einfa \n", max_size=300))
def test_waypoint_files_are_refused_in_one_line_or_read(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("wp") / "w.csv"
    path.write_bytes(data if isinstance(data, bytes) else data.encode())
    try:
        ref = waypoints(path, duration=10.0)
    except JetracerError as exc:
        _one_line(exc)
        return
    pos, _, _ = ref.path(np.linspace(0.0, ref.duration, 50))
    assert math.isfinite(ref.duration) and np.all(np.isfinite(pos))


@fuzz
@given(st.binary(max_size=300) | st.sampled_from([b"{}", b"[]", b"null", b'{"status": 1}']))
def test_summary_files_are_refused_in_one_line_or_read(tmp_path_factory, data):
    run = tmp_path_factory.mktemp("run")
    (run / "summary.json").write_bytes(data)
    try:
        load_summary(run)
    except JetracerError as exc:
        _one_line(exc)


@fuzz
@given(st.binary(max_size=300), st.integers(0, 2000))
def test_trials_files_are_refused_in_one_line_or_read(tmp_path_factory, data, cut):
    run = tmp_path_factory.mktemp("run")
    # a real trials.npz cut at a random byte, or random bytes
    buf = run / "real.npz"
    np.savez(buf, time=np.arange(5.0), reference=np.zeros((5, 3)), state=np.zeros((1, 5, 3)),
             input=np.zeros((1, 5, 2)), error=np.zeros((1, 5, 3)))  # fmt: skip
    real = buf.read_bytes()
    (run / "trials.npz").write_bytes(real[:cut] if cut < len(real) else data)
    try:
        z = load_trials(run)
    except JetracerError as exc:
        _one_line(exc)
        return
    assert z["state"].shape[1] == len(z["time"])
