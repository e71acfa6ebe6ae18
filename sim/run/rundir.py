"""The run directory: every file a run writes, and the one way to read them back.

Layout (docs/run_directory.md says the same, with the reasons):

    scenario.toml        the keys that were set, the resolved values as comments (runs
                         again to the same result; sim.scenario.config.scenario_file)
    summary.json         written when the run starts (status "running", "trials": []) and
                         once more when it ends (final status, every trial's metrics)
    trials/              while the run goes: the append-only per-trial store
      grid.npz           time (S,) s and reference (S, 3), written before trial 1
      <key>.bin          one per array name (state, input, error, extra_<name>): the raw
                         bytes of every trial's array, trial after trial
      index.jsonl        one line per finished trial, written after its bytes: its number,
                         where each array lies (offset, shape, dtype, CRC-32) and its
                         metrics (its summary row)
    trials.npz           at the end: every trial consolidated, axes (trial, sample,
                         channel): time (S,), reference (S, 3), state (K, S, 3),
                         input (K, S, 2), error (K, S, 3), extra_<name> (K, S, ...);
                         trials/ is removed once trials.npz is in place
    replay_trials/, replay_trials.npz   the same for the replays of protocol "both"
    recording.rrd, figures/             written by sim.recording and sim.figures
    .jetracer-ilc.lock   while the run writes: flock'ed by it (RunLock), so a second run
                         into the same folder is refused; removed when the run ends (a
                         killed run's is stale and harmless: the kernel dropped its lock)

Cost: a finished trial costs one unbuffered write per array and one index line, whatever
the number of trials before it; summary.json is written twice per run. Safety: a trial is
committed by its index line, written only after its bytes, so a run killed at any moment
leaves every finished trial readable and at most an uncommitted tail; whole files
(grid.npz, trials.npz, summary.json, scenario.toml) appear under their final name only
complete (written to `<name>.tmp`, then `os.replace`). The readers check every trial's
bytes against its CRC-32 and stop at the first that is short or differs, which is all a
power cut can leave, since nothing is fsynced per trial (a killed or crashed process loses
nothing the kernel already holds); the final files are fsynced.

Readers: `load_summary(run_dir)` (the summary, with the per-trial metrics of a run that did
not finish) and `load_trials(run_dir)` (the arrays above, from whichever form is there):
the same arrays for a finished run and, as far as it got, for a killed one.
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import re
import shutil
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ilc.errors import JetracerError
from ilc.trial import TrialData

# The files and folders a run writes (a reused run directory is emptied whole: prepare_out_dir).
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
# Held (flock) by the one run that writes the directory; the kernel drops it when that
# process ends, however it ends, so a killed run leaves no stale lock.
LOCK_FILE = ".jetracer-ilc.lock"
# zlib level of the consolidated .npz: level 1 packs these float arrays to within 2 % of
# level 6 (np.savez_compressed) at about half the time.
COMPRESSION = 1
# An array whose last trial level 1 packs to more than this fraction of its bytes is
# stored uncompressed: MuJoCo channels are float noise (level 1 saves 4-17 % of their
# bytes for most of the consolidation's time: ~2 ms a trial of a 466-sample car run);
# flags and sectors pack to 1-2 %, the kinematic plant's smooth error to ~72 %, and stay
# compressed. The last trial, not the first: trial 1 often plays a constant input that
# packs to almost nothing while every learned trial after it does not.
STORE_ABOVE = 0.8
# bytes, the most the consolidation copies at once (8 MiB raised the peak memory of a
# 1000-trial kinematic run by 11 %; 1 MiB still takes a 20-trial car run's key in one go)
COPY_CHUNK = 1 << 20


# ---------------------------------------------------------------------------------------
# Writing


def json_ready(obj: Any) -> Any:
    """JSON-ready: numpy to Python, NaN to None."""
    kind = type(obj)
    if kind is float:  # the common case first (a trial's metrics are mostly floats)
        return obj if math.isfinite(obj) else None
    if kind is str or kind is int or kind is bool or obj is None:
        return obj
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


def is_run_dir(path: Path) -> bool:
    """Whether `path` holds a run (finished, running or killed): its summary.json or its
    scenario.toml (the first file a run writes)."""
    path = Path(path)
    return (path / "summary.json").is_file() or (path / "scenario.toml").is_file()


def check_writable(out: Path, what: str = "--out") -> Path:
    """Refuse an output folder that cannot be one before any computation: a file, a path
    under a file, or a place this process cannot write (read-only, no permission)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise JetracerError(f"{what} {out} exists and is not a directory; choose another")
    probe = out
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise JetracerError(f"{what} {out}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise JetracerError(f"{what} {out}: cannot write into {probe} (read-only or no permission)")
    return out


def _in_use(out: Path, fd: int) -> JetracerError:
    """The refusal of a folder whose lock another run holds; fd is open on the lock file,
    which names the holder's pid."""
    pid = os.read(fd, 32).decode(errors="replace").strip() or "?"
    return JetracerError(
        f"output directory {out} is in use by another run (pid {pid}); wait for it to end "
        "or choose another --out"
    )


class RunLock:
    """Exclusive ownership of a run directory: `<out>/.jetracer-ilc.lock`, flock'ed while the
    run writes. Acquiring it creates `out` (the first write, so an unwritable or read-only
    place fails here, before any computation writes) and refuses a directory another run
    holds, with one line."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.path = self.out / LOCK_FILE
        self._fd: int | None = None
        self._created = False

    def acquire(self) -> RunLock:
        out = self.out
        if out.exists() and not out.is_dir():
            raise JetracerError(f"output path {out} exists and is not a directory; choose --out")
        try:
            if not out.exists():
                out.mkdir(parents=True)
                self._created = True
            while True:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    error = _in_use(out, fd)
                    os.close(fd)
                    raise error from None
                # the holder before us may have removed the file after we opened it
                if os.path.exists(self.path) and os.stat(self.path).st_ino == os.fstat(fd).st_ino:
                    break
                os.close(fd)
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError as exc:
            self._undo()
            raise JetracerError(
                f"cannot write into output directory {out}: {exc.strerror or exc}; choose "
                "another --out"
            ) from None
        self._fd = fd
        return self

    def release(self) -> None:
        """Drop the lock and its file (idempotent)."""
        if self._fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self._fd)  # closing drops the flock
        self._fd = None
        if self._created:  # a folder this run made and wrote nothing into
            try:
                self.out.rmdir()
            except OSError:
                pass

    def _undo(self) -> None:
        if self._created:
            try:
                self.path.unlink(missing_ok=True)
                self.out.rmdir()
            except OSError:
                pass


def _refuse_if_locked(out: Path) -> None:
    """One line if another process holds `out`'s lock (a probe: taken and dropped at once)."""
    try:
        fd = os.open(out / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return  # no lock file (or unreadable): RunLock.acquire decides later
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _in_use(out, fd) from None
    finally:
        os.close(fd)  # closing drops the probe's lock


def check_out_dir(out: Path, force: bool = False, *, lock_held: bool = False) -> None:
    """Refuse an output folder a run may not write into, before any work is done: a folder
    another run holds (unless `lock_held`: this run holds it), an existing earlier run
    without `force` (never overwritten silently), a non-empty folder that holds no run
    (never cleared, even with force), a path that is not a folder."""
    out = Path(out)
    if not out.exists() and not out.is_symlink():
        check_writable(out)  # under a file, read-only, no permission
        return
    if not out.is_dir() or out.is_symlink():
        raise JetracerError(f"output path {out} exists and is not a directory")
    if not lock_held:
        _refuse_if_locked(out)  # a live run's folder is refused as such, --force or not
    if not any(p.name != LOCK_FILE for p in out.iterdir()):
        return
    if not is_run_dir(out):
        raise JetracerError(
            f"output directory {out} is not empty and holds no earlier run; choose another --out"
        )
    if not force:
        raise JetracerError(
            f"run directory {out} holds an earlier run; pass --force to replace it "
            "(everything in it is removed), or --out for a new one"
        )


def prepare_out_dir(out: Path, force: bool = False) -> None:
    """Create `out`; with `force`, first empty an earlier run's folder of everything in it
    (files the new run does not write, such as an exported schedule.csv, must not be left
    beside its files). Called by RunWriter with this run's lock held; refusals as
    check_out_dir."""
    out = Path(out)
    check_out_dir(out, force, lock_held=True)
    if out.is_dir():
        for entry in out.iterdir():
            if entry.name == LOCK_FILE:
                continue  # held by this run (RunWriter locks before it prepares)
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()  # a link is removed, never followed
    out.mkdir(parents=True, exist_ok=True)


def _trial_arrays(trial: TrialData) -> dict[str, np.ndarray]:
    arrays = {"state": trial.state, "input": trial.input, "error": trial.error}
    for key, value in trial.extras.items():
        arrays[f"extra_{key}"] = value
    return arrays


_KEY = re.compile(r"[A-Za-z0-9_]+")


class _Slot(NamedTuple):
    """Where one array of one trial lies in `<key>.bin`: byte offset, shape, numpy dtype
    string, CRC-32 of its bytes. (A named tuple: a trial makes one per array.)"""

    offset: int
    shape: tuple[int, ...]
    dtype: str
    crc32: int

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * np.dtype(self.dtype).itemsize


@dataclass(frozen=True)
class _Committed:
    """One finished trial as its index line records it."""

    trial: int
    slots: dict[str, _Slot]
    metrics: dict


class TrialStore:
    """The append-only per-trial store `<run_dir>/<name>/` (module docstring and
    docs/run_directory.md): each array name has its own `<key>.bin`, every finished trial
    appends its bytes there and then one line to `index.jsonl`; nothing written is ever
    rewritten."""

    def __init__(self, run_dir: Path, name: str = "trials") -> None:
        if name not in STORES:
            raise ValueError(f"unknown trial store {name!r}")
        self.run_dir = Path(run_dir)
        self.name = name
        self.folder = self.run_dir / name
        self._files: dict[str, Any] = {}
        self._size: dict[str, int] = {}
        self._index: Any = None
        self._written: list[_Committed] = []  # what this writer committed (no metrics)

    def start(self, time: np.ndarray, reference: np.ndarray) -> None:
        """Create the store with the run's grid (before its first trial)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write(
            self.folder / "grid.npz",
            lambda fh: np.savez(fh, time=time, reference=reference),
            mode="wb",
        )
        # Unbuffered: every write is in the kernel when it returns, so what the index
        # line commits is there whatever happens to this process afterwards.
        self._index = open(self.folder / "index.jsonl", "ab", buffering=0)  # noqa: SIM115

    def append(self, k: int, trial: TrialData, metrics: dict) -> None:
        """Append trial k (1-based) with its metrics row: its arrays first, then its index
        line, which commits it. Cost is one write per array, whatever k is."""
        slots: dict[str, _Slot] = {}
        arrays: dict[str, dict] = {}
        files, size = self._files, self._size
        for key, value in _trial_arrays(trial).items():
            fh = files.get(key)
            if fh is None:  # a key's first trial: checked and its file opened once
                if not _KEY.fullmatch(key):
                    raise ValueError(f"array name {key!r} is not a plain identifier")
                fh = files[key] = open(self.folder / f"{key}.bin", "ab", buffering=0)  # noqa: SIM115
                size[key] = 0
            a = np.ascontiguousarray(value)
            data = memoryview(a).cast("B")
            written = fh.write(data)
            if written != data.nbytes:  # a raw file may take fewer bytes than asked
                _write_all(fh, data[written:])
            crc, offset, dtype = zlib.crc32(data), size[key], a.dtype.str
            slots[key] = _Slot(offset, a.shape, dtype, crc)
            arrays[key] = {"offset": offset, "shape": list(a.shape), "dtype": dtype, "crc32": crc}
            size[key] = offset + data.nbytes
        line = json.dumps({"trial": k, "arrays": arrays, "metrics": json_ready(metrics)})
        _write_all(self._index, (line + "\n").encode())
        self._written.append(_Committed(k, slots, {}))

    def close(self) -> None:
        for fh in self._files.values():
            fh.close()
        self._files.clear()
        if self._index is not None:
            self._index.close()
            self._index = None

    def consolidate(self) -> Path:
        """Write `<name>.npz` (every committed trial, the module docstring's axes), one
        array at a time so memory stays small, then remove the store."""
        self.close()
        target = self.run_dir / f"{self.name}.npz"
        # This writer's own record of what it committed; read back from disk (checked
        # against the CRCs) when another process consolidates a store.
        committed = self._written or _committed(self.folder)
        with open(self.folder / "grid.npz", "rb") as fh, np.load(fh) as grid:
            time, reference = grid["time"], grid["reference"]

        def write(fh) -> None:
            with zipfile.ZipFile(
                fh, "w", zipfile.ZIP_DEFLATED, allowZip64=True, compresslevel=COMPRESSION
            ) as zf:
                for key, a in (("time", time), ("reference", reference)):
                    with zf.open(key + ".npy", "w", force_zip64=True) as out:
                        np.lib.format.write_array(out, a, allow_pickle=False)
                for key in _common_keys(committed):
                    _write_stacked(zf, self.folder, key, [c.slots[key] for c in committed])

        atomic_write(target, write, mode="wb", durable=True)
        shutil.rmtree(self.folder)
        return target


def _write_all(fh, data) -> None:
    """Write every byte (a raw file may take fewer than asked)."""
    view = memoryview(data).cast("B")
    while view.nbytes:
        view = view[fh.write(view) :]


def _write_stacked(zf: zipfile.ZipFile, folder: Path, key: str, slots: list[_Slot]) -> None:
    """The `.npy` member `key` of an npz, as np.savez writes it, holding the trials' arrays
    stacked along a new first axis, copied from `<key>.bin` one trial at a time."""
    first = slots[0]
    header = {
        "descr": np.lib.format.dtype_to_descr(np.dtype(first.dtype)),
        "fortran_order": False,
        "shape": (len(slots), *first.shape),
    }
    with open(folder / f"{key}.bin", "rb") as src:
        src.seek(slots[-1].offset)
        probe = src.read(slots[-1].nbytes)
        packs = len(zlib.compress(probe, COMPRESSION)) <= STORE_ABOVE * max(len(probe), 1)
        # a member opened by name takes the archive's method and level
        zf.compression = zipfile.ZIP_DEFLATED if packs else zipfile.ZIP_STORED
        zf.compresslevel = COMPRESSION if packs else None
        with zf.open(key + ".npy", "w", force_zip64=True) as out:
            np.lib.format.write_array_header_1_0(out, header)
            # the writer appends a key's trials one after the other: contiguous slots are
            # copied in one read and one write, up to COPY_CHUNK bytes at a time
            start, size = first.offset, 0
            for slot in slots:
                n = slot.nbytes
                if slot.offset != start + size or size + n > COPY_CHUNK:
                    src.seek(start)
                    out.write(src.read(size))
                    start, size = slot.offset, 0
                size += n
            src.seek(start)
            out.write(src.read(size))


def _common_keys(committed: list[_Committed]) -> list[str]:
    """The array names of the stacked file: state, input, error and every extra of the
    first trial that all trials have with the first trial's shape (first trial's order)."""
    if not committed:
        return []
    first = committed[0].slots
    return [
        key
        for key, slot in first.items()
        if all(
            key in c.slots and (c.slots[key].shape, c.slots[key].dtype) == (slot.shape, slot.dtype)
            for c in committed
        )
    ]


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
        force: bool = False,
    ) -> None:
        self.out = Path(out)
        self.header = json_ready(header)
        self.metrics: list[dict] = []
        self._grid = (time, reference)
        self._replay: TrialStore | None = None
        self.lock = RunLock(self.out).acquire()
        try:
            prepare_out_dir(self.out, force)
            atomic_write(self.out / "scenario.toml", lambda fh: fh.write(scenario_toml))
            self.trials = TrialStore(self.out, "trials")
            self.trials.start(time, reference)
            self._write_summary(
                summarize(self.header, [], "running", f"0 of {n_trials} trials done", 0.0)
            )
        except BaseException:
            self.lock.release()
            raise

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
        self.close()  # the run is over: the directory is free
        return summary

    def close(self) -> None:
        """Release the directory (after `finish`, or after a failure that ends the run)."""
        for store in (getattr(self, "trials", None), self._replay):
            if store is not None:
                store.close()
        self.lock.release()

    def _write_summary(self, summary: dict) -> None:
        atomic_write(
            self.out / "summary.json", lambda fh: json.dump(summary, fh, indent=1), durable=True
        )


def trials_to(metrics: list[dict], key: str, level: float) -> int | None:
    """First trial (1-based) whose `key` is at or below `level`, or None."""
    for m in metrics:
        v = m.get(key)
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
        "rms_position_error_path_1cm": trials_to(metrics, "rms_position_error_path", 0.01),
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


def _committed(folder: Path) -> list[_Committed]:
    """The finished trials 1, 2, ... of a store, up to the first one whose index line is
    incomplete or whose bytes are missing or differ from their CRC-32 (the readable prefix
    a kill or a power cut leaves)."""
    try:
        raw = (folder / "index.jsonl").read_bytes()
    except FileNotFoundError:
        return []
    out: list[_Committed] = []
    handles: dict[str, Any] = {}
    try:
        for line in raw.split(b"\n")[:-1]:  # the last piece has no newline: not committed
            try:
                rec = json.loads(line)
                slots = {
                    key: _Slot(
                        int(v["offset"]), tuple(v["shape"]), str(v["dtype"]), int(v["crc32"])
                    )
                    for key, v in rec["arrays"].items()
                }
            except (ValueError, KeyError, TypeError):
                break
            if rec.get("trial") != len(out) + 1 or not all(_KEY.fullmatch(k) for k in slots):
                break
            if not all(_intact(folder, handles, key, slot) for key, slot in slots.items()):
                break
            out.append(_Committed(rec["trial"], slots, rec["metrics"]))
    finally:
        for fh in handles.values():
            fh.close()
    return out


def _intact(folder: Path, handles: dict, key: str, slot: _Slot) -> bool:
    fh = handles.get(key)
    if fh is None:
        try:
            fh = handles[key] = open(folder / f"{key}.bin", "rb")  # noqa: SIM115
        except FileNotFoundError:
            return False
    fh.seek(slot.offset)
    data = fh.read(slot.nbytes)
    return len(data) == slot.nbytes and zlib.crc32(data) == slot.crc32


#: what summary.json must hold for the readers (compare, export, learn) to use it
_SUMMARY_KEYS = {"status": str, "plant": str, "config": dict, "trials": list, "trials_to": dict}
_METRIC_KEYS = ("trial", "rms_error", "rms_position_error")


def load_summary(run_dir: Path) -> dict:
    """summary.json of a run directory, checked to be one (a one-line JetracerError for a
    missing, empty, truncated, non-UTF-8 or foreign file). For a run that did not finish
    (status "running": killed or still going) the per-trial metrics and trials_to come
    from trials/."""
    run_dir = Path(run_dir)
    path = run_dir / "summary.json"
    if not path.is_file():
        raise JetracerError(f"{run_dir} is not a run directory (no summary.json)")
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise JetracerError(f"{path} is not valid JSON: {exc}") from None
    except UnicodeDecodeError:
        raise JetracerError(f"{path} is not a UTF-8 text file") from None
    _check_summary(summary, path)
    if summary.get("status") == "running" and (run_dir / "trials").is_dir():
        metrics = [c.metrics for c in _committed(run_dir / "trials")]
        summary["trials"] = metrics
        summary["trials_to"] = trials_to_levels(metrics)
        summary["status_reason"] = (
            f"{len(metrics)} trials done; the run is still going or was stopped before the end"
        )
    return summary


def _check_summary(summary: Any, path: Path) -> None:
    def bad(what: str) -> JetracerError:
        return JetracerError(f"{path} is not a jetracer-ilc run summary ({what})")

    if not isinstance(summary, dict):
        raise bad("not a JSON object")
    for key, kind in _SUMMARY_KEYS.items():
        if not isinstance(summary.get(key), kind):
            raise bad(f"no {kind.__name__} '{key}'")
    for section in ("ilc", "vehicle"):  # the readers of these check their keys
        if not isinstance(summary["config"].get(section, {}), dict):
            raise bad(f"config.{section} is not a table")
    for i, m in enumerate(summary["trials"]):
        if not isinstance(m, dict) or any(k not in m for k in _METRIC_KEYS):
            raise bad(f"trials[{i}] lacks {', '.join(_METRIC_KEYS)}")
        for k in _METRIC_KEYS[1:]:
            if m[k] is not None and not isinstance(m[k], int | float):
                raise bad(f"trials[{i}].{k} is not a number")


#: the arrays every trials file holds: name -> dimensions (trial axis first where stacked)
_TRIAL_ARRAYS = {"time": 1, "reference": 2, "state": 3, "input": 3, "error": 3}
# what np.load and reading a damaged or foreign .npz raise
_NPZ_ERRORS = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile)


def _check_trials(arrays: dict[str, np.ndarray], where: Path) -> dict[str, np.ndarray]:
    for key, ndim in _TRIAL_ARRAYS.items():
        a = arrays.get(key)
        if a is None or a.ndim != ndim or not np.issubdtype(a.dtype, np.floating):
            raise JetracerError(
                f"{where} is not a jetracer-ilc trials file ('{key}' missing or misshapen)"
            )
    n = len(arrays["time"])
    for key in ("state", "input", "error"):
        if arrays[key].shape[1] != n or arrays[key].shape[0] != arrays["state"].shape[0]:
            raise JetracerError(f"{where}: '{key}' does not match the time grid of {n} samples")
    for key, a in arrays.items():  # the plant's extras (export and identify read them)
        real = any(np.issubdtype(a.dtype, t) for t in (np.floating, np.integer, np.bool_))
        if key.startswith("extra_") and (not real or a.shape[:2] != arrays["state"].shape[:2]):
            raise JetracerError(f"{where}: '{key}' is not an array of numbers per trial sample")
    return arrays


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
        try:
            # np.load leaves its own handle open when the zip is damaged: pass ours.
            with open(npz, "rb") as fh, np.load(fh) as z:
                arrays = {k: z[k] for k in z.files}
        except _NPZ_ERRORS as exc:
            raise JetracerError(f"{npz} is damaged or not a trials file: {exc}") from None
        return _check_trials(arrays, npz)
    if not (folder / "grid.npz").is_file():
        raise JetracerError(f"{run_dir} holds no trials (no {name}.npz or {name}/)")
    try:
        with open(folder / "grid.npz", "rb") as fh, np.load(fh) as grid:
            out = {"time": grid["time"], "reference": grid["reference"]}
    except _NPZ_ERRORS as exc:
        raise JetracerError(f"{folder / 'grid.npz'} is damaged: {exc}") from None
    committed = _committed(folder)
    if not committed:
        raise JetracerError(f"{run_dir} holds no finished trial yet")
    for key in _common_keys(committed):
        slots = [c.slots[key] for c in committed]
        first = slots[0]
        stacked = np.empty((len(slots), *first.shape), np.dtype(first.dtype))
        flat = stacked.reshape(len(slots), -1).view(np.uint8)
        with open(folder / f"{key}.bin", "rb") as fh:
            for j, slot in enumerate(slots):
                fh.seek(slot.offset)
                fh.readinto(flat[j])
        out[key] = stacked
    return _check_trials(out, folder)
