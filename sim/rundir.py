"""The run directory: every file a run writes, and the one way to read them back.

Layout (docs/run_directory.md says the same, with the reasons):

    scenario.toml        the scenario as resolved (runs again to the same result)
    summary.json         written when the run starts (status "running", "trials": []) and
                         once more when it ends (final status, every trial's metrics)
    trials/              while the run goes: one file per finished trial, never rewritten
      grid.npz           time (S,) s and reference (S, 3), written before trial 1
      trial_000001.npz   trial 1: state (S, 3), input (S, 2), error (S, 3),
      ...                extra_<name> (S, ...) and metrics (its summary row as JSON text)
    trials.npz           at the end: every trial consolidated, axes (trial, sample,
                         channel): time (S,), reference (S, 3), state (K, S, 3),
                         input (K, S, 2), error (K, S, 3), extra_<name> (K, S, ...);
                         trials/ is removed once trials.npz is in place
    replay_trials/, replay_trials.npz   the same for the replays of protocol "both"
    recording.rrd, figures/             written by sim.recording and sim.figures

Cost: a finished trial costs one small uncompressed file written to a temporary name and
renamed into place, whatever the number of trials before it; summary.json is written twice
per run. Safety: every file appears under its final name only complete (write to
`<name>.tmp`, then `os.replace`), so a run killed at any moment leaves every finished trial
readable; `load_trials` and `load_summary` read such a run from trials/ exactly as they read
a finished one from trials.npz. Per-trial files are not fsynced: a killed or crashed process
loses nothing the kernel already holds; the final files are fsynced before the run reports
success. After a power cut the readers stop at the first unreadable trial file.

Readers: `load_summary(run_dir)` (the summary, with the per-trial metrics of a run that did
not finish) and `load_trials(run_dir)` (the arrays above, from whichever form is there).
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ilc.errors import JetracerError
from ilc.trial import TrialData

# Files and folders a run owns: cleared when a run directory is reused.
RUN_FILES = (
    "scenario.toml",
    "summary.json",
    "trials.npz",
    "replay_trials.npz",
    "recording.rrd",
)
RUN_FOLDERS = ("trials", "replay_trials", "figures")
STORES = ("trials", "replay_trials")  # the per-trial stores a run can have
TMP_SUFFIX = ".tmp"


# ---------------------------------------------------------------------------------------
# Writing


def json_ready(obj: Any) -> Any:
    """JSON-ready: numpy to Python, NaN to None."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, np.generic):
        return json_ready(obj.item())
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def atomic_write(
    path: Path, write: Callable[[Any], None], mode: str = "w", durable: bool = False
) -> None:
    """Write `path` through `write(fh)` into `<path>.tmp`, then rename it into place, so
    `path` is never seen half written; the temporary is removed if writing fails.
    durable=True also fsyncs the file (for the files a finished run reports)."""
    path = Path(path)
    tmp = path.with_name(path.name + TMP_SUFFIX)
    try:
        with open(tmp, mode) as fh:
            write(fh)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)


def prepare_out_dir(out: Path) -> None:
    """Create `out`, or clear the files of an earlier run in it; refuse other folders."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise JetracerError(f"output path {out} exists and is not a directory")
        entries = {p.name for p in out.iterdir()}
        if entries and "summary.json" not in entries:
            raise JetracerError(
                f"output directory {out} is not empty and holds no earlier run; "
                "choose another --out"
            )
        for name in RUN_FILES:
            (out / name).unlink(missing_ok=True)
            (out / (name + TMP_SUFFIX)).unlink(missing_ok=True)
        for name in RUN_FOLDERS:
            shutil.rmtree(out / name, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)


def _trial_arrays(trial: TrialData) -> dict[str, np.ndarray]:
    arrays = {"state": trial.state, "input": trial.input, "error": trial.error}
    for key, value in trial.extras.items():
        arrays[f"extra_{key}"] = value
    return arrays


class TrialStore:
    """The append-only per-trial store `<run_dir>/<name>/` (module docstring): trial k is
    `trial_<k:06d>.npz`, written once when the trial finishes."""

    def __init__(self, run_dir: Path, name: str = "trials") -> None:
        if name not in STORES:
            raise ValueError(f"unknown trial store {name!r}")
        self.run_dir = Path(run_dir)
        self.name = name
        self.folder = self.run_dir / name

    def start(self, time: np.ndarray, reference: np.ndarray) -> None:
        """Create the store with the run's grid (before its first trial)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write(
            self.folder / "grid.npz",
            lambda fh: np.savez(fh, time=time, reference=reference),
            mode="wb",
        )

    def append(self, k: int, trial: TrialData, metrics: dict) -> None:
        """Write trial k (1-based) with its metrics row; earlier trials are not touched."""
        arrays = _trial_arrays(trial)
        arrays["metrics"] = np.array(json.dumps(json_ready(metrics)))
        atomic_write(
            self.folder / f"trial_{k:06d}.npz", lambda fh: np.savez(fh, **arrays), mode="wb"
        )

    def consolidate(self) -> Path:
        """Write `<name>.npz` (all trials, the module docstring's axes) from the store, one
        array at a time so memory stays at one trial, then remove the store."""
        target = self.run_dir / f"{self.name}.npz"
        files = _trial_files(self.folder)
        keys = _common_keys(files)
        with np.load(self.folder / "grid.npz") as grid:
            time, reference = grid["time"], grid["reference"]

        def write(fh) -> None:
            with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
                _write_member(zf, "time", [time], stacked=False)
                _write_member(zf, "reference", [reference], stacked=False)
                for key in keys:
                    _write_member(zf, key, _iter_member(files, key), stacked=True, n=len(files))

        atomic_write(target, write, mode="wb", durable=True)
        shutil.rmtree(self.folder)
        return target


