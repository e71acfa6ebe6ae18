"""Designs cached by content (sim/run/design_cache.py, issue 27): a hit returns the same design
and imports no solver; every input is in the key; corrupt or foreign entries are ignored
with one line; --no-cache; the size cap; `design` and `run` say which; a sweep solves each
distinct design once."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from ilc.objective import DesignObjective, LagRange
from scenarios.cmd_design import format_design
from sim.run import design_cache as dc

SMALL = {"n_sectors": 2, "certify": True}  # a quick design with every part (certificates)
OBJ = {"objective": DesignObjective(6.0, 0.05), "lag": LagRange(tau_v=(0.1, 0.2))}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv(dc.ENV_DIR, str(folder))
    return folder


def test_suite_never_uses_the_users_cache():
    # tests/conftest.py points the whole suite at a fresh temporary folder
    folder = dc.cache_dir().resolve()
    assert str(folder).startswith(str(Path(tempfile.gettempdir()).resolve()))


def test_a_hit_is_the_same_design(cache):
    first, out1 = dc.design(**SMALL, **OBJ)
    again, out2 = dc.design(**SMALL, **OBJ)
    assert (out1.status, out2.status) == ("solved", "cached")
    assert out1.path == out2.path and out1.path.parent == cache
    assert again.to_dict() == first.to_dict()
    assert format_design(again) == format_design(first)
    for a, b in zip(again.sectors, first.sectors, strict=True):  # bit for bit, not rounded
        assert np.array_equal(a.K1, b.K1) and np.array_equal(a.K2, b.K2)
        assert a.margin == b.margin and a.lmi.face_margin == b.lmi.face_margin
        assert np.array_equal(
            a.certificate.certificates[0].learning_eigenvalues,
            b.certificate.certificates[0].learning_eigenvalues,
        )
    np.testing.assert_array_equal(again.schedule.lead, first.schedule.lead)


def test_every_input_is_in_the_key():
    base = dc.design_inputs(4, **OBJ)
    keys = {dc.design_key(base)}
    for change in (
        {"n_sectors": 2},
        {"vertices_per_sector": 2},
        {"vertex_angles": [0.5, 2.0, 4.0, 5.0]},
        {"lemma": 3},
        {"solver": "scs"},
        {"certify": False},
        {"objective": DesignObjective(6.0, 0.05, harmonics=5)},
        {"objective": DesignObjective(6.0, 0.04)},
        {"objective": DesignObjective(7.0, 0.05)},
        {"lag": LagRange(tau_v=(0.1, 0.25))},
        {"lag": LagRange(tau_v=(0.1, 0.2), pose_delay=(0.02, 0.02))},
    ):
        args = {"n_sectors": 4, **OBJ, **change}
        keys.add(dc.design_key(dc.design_inputs(**args)))
    assert len(keys) == 12
    assert dc.design_key(dc.design_inputs(4, **OBJ)) == dc.design_key(base)
    env = base["environment"]
    assert set(dc.PACKAGES) <= set(env) and len(env["ilc_source"]) == 64


def test_a_hit_imports_no_solver(cache):
    dc.design(**SMALL, **OBJ)
    code = (
        "import sys\n"
        "from ilc.objective import DesignObjective, LagRange\n"
        "from sim.run import design_cache as dc\n"
        "d, out = dc.design(n_sectors=2, objective=DesignObjective(6.0, 0.05), "
        "lag=LagRange(tau_v=(0.1, 0.2)))\n"
        "print(out.status, d.schedule.K2[0, 0, 0])\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('cvxpy', 'clarabel', 'scs')))\n"
        "print('scipy.optimize' in sys.modules, 'scipy.linalg' in sys.modules)\n"
    )
    env = {**os.environ, dc.ENV_DIR: str(cache)}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    status, mods, scipy_mods = res.stdout.splitlines()
    assert status.split()[0] == "cached"
    assert mods == "[]"
    assert scipy_mods == "False False"


@pytest.mark.parametrize(
    "content, why",
    [
        ("{ not json", "corrupt"),
        (json.dumps({"format": 1, "key": "another", "design": {}}), "foreign"),
        (json.dumps({"format": 99}), "foreign"),
        (json.dumps({"format": 1, "key": "KEY", "design": {"__dc__": "os.system"}}), "foreign"),
        (json.dumps({"format": 1, "key": "KEY", "design": {"__dc__": "ilc.design.Design"}}),
         "corrupt"),
    ],
)  # fmt: skip
def test_a_bad_entry_is_ignored_with_one_line(cache, content, why):
    key = dc.design_key(dc.design_inputs(**SMALL, **OBJ))
    cache.mkdir()
    path = cache / f"{key}.json"
    path.write_text(content.replace("KEY", key))
    err = io.StringIO()
    design, out = dc.design(**SMALL, **OBJ, stream=err)
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and why in lines[0] and str(path) in lines[0]
    assert out.status == "solved"
    again, out2 = dc.design(**SMALL, **OBJ, stream=err)  # replaced by a good entry
    assert out2.status == "cached" and again.to_dict() == design.to_dict()
    assert len(err.getvalue().splitlines()) == 1


def test_no_cache_reads_and_writes_nothing(cache):
    dc.design(**SMALL, **OBJ)
    entries = sorted(cache.iterdir())
    (cache / entries[0].name).write_text("{ corrupt")  # would be reported if read
    err = io.StringIO()
    _, out = dc.design(**SMALL, **OBJ, use_cache=False, stream=err)
    assert out.status == "uncached" and err.getvalue() == ""
    assert sorted(cache.iterdir()) == entries


def test_size_cap_removes_the_least_recently_used(cache, monkeypatch):
    cache.mkdir()
    for i, age in enumerate((300, 100, 200)):
        p = cache / f"{i}.json"
        p.write_text("x" * 1000)
        os.utime(p, (1e9 - age, 1e9 - age))
    removed = dc.prune(cache, limit=2000)
    assert [p.name for p in removed] == ["0.json"]  # the oldest
    monkeypatch.setenv(dc.ENV_MAX_MB, str(1000 / 1024 / 1024))
    removed = dc.prune(cache, keep=cache / "1.json")
    assert [p.name for p in removed] == ["2.json"]  # 1.json is the one just written
    assert sorted(p.name for p in cache.iterdir()) == ["1.json"]


def test_design_and_run_say_whether_the_design_was_cached(cache, tmp_path):
    args = ["design", "--sectors", "2", "--duration", "5.5"]
    first, second, off = run_cli(*args), run_cli(*args), run_cli(*args, "--no-cache")
    assert [r.returncode for r in (first, second, off)] == [0, 0, 0]
    assert first.stderr.startswith("design: solved in ")
    assert second.stderr.startswith("design: cached (")
    assert off.stderr.startswith("design: solved in ") and "(not cached)" in off.stderr
    assert first.stdout == second.stdout == off.stdout
    run = ["run", "ellipse", "--trials", "1", "--no-figures", "--no-recording", "--quiet"]
    r1 = run_cli(*run, "--out", str(tmp_path / "r1"))
    r2 = run_cli(*run, "--out", str(tmp_path / "r2"))
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    assert "design: solved in" in r1.stderr.splitlines()[1]
    assert r2.stderr.splitlines()[1].startswith("design: cached (")
    s1, s2 = (json.loads((tmp_path / r / "summary.json").read_text()) for r in ("r1", "r2"))
    assert s1["certificate"] == s2["certificate"]  # the run's record is the same either way
    assert s1["trials"][0]["rms_error"] == s2["trials"][0]["rms_error"]


SWEEP = """name = "four-designs"
base = "ellipse"
[set]
"plant.integrator" = "fixed"
"ilc.trials" = 1
[grid]
"plant.friction" = [0.5, 0.9]
"reference.duration" = [6.0, 8.0, 10.0, 12.0]
"""


def test_a_sweep_solves_each_distinct_design_once(cache, tmp_path):
    """8 runs, 2 frictions x 4 trial lengths: the friction is no input of the design, the
    length is (the objective's duration), so 4 designs; 2 workers share the cache folder."""
    from sim.sweeps import sweep as sw
    from sim.sweeps.sweep_exec import LocalPool, run_sweep

    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    spec = sw.load_sweep(path)
    runs = sw.plan(spec)
    backend = LocalPool(2)
    try:
        res = run_sweep(spec, runs, tmp_path / "out", backend, progress=False)
    finally:
        backend.close()
    assert res.failed == 0 and res.rows == 8
    assert res.designs_solved == 4
    rows = [json.loads(p.read_text()) for p in sorted((res.out / "rows").glob("*.json"))]
    assert sorted(r["design"] for r in rows) == ["cached"] * 4 + ["solved"] * 4
    assert "Designs: 4 solved, 4 read from the design cache" in res.report.read_text()
    assert len(list(cache.glob("*.json"))) == 4
