"""The behaviour fingerprint of bench/compare_behaviour.py: the check that a refactor left
results bit for bit unchanged must itself find a change, and must find none between two
runs of the same cases (runs are deterministic for a seed)."""

import importlib.util
import json
from pathlib import Path

import numpy as np

_SPEC = importlib.util.spec_from_file_location(
    "compare_behaviour", Path(__file__).resolve().parent.parent / "bench" / "compare_behaviour.py"
)
cb = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(cb)

# Cheap cases through three routes: the RK45 kinematic plant with designed gains, a
# baseline law on the fixed-step plant, the MuJoCo car.
CHEAP = ["ellipse_rk45", "law_feedback", "mj_robot"]


def test_two_captures_are_identical_and_a_change_is_found(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert cb.capture(a, CHEAP) == CHEAP
    cb.capture(b, CHEAP)
    assert cb.compare(a, b) == {name: [] for name in CHEAP}

    # One bit of one array changed: found, with the array named.
    npz = b / "mj_robot" / "trials.npz"
    with np.load(npz) as f:
        arrays = dict(f)
    arrays["state"] = arrays["state"].copy()
    arrays["state"][1, 10, 0] = np.nextafter(arrays["state"][1, 10, 0], np.inf)
    np.savez_compressed(npz, **arrays)
    # A summary metric changed: found; a wall time changed: ignored (a rerun changes it).
    path = b / "law_feedback" / "summary.json"
    summary = json.loads(path.read_text())
    summary["trials"][0]["rms_error"] += 1e-15
    summary["trials"][1]["wall_time"] += 1.0
    path.write_text(json.dumps(summary))

    result = cb.compare(a, b)
    assert result["ellipse_rk45"] == []
    assert len(result["mj_robot"]) == 1
    assert result["mj_robot"][0].startswith("trials.npz[state]: differs")
    assert len(result["law_feedback"]) == 1
    assert result["law_feedback"][0].startswith("summary.trials[0].rms_error")
