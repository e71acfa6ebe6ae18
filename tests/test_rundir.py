"""The run directory (sim/rundir.py, docs/run_directory.md): appended trials read back
exactly, earlier trials never rewritten, and every state a kill can leave readable.

The expected arrays are the ones the run held in memory, stacked along a new trial axis
(the trials.npz layout); they are compared bit for bit, since persistence must not change
a single value.
"""

import json
import os
import shutil
from dataclasses import replace

import numpy as np
import pytest
from conftest import paper_ellipse_experiment

from ilc.errors import JetracerError
from sim.rundir import RunWriter, TrialStore, load_summary, load_trials

HEADER = {
    "protocol": "in_loop",
    "scenario": "test",
    "run_id": "test-kinematic-0",
    "plant": "kinematic",
    "config": {"ilc": {"trials": 3}},
    "feasibility": {},
    "gains": {"source": "paper"},
    "certificate": {},
    "versions": {},
}


@pytest.fixture(scope="module")
def experiment():
    return paper_ellipse_experiment(n_trials=3)


def expected(samples, trials) -> dict[str, np.ndarray]:
    """What the run held, in the trials.npz layout: extras that every trial has."""
    out = {
        "time": samples.time,
        "reference": samples.state,
        "state": np.stack([t.state for t in trials]),
        "input": np.stack([t.input for t in trials]),
        "error": np.stack([t.error for t in trials]),
    }
    for key in trials[0].extras:
        if all(key in t.extras for t in trials):
            out[f"extra_{key}"] = np.stack([t.extras[key] for t in trials])
    return out


def assert_same(got: dict, want: dict) -> None:
    assert list(got) == list(want)
    for key in want:
        assert got[key].dtype == want[key].dtype, key
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def write_run(out, samples, result, n=None) -> RunWriter:
    w = RunWriter(out, HEADER, "seed = 1\n", samples.time, samples.state, 3)
    for k, (trial, m) in enumerate(
        zip(result.trials[:n], result.metrics[:n], strict=True), start=1
    ):
        w.append(k, trial, m)
    return w


def test_appended_trials_read_back_equal_what_the_run_held(tmp_path, experiment):
    samples, result = experiment
    assert {"applied_input", "saturated", "sector"} <= set(result.trials[0].extras)
    w = write_run(tmp_path, samples, result)
    # Before the end: read from the per-trial files.
    assert_same(load_trials(tmp_path), expected(samples, result.trials))
    running = load_summary(tmp_path)
    assert running["status"] == "running"
    assert [m["trial"] for m in running["trials"]] == [1, 2, 3]
    assert running["trials"] == json.loads(json.dumps(list(result.metrics)))
    # After the end: one trials.npz, readable by plain numpy, and the store removed.
    summary = w.finish("converged", "done", 1.0)
    assert not (tmp_path / "trials").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "scenario.toml",
        "summary.json",
        "trials.npz",
    ]
    assert_same(load_trials(tmp_path), expected(samples, result.trials))
    with np.load(tmp_path / "trials.npz") as z:
        assert_same({k: z[k] for k in z.files}, expected(samples, result.trials))
    assert load_summary(tmp_path) == summary
    assert summary["trials"] == running["trials"]


def test_a_trial_without_an_extra_drops_it_and_nan_survives(tmp_path, experiment):
    # The stacked file holds the extras every trial has (as trials.npz always did); a
    # failed trial's NaN samples are stored as they are.
    samples, result = experiment
    t1, t2 = result.trials[0], result.trials[1]
    state = t2.state.copy()
    state[10:] = np.nan
    t2 = replace(t2, state=state, extras={"applied_input": t2.extras["applied_input"]})
    w = RunWriter(tmp_path, HEADER, "", samples.time, samples.state, 2)
    w.append(1, t1, result.metrics[0])
    w.append(2, t2, {**result.metrics[1], "rms_error": float("nan")})
    want = expected(samples, [t1, t2])
    assert "extra_sector" not in want
    assert_same(load_trials(tmp_path), want)
    assert load_summary(tmp_path)["trials"][1]["rms_error"] is None  # NaN -> null in JSON
    w.finish("failed", "trial 2 failed", 1.0)
    assert_same(load_trials(tmp_path), want)


