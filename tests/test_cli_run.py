"""`jetracer-ilc run` end to end: run directory contents, bad input handling (issue 3)."""

import json
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
from conftest import child_pids, run_cli, wait_for_exit
from rerun.chunk import RrdReader

from ilc.errors import JetracerError
from sim.run.rundir import load_summary, load_trials


def test_run_writes_the_run_directory(tmp_path):
    out = tmp_path / "run"
    r = run_cli(
        "run",
        "ellipse",
        "--trials",
        "3",
        "--set",
        "plant.integrator=fixed",
        "--out",
        str(out),
        "--no-recording",
        "--no-figures",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for key in (
        "scenario",
        "plant",
        "status",
        "config",
        "feasibility",
        "gains",
        "certificate",
        "trials",
    ):
        assert key in s
    assert [t["trial"] for t in s["trials"]] == [1, 2, 3]
    for key in ("rms_error", "max_error", "rms_position_error", "final_error"):
        assert all(np.isfinite(t[key]) for t in s["trials"])
    z = np.load(out / "trials.npz")
    assert z["state"].shape == (3, len(z["time"]), 3)
    assert z["input"].shape == (3, len(z["time"]), 2)
    # rms_error is the RMS over time of ||e|| (issue 3 item 7).
    e = z["error"][2]
    assert s["trials"][2]["rms_error"] == pytest.approx(np.sqrt(np.mean(np.sum(e**2, 1))))
    # The resolved scenario runs again to the same numbers.
    again = tmp_path / "again"
    r = run_cli(
        "run",
        str(out / "scenario.toml"),
        "--out",
        str(again),
        "--no-recording",
        "--no-figures",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    s2 = json.loads((again / "summary.json").read_text())
    assert [t["rms_error"] for t in s2["trials"]] == [t["rms_error"] for t in s["trials"]]


BAD = {
    "unknown.toml": '[plant]\nkind = "kinematic"\nfrction = 1.0\n',
    "negative.toml": "[plant]\nfriction = -0.5\n",
    "malformed.toml": "[plant\nkind=",
    "infeasible.toml": '[reference]\nkind = "lissajous"\n[plant]\nlimits = true\n',
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_scenarios_one_line_exit_2_nothing_written(tmp_path, name):
    f = tmp_path / name
    f.write_text(BAD[name])
    out = tmp_path / "out"
    r = run_cli("run", str(f), "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jetracer-ilc: error:"), r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists()


def test_bad_arguments_exit_2(tmp_path):
    for args in (
        ["run"],
        ["run", "ellipse", "--trials", "x"],
        ["run", "nosuch"],
        ["run", "ellipse", "--set", "ilc.trials=0"],
    ):
        r = run_cli(*args, "--out", str(tmp_path / "o"))
        assert r.returncode == 2, args
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "o").exists()


def test_a_killed_run_keeps_every_finished_trial(tmp_path):
    # Issue 5: a real `jetracer-ilc run` killed (SIGKILL) after a few trials, at whatever
    # moment the poll lands on; the trials it finished are all readable, from the recording
    # (completed by its writer process, which outlives the run) and from the per-trial
    # files of trials/ (sim.run.rundir, one file
    # renamed into place per finished trial), and they agree. A trial is stored before it
    # is recorded (issue 16), so the recording may lack the last stored trial, never hold
    # one the store lacks.
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "scenarios",
            "run",
            "ellipse_slow",
            "--plant",
            "mujoco",
            "--trials",
            "200",
            "--out",
            str(out),
            "--no-figures",
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            try:
                done = len(load_summary(out)["trials"])
            except JetracerError:
                done = 0
            if done >= 3 or proc.poll() is not None:
                break
            time.sleep(0.05)
        writers = child_pids(proc.pid)  # the recording's writer process
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    # the writer outlives the run: it writes every trial it was handed, then the footer
    wait_for_exit(writers)
    summary = load_summary(out)
    k = len(summary["trials"])
    assert 3 <= k < 200 and summary["status"] == "running"
    assert [t["trial"] for t in summary["trials"]] == list(range(1, k + 1))
    assert not (out / "trials.npz").exists()  # written only when a run ends
    z = load_trials(out)
    assert z["error"].shape[0] == k
    # The metrics stored with each trial are those of its arrays (rms over t of ||e||).
    rms = np.sqrt(np.mean(np.sum(z["error"] ** 2, axis=2), axis=1))
    np.testing.assert_allclose([t["rms_error"] for t in summary["trials"]], rms, rtol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "footer missing" warning: the writer closed it
        chunks = RrdReader(out / "recording.rrd").stream().to_chunks()
        assert not [c for c in chunks if c.entity_path == f"/signals/trial_{k + 1:03d}"]
        for j in range(1, k + 1):
            entity = f"/signals/trial_{j:03d}"  # every registered channel of trial j
            rows = [
                c.to_record_batch()
                for c in chunks
                if c.entity_path == entity and "Scalars:scalars" in c.to_record_batch().schema.names
            ]
            if j == k and not rows:
                continue  # killed between storing trial k and logging it (stored first)
            assert rows, entity
            names = rows[0].column("SeriesLines:names").to_pylist()[0]  # on the first row
            error = [names.index(n) for n in ("e_x", "e_y", "e_theta")]
            values = np.concatenate(
                [np.array(rb.column("Scalars:scalars").to_pylist())[:, error] for rb in rows]
            )
            np.testing.assert_array_equal(values, z["error"][j - 1])