def _write_member(zf: zipfile.ZipFile, key: str, parts, stacked: bool, n: int = 1) -> None:
    """One `.npy` member of an npz, as np.savez writes it, from arrays streamed one by one
    (stacked along a new first axis when `stacked`)."""
    it = iter(parts)
    first = np.asarray(next(it))
    shape = (n, *first.shape) if stacked else first.shape
    header = {
        "descr": np.lib.format.dtype_to_descr(first.dtype),
        "fortran_order": False,
        "shape": shape,
    }
    with zf.open(key + ".npy", "w", force_zip64=True) as out:
        np.lib.format.write_array_header_1_0(out, header)
        out.write(np.ascontiguousarray(first).data)
        for part in it:
            a = np.asarray(part)
            if a.shape != first.shape or a.dtype != first.dtype:
                raise ValueError(f"{key}: trial arrays differ in shape or type")
            out.write(np.ascontiguousarray(a).data)


def _iter_member(files: list[Path], key: str) -> Iterator[np.ndarray]:
    for f in files:
        with np.load(f) as z:
            yield z[key]


def _common_keys(files: list[Path]) -> list[str]:
    """The array names of the stacked file: state, input, error and every extra of the
    first trial that all trials have (in the first trial's order)."""
    if not files:
        return []
    names = []
    for f in files:
        with np.load(f) as z:
            names.append([k for k in z.files if k != "metrics"])
    have = set(names[0]).intersection(*map(set, names[1:]))
    return [k for k in names[0] if k in have]


class RunWriter:
    """Writes one run directory as the run goes (module docstring).

    `header` is the part of summary.json that does not change during the run (computed
    once); `finish` adds the status, the per-trial metrics and the wall time.
    """

    def __init__(
        self,
        out: Path,
        header: dict,
        scenario_toml: str,
        time: np.ndarray,
        reference: np.ndarray,
        n_trials: int,
    ) -> None:
        self.out = Path(out)
        self.header = json_ready(header)
        self.metrics: list[dict] = []
        self._grid = (time, reference)
        prepare_out_dir(self.out)
        atomic_write(self.out / "scenario.toml", lambda fh: fh.write(scenario_toml))
        self.trials = TrialStore(self.out, "trials")
        self.trials.start(time, reference)
        self._write_summary(
            summarize(self.header, [], "running", f"0 of {n_trials} trials done", 0.0)
        )
        self._replay: TrialStore | None = None

    def append(self, k: int, trial: TrialData, metrics: dict) -> None:
        """Persist finished trial k and keep its metrics row for the final summary."""
        self.trials.append(k, trial, metrics)
        self.metrics.append(metrics)

    def replay_store(self) -> TrialStore:
        """The store of the replays (protocol "both"), created on first use."""
        if self._replay is None:
            self._replay = TrialStore(self.out, "replay_trials")
            self._replay.start(*self._grid)
        return self._replay

    def finish(self, status: str, reason: str, wall: float, extra: dict | None = None) -> dict:
        """Consolidate the trial stores into .npz files and write the final summary."""
        for store in (self.trials, self._replay):
            if store is not None and store.folder.is_dir():
                store.consolidate()
        summary = summarize(self.header, self.metrics, status, reason, wall, extra)
        self._write_summary(summary)
        return summary

    def _write_summary(self, summary: dict) -> None:
        atomic_write(
            self.out / "summary.json", lambda fh: json.dump(summary, fh, indent=1), durable=True
        )