def test_earlier_trials_are_never_rewritten(tmp_path, experiment):
    # O(1) per trial: appending trial k touches no file of trials 1..k-1.
    samples, result = experiment
    store = TrialStore(tmp_path)
    store.start(samples.time, samples.state)
    seen = {}
    for k, (trial, m) in enumerate(zip(result.trials, result.metrics, strict=True), start=1):
        store.append(k, trial, m)
        for f, st in seen.items():
            now = os.stat(f)
            assert (now.st_ino, now.st_mtime_ns, now.st_size) == st, f
        f = tmp_path / "trials" / f"trial_{k:06d}.npz"
        st = os.stat(f)
        seen[f] = (st.st_ino, st.st_mtime_ns, st.st_size)
    assert sorted(p.name for p in (tmp_path / "trials").iterdir()) == [
        "grid.npz",
        "trial_000001.npz",
        "trial_000002.npz",
        "trial_000003.npz",
    ]


def test_every_state_a_kill_can_leave_reads_as_a_prefix(tmp_path, experiment):
    # Each file is written to <name>.tmp and renamed into place, so a kill (or a crash)
    # leaves: trials 1..k complete, and at most one partial temporary; during the final
    # consolidation, a partial trials.npz.tmp or a store partly removed after trials.npz
    # is in place. After a power cut a renamed file may also be short. Every such state
    # must read as the trials finished before it.
    samples, result = experiment
    full = tmp_path / "full"
    write_run(full, samples, result)
    blob = (full / "trials" / "trial_000003.npz").read_bytes()
    cuts = sorted({0, 1, 30, len(blob) // 2, len(blob) - 1})

    def two_done(name):
        d = tmp_path / name
        shutil.copytree(full, d)
        (d / "trials" / "trial_000003.npz").unlink()
        return d

    for b in cuts:
        for short in ("trial_000003.npz.tmp", "trial_000003.npz"):
            d = two_done(f"cut{b}-{short}")
            (d / "trials" / short).write_bytes(blob[:b])
            assert_same(load_trials(d), expected(samples, result.trials[:2]))
            assert len(load_summary(d)["trials"]) == 2
    d = two_done("complete-tmp")
    (d / "trials" / "trial_000003.npz.tmp").write_bytes(blob)
    assert_same(load_trials(d), expected(samples, result.trials[:2]))

    # Consolidation: a partial trials.npz.tmp next to the complete store.
    done = tmp_path / "done"
    shutil.copytree(full, done)
    TrialStore(done).consolidate()
    npz = (done / "trials.npz").read_bytes()
    for b in (0, len(npz) // 2, len(npz) - 1):
        d = tmp_path / f"npz{b}"
        shutil.copytree(full, d)
        (d / "trials.npz.tmp").write_bytes(npz[:b])
        assert_same(load_trials(d), expected(samples, result.trials))
    # trials.npz in place, the store half removed (rmtree order is arbitrary).
    d = tmp_path / "half-removed"
    shutil.copytree(full, d)
    shutil.copy(done / "trials.npz", d / "trials.npz")
    (d / "trials" / "trial_000001.npz").unlink()
    (d / "trials" / "grid.npz").unlink()
    assert_same(load_trials(d), expected(samples, result.trials))


def test_a_run_directory_is_reused_only_for_a_run(tmp_path, experiment):
    samples, result = experiment
    write_run(tmp_path / "a", samples, result).finish("converged", "", 1.0)
    (tmp_path / "a" / "trials.npz.tmp").write_bytes(b"left by a kill")
    # Reusing a run directory clears every file of the earlier run, temporaries included.
    w = write_run(tmp_path / "a", samples, result, n=1)
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "scenario.toml",
        "summary.json",
        "trials",
    ]
    assert load_trials(tmp_path / "a")["state"].shape[0] == 1
    w.finish("stalled", "", 1.0)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(JetracerError, match="holds no earlier run"):
        write_run(other, samples, result)
    with pytest.raises(JetracerError, match="not a run directory"):
        load_summary(other)
    with pytest.raises(JetracerError, match="holds no trials"):
        load_trials(other)
