"""Robustness sweeps (issue 7): plan expansion, identical tables on a Dask LocalCluster and on
the local pool, a killed-and-resumed sweep, bad sweep files, tasks that raise.

The runs are the kinematic plant with the "fixed" integrator (exact arcs), the paper's printed
gains (no LMI design per run, to keep the suite fast), 3 trials: every
run is deterministic, so two sweeps of the same file must give bit-identical tables (the
wall time column aside), whatever the backend and the order the runs finished in.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

# The "sweep" extra (dask[distributed], pyarrow); skipped, saying so, where it is not installed.
pytest.importorskip("pyarrow", reason="sweeps need the 'sweep' extra: pip install -e .[sweep]")
pytest.importorskip("distributed", reason="sweeps need the 'sweep' extra: pip install -e .[sweep]")

import pyarrow.csv as pacsv  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from ilc.errors import JetracerError  # noqa: E402
from sim.sweeps import sweep as sw  # noqa: E402
from sim.sweeps.sweep_exec import LocalPool, make_backend, run_one, run_sweep  # noqa: E402
from sim.sweeps.sweep_table import identity  # noqa: E402

SMALL = """
name = "small"
base = "ellipse"
[set]
"plant.integrator" = "fixed"
"ilc.trials" = 3
"ilc.gains" = "paper"
[grid]
plant.friction = [0.5, 1.0]
"reference.duration" = [6.283185307179586, 9.0]
[random.v0]
key = "initial_input.v"
dist = "uniform"
low = 0.8
high = 1.2
count = 2
seed = 1
"""
N_SMALL = 8  # 2 x 2 grid x 2 draws


def write(tmp: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


# -- the plan -------------------------------------------------------------------------------


def test_plan_is_the_full_factorial_in_file_order(tmp_path):
    s = sw.load_sweep(write(tmp_path, SMALL))
    runs = sw.plan(s)
    assert len(runs) == N_SMALL == s.size
    assert s.keys == ("plant.friction", "reference.duration", "initial_input.v")
    # The last axis varies fastest; indices are positions in the product.
    assert [r.index for r in runs] == list(range(N_SMALL))
    assert [dict(r.params)["plant.friction"] for r in runs] == [0.5] * 4 + [1.0] * 4
    assert [dict(r.params)["reference.duration"] for r in runs[:4]] == [6.283185307179586] * 2 + [
        9.0
    ] * 2
    # Every run's scenario carries the fixed overrides and its own values.
    r = runs[5]
    assert r.scenario.plant.integrator == "fixed" and r.scenario.ilc.trials == 3
    assert r.scenario.plant.friction == 1.0
    assert r.scenario.initial_input.v == dict(r.params)["initial_input.v"]
    assert r.run_id.startswith("0005-") and len({x.run_id for x in runs}) == N_SMALL


def test_random_axes_are_seeded_numpy_generator_draws(tmp_path):
    runs = sw.plan(sw.load_sweep(write(tmp_path, SMALL)))
    again = sw.plan(sw.load_sweep(write(tmp_path, SMALL, "again.toml")))
    assert [r.params for r in runs] == [r.params for r in again]
    # The draws are numpy.random.default_rng(seed).uniform(low, high, count), in order.
    expected = np.random.default_rng(1).uniform(0.8, 1.2, 2)
    assert [dict(r.params)["initial_input.v"] for r in runs[:2]] == list(expected)
    other = sw.plan(sw.load_sweep(write(tmp_path, SMALL.replace("seed = 1", "seed = 2"), "o.toml")))
    assert [r.params for r in other] != [r.params for r in runs]


def test_distributions_groups_and_repeats():
    raw = {
        "base": "ellipse",
        "random": {
            "mu": {
                "key": "plant.friction",
                "dist": "loguniform",
                "low": 0.2,
                "high": 1.0,
                "count": 5,
                "seed": 3,
                "group": "g",
            },
            "T": {
                "key": "reference.duration",
                "dist": "normal",
                "mean": 8.0,
                "sd": 4.0,
                "low": 6.0,
                "high": 10.0,
                "count": 5,
                "seed": 4,
                "group": "g",
            },
            "gains": {
                "key": "ilc.gains",
                "dist": "choice",
                "values": ["designed", "paper"],
                "count": 2,
                "seed": 0,
            },
        },
        "repeats": 3,
    }
    s = sw.parse_sweep(raw)
    # The group is one axis of 5 jointly drawn points; then the choice axis; then repeats.
    assert [a.keys for a in s.axes] == [
        ("plant.friction", "reference.duration"),
        ("ilc.gains",),
        ("seed",),
    ]
    assert s.size == 5 * 2 * 3
    mu = np.array([p[0] for p in s.axes[0].values])
    T = np.array([p[1] for p in s.axes[0].values])
    np.testing.assert_array_equal(
        mu, np.exp(np.random.default_rng(3).uniform(np.log(0.2), np.log(1.0), 5))
    )
    assert np.all((T >= 6.0) & (T <= 10.0))  # normal draws clipped to [low, high]
    assert [p[0] for p in s.axes[2].values] == [0, 1, 2]  # base seed 0 + repeat
    assert all(p[0] in ("designed", "paper") for p in s.axes[1].values)


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"base": "ellipse", "grd": {}}, "unknown key 'grd'"),
        ({"grid": {}}, "missing key 'base'"),
        ({"base": "nope.toml"}, "neither a built-in scenario"),
        ({"base": "ellipse", "grid": {"plant.friction": 0.5}}, "must be a non-empty list"),
        (
            {"base": "ellipse", "set": {"plant.friction": 0.5}, "grid": {"plant.friction": [1.0]}},
            "both fixed in \\[set\\] and swept",
        ),
        (
            {
                "base": "ellipse",
                "random": {"x": {"key": "plant.friction", "dist": "beta", "count": 2, "seed": 0}},
            },
            "dist must be one of",
        ),
        (
            {
                "base": "ellipse",
                "random": {
                    "x": {
                        "key": "plant.friction",
                        "dist": "uniform",
                        "low": 1.0,
                        "count": 2,
                        "seed": 0,
                    }
                },
            },
            "missing key 'random.x.high'",
        ),
        (
            {
                "base": "ellipse",
                "random": {
                    "x": {
                        "key": "plant.friction",
                        "dist": "uniform",
                        "low": 0.1,
                        "high": 1.0,
                        "sd": 1.0,
                        "count": 2,
                        "seed": 0,
                    }
                },
            },
            "random.x.sd does not apply",
        ),
        (
            {
                "base": "ellipse",
                "random": {
                    "x": {
                        "key": "plant.friction",
                        "dist": "uniform",
                        "low": 0.1,
                        "high": 1.0,
                        "cnt": 2,
                        "seed": 0,
                    }
                },
            },
            "unknown key 'random.x.cnt'",
        ),
        (
            {
                "base": "ellipse",
                "grid": {"plant.friction": [0.5, 1.0]},
                "report": {"heatmap": ["plant.friction", "ilc.trials"]},
            },
            "report.heatmap key 'ilc.trials' is not a grid or random axis",
        ),
        ({"base": "ellipse", "repeats": 2, "grid": {"seed": [1, 2]}}, "give 'repeats' or"),
    ],
)
def test_bad_sweep_tables_name_the_key(raw, match):
    with pytest.raises(JetracerError, match=match):
        sw.parse_sweep(raw)


def test_every_generated_scenario_is_validated_while_planning():
    s = sw.parse_sweep(
        {"base": "ellipse", "grid": {"plant.friction": [0.5, -1.0, -2.0], "ilc.trials": [2, 3]}}
    )
    with pytest.raises(
        JetracerError,
        match=r"run 2 \(plant.friction = -1.0, ilc.trials = 2\)"
        r".*plant.friction must lie in.*\(and 3 more bad runs\)",
    ):
        sw.plan(s)
    s = sw.parse_sweep({"base": "ellipse", "grid": {"plant.frction": [0.5]}})
    with pytest.raises(JetracerError, match="unknown key 'plant.frction'"):
        sw.plan(s)


# -- running sweeps -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_sweeps(tmp_path_factory):
    """The SMALL sweep run twice: on the local pool (2 processes) and on a real Dask
    LocalCluster (2 worker processes, 1 thread each)."""
    tmp = tmp_path_factory.mktemp("sweeps")
    path = write(tmp, SMALL)
    s = sw.load_sweep(path)
    runs = sw.plan(s)
    results = {}
    for name, backend in (("pool", LocalPool(2)), ("dask", make_backend(scheduler="local:2"))):
        try:
            results[name] = run_sweep(s, runs, tmp / name, backend, progress=False)
        finally:
            backend.close()
    return path, s, runs, results


def test_dask_and_local_pool_give_identical_tables(small_sweeps):
    _, _, runs, res = small_sweeps
    pool, dask = (pq.read_table(res[k].table) for k in ("pool", "dask"))
    assert pool.num_rows == dask.num_rows == N_SMALL
    assert identity(pool) == identity(dask)
    assert pool.column("index").to_pylist() == list(range(N_SMALL))  # ordered by run index
    # The runs really ran: kinematic fixed-step ILC lowers the error trial by trial.
    rows = pool.to_pylist()
    assert all(r["status"] in ("converged", "stalled") and r["trials"] == 3 for r in rows)
    assert all(r["rms_error_final"] < r["rms_error_first"] for r in rows)
    # floor = mean rms_error of the last (up to) 5 trials = all 3 here, from summary.json.
    summary = json.loads((res["pool"].out / "runs" / runs[0].run_id / "summary.json").read_text())
    rms = [m["rms_error"] for m in summary["trials"]]
    assert rows[0]["floor"] == pytest.approx(np.mean(rms), rel=1e-12)
    assert math.isnan(rows[0]["sideslip_peak"])  # the kinematic plant reports no slip
    # wall_time is prepare + execute on the worker (sim/sweeps/sweep_table.py); no bound on its
    # size (no timing in tests), but nested intervals of one monotonic clock: each row's
    # wall_time holds its run's own wall_time (summary.json), which holds its trials'.
    for r in rows:
        run = json.loads((res["pool"].out / "runs" / r["run_id"] / "summary.json").read_text())
        trials = sum(m["wall_time"] for m in run["trials"])
        assert 0.0 < trials <= run["wall_time"] <= r["wall_time"], (r["run_id"], trials)
    # and the report prints the table's median and total (3 and 4 significant digits)
    walls = [r["wall_time"] for r in rows]
    report = (res["pool"].out / "report.md").read_text()
    assert f"median {np.median(walls):.3g} s, total {np.sum(walls):.4g} s" in report
    # The CSV holds the same table.
    csv = pacsv.read_csv(res["pool"].out / "results.csv")
    assert csv.column("run_id").to_pylist() == pool.column("run_id").to_pylist()
    np.testing.assert_array_equal(csv.column("floor").to_numpy(), pool.column("floor").to_numpy())


def test_sweep_directory_holds_rows_runs_report(small_sweeps):
    _, _, runs, res = small_sweeps
    out = res["pool"].out
    assert sorted(p.stem for p in (out / "rows").glob("*.json")) == [r.run_id for r in runs]
    assert (out / "runs" / runs[0].run_id / "trials.npz").is_file()
    assert not (out / "runs" / runs[0].run_id / "recording.rrd").exists()  # not asked for
    assert not list(out.rglob("*.tmp"))
    report = (out / "report.md").read_text()
    assert "## `floor` over `plant.friction`" in report and "figures/heatmap.png" in report
    for fig in ("heatmap.png", "final_errors.png"):
        assert (out / "figures" / fig).stat().st_size > 1000


def test_directory_of_another_sweep_is_refused(small_sweeps, tmp_path):
    path, s, runs, res = small_sweeps
    with pytest.raises(JetracerError, match="not empty; pass --resume"):
        run_sweep(s, runs, res["pool"].out, LocalPoolStub(), progress=False)
    other = sw.plan(sw.parse_sweep({"base": "ellipse", "grid": {"plant.friction": [0.3]}}))
    with pytest.raises(JetracerError, match="holds a different sweep"):
        run_sweep(s, other, res["pool"].out, LocalPoolStub(), resume=True, progress=False)


class LocalPoolStub:
    """A backend that must never be asked to run anything."""

    name = "stub"

    def slots(self) -> int:
        return 1

    def submit(self, *args):
        raise AssertionError("nothing should be submitted")


def _python_env() -> dict[str, str]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


def test_killed_sweep_resumes_to_the_uninterrupted_table(small_sweeps, tmp_path):
    path, _, runs, res = small_sweeps
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "scenarios",
        "sweep",
        str(path),
        "--workers",
        "2",
        "--out",
        str(out),
        "--quiet",
    ]
    proc = subprocess.Popen(
        cmd,
        env=_python_env(),
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 120
        while len(list((out / "rows").glob("*.json"))) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no rows after 120 s"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)  # the sweep process only: its workers must follow
        proc.wait()
        kept = {p.name: p.stat().st_mtime_ns for p in (out / "rows").glob("*.json")}
        assert 2 <= len(kept) < N_SMALL, "the sweep finished before it could be killed"
        deadline = time.monotonic() + 10
        while _group_alive(proc.pid):  # workers exit once their parent is gone
            assert time.monotonic() < deadline, "workers outlived the killed sweep"
            time.sleep(0.1)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    done = subprocess.run(
        cmd + ["--resume"], env=_python_env(), capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert f"{len(kept)} resumed" in done.stdout
    # Rows finished before the kill were kept, not run again.
    assert {p: (out / "rows" / p).stat().st_mtime_ns for p in kept} == kept
    assert identity(pq.read_table(out / "results.parquet")) == identity(
        pq.read_table(res["pool"].table)
    )


# A task that raises for run 1 (must be module level: the workers import it).
def raising_task(spec, run_dir, recording, figures):
    if spec.index == 1:
        raise RuntimeError("injected fault")
    return run_one(spec, run_dir, recording, figures)


def test_a_task_that_raises_is_a_failed_row_and_the_sweep_goes_on(tmp_path):
    # Run 2 is a reference the limited kinematic plant cannot drive (12 m/s > 2.5 m/s):
    # config.load accepts it, sim.run.runner.prepare raises JetracerError inside the task.
    s = sw.parse_sweep(
        {
            "base": "ellipse",
            "set": {"plant.integrator": "fixed", "ilc.trials": 2, "plant.limits": True},
            "grid": {"reference.duration": [28.0, 20.0, 1.0]},
        }
    )
    runs = sw.plan(s)
    backend = LocalPool(2)
    try:
        result = run_sweep(s, runs, tmp_path / "faults", backend, progress=False, task=raising_task)
    finally:
        backend.close()
    rows = pq.read_table(result.table).to_pylist()
    assert rows[0]["status"] in ("converged", "stalled")
    assert [r["status"] for r in rows[1:]] == ["failed", "failed"]
    assert rows[0]["trials"] == 2
    assert rows[1]["reason"] == "task raised RuntimeError: injected fault"
    assert "infeasible" in rows[2]["reason"] and "speed" in rows[2]["reason"]
    assert result.failed == 2 and result.rows == 3 and result.lost == 0


# -- the command line -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, match",
    [
        (SMALL.replace("[grid]", "[grd]"), "unknown key 'grd'"),
        (SMALL.replace("[0.5, 1.0]", "[0.5, -1.0]"), "plant.friction must lie in"),
        (SMALL.replace('base = "ellipse"', 'base = "missing.toml"'), "missing.toml"),
        (SMALL.replace('"ilc.trials" = 3', '"ilc.trails" = 3'), "unknown key 'ilc.trails'"),
    ],
)
def test_bad_sweep_file_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, text, match):
    from scenarios.cli import main

    path = write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("jetracer-ilc: error: ") and match in err
    assert not out.exists()


def test_dry_run_lists_the_plan(tmp_path, capsys):
    from scenarios.cli import main

    out = tmp_path / "out"
    assert main(["sweep", str(write(tmp_path, SMALL)), "--dry-run", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == f"{N_SMALL} runs" and lines[0].startswith("0000-")
    assert not out.exists()
