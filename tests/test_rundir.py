"""The run directory (sim/run/rundir.py, docs/run_directory.md): appended trials read back
exactly, earlier trials never rewritten, and every state a kill can leave readable.

The expected arrays are the ones the run held in memory, stacked along a new trial axis
(the trials.npz layout); they are compared bit for bit, since persistence must not change
a single value.
"""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
from conftest import paper_ellipse_experiment

from ilc.errors import JetracerError
from sim.run.rundir import LOCK_FILE, RunWriter, TrialStore, load_summary, load_trials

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


def write_run(out, samples, result, n=None, force=False) -> RunWriter:
    w = RunWriter(out, HEADER, "seed = 1\n", samples.time, samples.state, 3, force=force)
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
    # O(1) per trial: appending trial k only appends; every byte trials 1..k-1 wrote
    # stays where it was (files only grow, their earlier content unchanged).
    samples, result = experiment
    store = TrialStore(tmp_path)
    store.start(samples.time, samples.state)
    before: dict = {}
    for k, (trial, m) in enumerate(zip(result.trials, result.metrics, strict=True), start=1):
        store.append(k, trial, m)
        now = {f.name: f.read_bytes() for f in (tmp_path / "trials").iterdir()}
        for name, blob in before.items():
            assert now[name][: len(blob)] == blob, name
        before = now
    store.close()
    names = {"grid.npz", "index.jsonl", "state.bin", "input.bin", "error.bin"}
    assert names <= set(before)
    assert len(before["index.jsonl"].splitlines()) == 3
    # An array file holds the trials' raw bytes back to back, nothing else.
    assert before["state.bin"] == b"".join(t.state.tobytes() for t in result.trials)


def _truncations(n: int) -> list[int]:
    return sorted({0, 1, n // 3, n // 2, n - 1})


def test_every_state_a_kill_can_leave_reads_as_a_prefix(tmp_path, experiment):
    # A trial is committed by its index line, appended after its array bytes. A kill (or a
    # crash) therefore leaves trials 1..k committed plus an uncommitted tail: any prefix
    # of trial k+1's array bytes, and any prefix of its index line. A power cut can also
    # leave committed bytes short or garbled (nothing is fsynced per trial). During the
    # final consolidation it leaves a partial trials.npz.tmp, or trials.npz in place with
    # the store partly removed. Every such state must read as the trials before it.
    samples, result = experiment
    full = tmp_path / "full"
    write_run(full, samples, result)
    store = full / "trials"
    index = (store / "index.jsonl").read_bytes()
    lines = index.splitlines(keepends=True)
    two = b"".join(lines[:2])
    third_state = len(result.trials[2].state.tobytes())
    want2 = expected(samples, result.trials[:2])
    want3 = expected(samples, result.trials)

    def state(name, index_bytes, cut_bin=None, cut_at=None, flip=None):
        d = tmp_path / name
        shutil.copytree(full, d)
        (d / "trials" / "index.jsonl").write_bytes(index_bytes)
        if cut_bin is not None:
            f = d / "trials" / cut_bin
            f.write_bytes(f.read_bytes()[:cut_at])
        if flip is not None:
            f = d / "trials" / flip
            b = bytearray(f.read_bytes())
            b[-5] ^= 0xFF
            f.write_bytes(bytes(b))
        return d

    def check(d, want):
        assert_same(load_trials(d), want)
        assert len(load_summary(d)["trials"]) == want["state"].shape[0]

    # Killed while writing trial 3's arrays: its index line not written, bytes partial.
    size = (store / "state.bin").stat().st_size
    for cut in _truncations(third_state):
        check(state(f"bytes{cut}", two, "state.bin", size - third_state + cut), want2)
    # Killed while writing its index line: any prefix of the line.
    for cut in _truncations(len(lines[2])):
        check(state(f"line{cut}", two + lines[2][:cut]), want2)
    # Committed but a power cut lost or garbled its bytes.
    check(state("short", index, "error.bin", size - 8), want2)
    check(state("garbled", index, flip="error.bin"), want2)
    # Nothing lost: all three.
    check(state("whole", index), want3)

    # Consolidation: a partial trials.npz.tmp next to the complete store.
    done = tmp_path / "done"
    shutil.copytree(full, done)
    TrialStore(done).consolidate()
    npz = (done / "trials.npz").read_bytes()
    for cut in (0, len(npz) // 2, len(npz) - 1):
        d = tmp_path / f"npz{cut}"
        shutil.copytree(full, d)
        (d / "trials.npz.tmp").write_bytes(npz[:cut])
        check(d, want3)
    # trials.npz in place, the store half removed (rmtree order is arbitrary).
    d = tmp_path / "half-removed"
    shutil.copytree(full, d)
    shutil.copy(done / "trials.npz", d / "trials.npz")
    (d / "trials" / "state.bin").unlink()
    (d / "trials" / "grid.npz").unlink()
    assert_same(load_trials(d), want3)


def test_a_run_directory_is_reused_only_for_a_run(tmp_path, experiment):
    samples, result = experiment
    write_run(tmp_path / "a", samples, result).finish("converged", "", 1.0)
    (tmp_path / "a" / "trials.npz.tmp").write_bytes(b"left by a kill")
    # An earlier run is never replaced silently; with force, every file of it goes,
    # temporaries included.
    with pytest.raises(JetracerError, match="holds an earlier run; pass --force"):
        write_run(tmp_path / "a", samples, result, n=1)
    w = write_run(tmp_path / "a", samples, result, n=1, force=True)
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        LOCK_FILE,  # held while the run writes (issue 16), removed at finish
        "scenario.toml",
        "summary.json",
        "trials",
    ]
    w.trials.close()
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


def test_a_damaged_trials_file_is_refused_without_leaking_its_handle(tmp_path):
    """A truncated trials.npz is one JetracerError, and the file is closed when it is
    raised: np.load keeps its own handle open when the zip directory is unreadable (a
    ResourceWarning at garbage collection), so the reader passes it an open file it owns."""
    import gc
    import warnings

    np.savez(tmp_path / "whole.npz", time=np.arange(4.0))
    whole = (tmp_path / "whole.npz").read_bytes()
    (tmp_path / "trials.npz").write_bytes(whole[: len(whole) // 2])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        with pytest.raises(JetracerError, match="damaged or not a trials file"):
            load_trials(tmp_path)
        gc.collect()
    assert [w for w in caught if issubclass(w.category, ResourceWarning)] == []
