"""Hostile files for `replay`, `identify`, `compare` and `export` (issue 28), drawn by
hypothesis: random bytes, files cut at a random byte, NaN / inf / huge values, wrong
columns, a run directory with a damaged summary.json, trials.npz or scenario.toml. The
contract for every file drawn, run through the command line in process: exit 0, or exit 2
with one line on stderr and nothing written; never a traceback (an exception out of
`cli.main`), never a warning printed beside the line.

Seeded, not derandomized: hypothesis draws from the seed FUZZ_SEED (environment variable
JETRACER_FUZZ_SEED, default 28) with its example database off, so a run is reproducible
(the same seed draws the same files, on every machine) and a failure names the seed that
found it; with derandomize=True every run would try the one set of examples that a hash of
the test's name picks, and a user could not draw another. Another seed explores other
files, and JETRACER_FUZZ_EXAMPLES more of them:
JETRACER_FUZZ_SEED=7 JETRACER_FUZZ_EXAMPLES=500 pytest tests/test_hostile_files.py.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from scenarios import cli

FUZZ_SEED = int(os.environ.get("JETRACER_FUZZ_SEED", "28"))
# 40 files per command in the suite (~5 s in all); JETRACER_FUZZ_EXAMPLES=N draws more
FUZZ = settings(
    max_examples=int(os.environ.get("JETRACER_FUZZ_EXAMPLES", "40")),
    database=None,  # nothing written into the working folder; the seed alone decides
    deadline=None,
    derandomize=False,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
SMALL = ["--set", "plant.integrator='fixed'", "--set", "plant.control_period=0.05"]
QUIET = ["--no-figures", "--no-recording"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A small finished kinematic run: 2 trials of the paper's ellipse, 0.05 s periods."""
    out = tmp_path_factory.mktemp("hostile_files") / "ok"
    argv = ["run", "ellipse", "--trials", "2", "--quiet", *SMALL, *QUIET, "--out", str(out)]
    assert cli.main(argv) == 0
    return out


def _clean_end(argv: list[str], written: Path | None = None) -> int:
    """Run the command in process; assert the contract (module docstring); its exit code."""
    out, err = io.StringIO(), io.StringIO()
    with (
        warnings.catch_warnings(record=True) as caught,
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
    ):
        warnings.simplefilter("always")
        code = cli.main(argv)  # an exception here is the traceback a user would see
    text = err.getvalue()
    # what a user would see: Python's default filters hide these four in a command line
    hidden = (ResourceWarning, DeprecationWarning, PendingDeprecationWarning, ImportWarning)
    shown = [str(w.message) for w in caught if not issubclass(w.category, hidden)]
    assert not shown, shown  # each would print two lines beside the error
    assert code in (0, 2), (code, text)
    if code == 2:
        lines = text.splitlines()
        assert lines and lines[-1].startswith("jetracer-ilc: error: "), text
        assert [ln for ln in lines if ln.startswith("jetracer-ilc:")] == lines[-1:], text
        if written is not None:
            assert not written.exists(), f"{written} written by a refused command"
    return code


@contextlib.contextmanager
def _copy_of(run: Path):
    with tempfile.TemporaryDirectory() as tmp:
        yield Path(shutil.copytree(run, Path(tmp) / "run"))


# --- what the files are made of ---------------------------------------------------------

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -1.0, 1e308, -1e308, 1e-320, 2.5, 1e12, math.nan, math.inf]),
    st.integers(-(10**30), 10**30),
)
cells = st.one_of(
    numbers.map(repr),
    st.sampled_from(["", "nan", "inf", "-inf", "1e999", "x", "0x10", " 1", "1,2", '"']),
    st.text(max_size=8),
)
headers = st.one_of(
    st.just(["t", "v", "delta"]),
    st.lists(st.sampled_from(["t", "v", "delta", "x", "T", " t", "", "delta_left"]), max_size=6),
)


@st.composite
def schedule_text(draw) -> bytes:
    """A schedule CSV: a header (right or wrong) and rows of cells, or a well-formed one on
    a real grid with hostile values, or random bytes, or either cut at a random byte."""
    kind = draw(st.sampled_from(["cells", "grid", "bytes"]))
    if kind == "bytes":
        return draw(st.binary(max_size=3000))
    if kind == "cells":
        head = draw(headers)
        rows = draw(st.lists(st.lists(cells, max_size=5), max_size=20))
        text = "\n".join([",".join(head), *(",".join(r) for r in rows)])
    else:  # the grid of the scenario (0..6.25 s at 0.05 s), hostile values in v and delta
        t = np.arange(0.0, 6.25 + 0.025, 0.05)
        v = np.full(len(t), draw(st.floats(0.0, 2.5)))
        d = np.full(len(t), draw(st.floats(-0.5, 0.5)))
        for _ in range(draw(st.integers(0, 3))):
            col = draw(st.sampled_from([v, d]))
            col[draw(st.integers(0, len(t) - 1))] = draw(numbers)
        rows = zip(t, v, d, strict=True)
        text = "t,v,delta\n" + "\n".join(f"{a:.17g},{b:.17g},{c:.17g}" for a, b, c in rows)
    data = text.encode()
    if draw(st.booleans()):
        data = data[: draw(st.integers(0, len(data)))]
    return data


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), numbers.filter(math.isfinite), st.text(max_size=10)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def damaged_summary(draw, valid: dict) -> bytes:
    """summary.json: the run's own with one value replaced somewhere (a key of the top, of
    config.vehicle, of a trial's metrics), random JSON, random bytes, or cut short."""
    kind = draw(st.sampled_from(["edit", "json", "bytes", "cut"]))
    raw = json.dumps(valid).encode()
    if kind == "bytes":
        return draw(st.binary(max_size=2000))
    if kind == "json":
        return json.dumps(draw(json_values)).encode()
    if kind == "cut":
        return raw[: draw(st.integers(0, len(raw) - 1))]
    s = json.loads(raw)
    where = draw(st.sampled_from(["top", "vehicle", "trial", "trials_to"]))
    table = {
        "top": s,
        "vehicle": s["config"]["vehicle"],
        "trial": s["trials"][draw(st.integers(0, len(s["trials"]) - 1))],
        "trials_to": s["trials_to"],
    }[where]
    key = draw(st.sampled_from(sorted(table)))
    table[key] = draw(st.one_of(json_values, numbers))  # a non-finite float: NaN/Infinity
    return json.dumps(s).encode()