def trials_to(metrics: list[dict], key: str, level: float) -> int | None:
    """First trial (1-based) whose `key` is at or below `level`, or None."""
    for m in metrics:
        v = m[key]
        if v is not None and np.isfinite(v) and v <= level:
            return int(m["trial"])
    return None


def trials_to_levels(metrics: list[dict]) -> dict[str, int | None]:
    """summary["trials_to"]: the first trial at each reported error level."""
    return {
        "rms_error_1e-2": trials_to(metrics, "rms_error", 1e-2),
        "rms_error_1e-3": trials_to(metrics, "rms_error", 1e-3),
        "rms_position_error_5cm": trials_to(metrics, "rms_position_error", 0.05),
        "rms_position_error_1cm": trials_to(metrics, "rms_position_error", 0.01),
    }


def summarize(
    header: dict,
    metrics: list[dict],
    status: str,
    reason: str,
    wall: float,
    extra: dict | None = None,
) -> dict:
    """summary.json: the run's constant header (protocol, scenario, run_id, plant, config,
    feasibility, gains, certificate, versions) with the status, trials_to, wall time and
    the per-trial metrics."""
    h = header
    return {
        "protocol": h["protocol"],
        "scenario": h["scenario"],
        "run_id": h["run_id"],
        "plant": h["plant"],
        "status": status,
        "status_reason": reason,
        "config": h["config"],
        "feasibility": h["feasibility"],
        "gains": h["gains"],
        "certificate": h["certificate"],
        "trials_to": trials_to_levels(metrics),
        "wall_time": json_ready(wall),
        "versions": h["versions"],
        "trials": json_ready(metrics),
        **json_ready(extra or {}),
    }


# ---------------------------------------------------------------------------------------
# Reading


def _trial_files(folder: Path) -> list[Path]:
    """trial_000001.npz, trial_000002.npz, ... up to the first one missing or unreadable
    (the readable prefix a kill leaves)."""
    files = []
    k = 1
    while True:
        f = folder / f"trial_{k:06d}.npz"
        if not f.is_file() or not _readable(f):
            return files
        files.append(f)
        k += 1


def _readable(f: Path) -> bool:
    try:
        with zipfile.ZipFile(f) as zf:
            return zf.testzip() is None
    except (OSError, zipfile.BadZipFile, EOFError):
        return False


def _store_metrics(folder: Path) -> list[dict]:
    out = []
    for f in _trial_files(folder):
        with np.load(f) as z:
            out.append(json.loads(str(z["metrics"])))
    return out


def load_summary(run_dir: Path) -> dict:
    """summary.json of a run directory. For a run that did not finish (status "running":
    killed or still going) the per-trial metrics and trials_to come from trials/."""
    run_dir = Path(run_dir)
    path = run_dir / "summary.json"
    if not path.is_file():
        raise JetracerError(f"{run_dir} is not a run directory (no summary.json)")
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise JetracerError(f"{path} is not valid JSON: {exc}") from None
    if summary.get("status") == "running" and (run_dir / "trials").is_dir():
        metrics = _store_metrics(run_dir / "trials")
        summary["trials"] = metrics
        summary["trials_to"] = trials_to_levels(metrics)
        summary["status_reason"] = (
            f"{len(metrics)} trials done; the run is still going or was stopped before the end"
        )
    return summary


def load_trials(run_dir: Path, name: str = "trials") -> dict[str, np.ndarray]:
    """The arrays of a run's trials (module docstring): time (S,), reference (S, 3),
    state (K, S, 3), input (K, S, 2), error (K, S, 3), extra_<name> (K, S, ...), from
    `<name>.npz` of a finished run or from the per-trial store of one that did not finish
    (its readable prefix). name: "trials" or "replay_trials"."""
    if name not in STORES:
        raise ValueError(f"unknown trial store {name!r}")
    run_dir = Path(run_dir)
    npz, folder = run_dir / f"{name}.npz", run_dir / name
    if npz.is_file():
        with np.load(npz) as z:
            return {k: z[k] for k in z.files}
    if not (folder / "grid.npz").is_file():
        raise JetracerError(f"{run_dir} holds no trials (no {name}.npz or {name}/)")
    with np.load(folder / "grid.npz") as grid:
        out = {"time": grid["time"], "reference": grid["reference"]}
    files = _trial_files(folder)
    if not files:
        raise JetracerError(f"{run_dir} holds no finished trial yet")
    for key in _common_keys(files):
        parts = _iter_member(files, key)
        first = next(parts)
        stacked = np.empty((len(files), *first.shape), first.dtype)
        stacked[0] = first
        for j, a in enumerate(parts, start=1):
            stacked[j] = a
        out[key] = stacked
    return out