@st.composite
def damaged_trials(draw, valid: dict[str, np.ndarray]) -> bytes:
    """trials.npz: random bytes, the file cut short, or the run's arrays with one of them
    made NaN / inf / huge somewhere, misshapen, of another dtype, or left out."""
    buf = io.BytesIO()
    np.savez(buf, **valid)
    raw = buf.getvalue()
    kind = draw(st.sampled_from(["bytes", "cut", "array"]))
    if kind == "bytes":
        return draw(st.binary(max_size=2000))
    if kind == "cut":
        return raw[: draw(st.integers(0, len(raw) - 1))]
    arrays = {k: v.copy() for k, v in valid.items()}
    key = draw(st.sampled_from(sorted(arrays)))
    how = draw(st.sampled_from(["value", "shape", "dtype", "drop"]))
    a = arrays[key]
    if how == "value" and a.size:
        a.flat[draw(st.integers(0, a.size - 1))] = draw(numbers.map(float))
    elif how == "shape":
        arrays[key] = a.reshape(-1)[: draw(st.integers(0, a.size))]
    elif how == "dtype":
        arrays[key] = a.astype(draw(st.sampled_from(["U3", "int8", "bool", "complex128"])))
    else:
        del arrays[key]
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _valid_files(run: Path) -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(run / "trials.npz") as z:
        return json.loads((run / "summary.json").read_text()), {k: z[k] for k in z.files}


# --- the commands -----------------------------------------------------------------------


@seed(FUZZ_SEED)
@FUZZ
@given(data=st.data())
def test_replay_hostile_schedules(run_dir, data):
    text = data.draw(schedule_text())
    with tempfile.TemporaryDirectory() as tmp:
        csv, out = Path(tmp) / "s.csv", Path(tmp) / "replay"
        csv.write_bytes(text)
        argv = ["replay", str(csv), "--scenario", "ellipse", "--plant", "kinematic", *SMALL]
        argv += data.draw(st.sampled_from([[], ["--clip"]]))
        _clean_end([*argv, *QUIET, "--out", str(out)], written=out)
        assert csv.read_bytes() == text  # the input is never touched


@seed(FUZZ_SEED)
@FUZZ
@given(data=st.data())
def test_identify_damaged_run_directories(run_dir, data):
    summary, arrays = _valid_files(run_dir)
    part = data.draw(st.sampled_from(["trials", "summary", "scenario"]))
    with _copy_of(run_dir) as d:
        if part == "trials":
            (d / "trials.npz").write_bytes(data.draw(damaged_trials(arrays)))
        elif part == "summary":
            (d / "summary.json").write_bytes(data.draw(damaged_summary(summary)))
        else:
            toml = (d / "scenario.toml").read_bytes()
            cut = st.integers(0, len(toml)).map(lambda n: toml[:n])
            (d / "scenario.toml").write_bytes(data.draw(st.one_of(st.binary(max_size=500), cut)))
        trial = data.draw(st.sampled_from(["1", "2", "3", "0", "-1"]))
        _clean_end(["identify", str(d), "--trial", trial, "--json"])


@seed(FUZZ_SEED)
@FUZZ
@given(data=st.data())
def test_compare_damaged_run_directories(run_dir, data):
    summary, _ = _valid_files(run_dir)
    with _copy_of(run_dir) as d:
        (d / "summary.json").write_bytes(data.draw(damaged_summary(summary)))
        fmt = data.draw(st.sampled_from([[], ["--json"]]))
        _clean_end(["compare", str(run_dir), str(d), *fmt])


@seed(FUZZ_SEED)
@FUZZ
@given(data=st.data())
def test_export_damaged_run_directories(run_dir, data):
    summary, arrays = _valid_files(run_dir)
    with _copy_of(run_dir) as d:
        if data.draw(st.booleans()):
            (d / "trials.npz").write_bytes(data.draw(damaged_trials(arrays)))
        else:
            (d / "summary.json").write_bytes(data.draw(damaged_summary(summary)))
        out = d.parent / "schedule.csv"
        extra = data.draw(st.sampled_from([[], ["--trial", "1"], ["--allow-unsafe"]]))
        _clean_end(["export", str(d), "--out", str(out), *extra], written=out)
