"""Running a sweep: one task per run, submitted to a futures executor, rows as they finish.

One execution path for both backends: `run_sweep` submits `run_one(spec, ...)` for every
run without a row, takes results as they complete (`as_completed`), writes each row
atomically and goes on when a task raises (a failed row with the error as its reason).
- `LocalPool`: concurrent.futures.ProcessPoolExecutor on this machine's cores, "spawn"
  start method (no fork of a process that holds MuJoCo or BLAS threads).
- `DaskBackend`: a dask.distributed Client (client.submit, distributed.as_completed) on a
  scheduler address, e.g. a dask-jobqueue SLURMCluster's, or on a LocalCluster it starts.
Workers write run directories under the sweep directory, so on a cluster it must be on a
file system every worker sees; rows are written by the submitting process only.

Layout of a sweep directory:

    sweep.toml       the sweep file as given
    plan.json        every run: index, id, swept values (written before any task)
    rows/<id>.json   one row per finished run (sim/sweeps/sweep_table.py)
    runs/<id>/       the run directory of each run (sim/run/runner.py), no recording or figures
                     unless asked
    results.parquet, results.csv, report.md, figures/*.png   rebuilt at the end
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing
import os
import re
import shutil
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TextIO

from ilc.errors import JetracerError
from sim.sweeps.sweep import RunSpec, Sweep
from sim.sweeps.sweep_table import (
    atomic_write_text,
    build_table,
    failed_row,
    heatmap_cells,
    read_rows,
    report_markdown,
    row_from_summary,
    write_row,
    write_table,
)

# Single-threaded BLAS / OpenMP in every worker: one run per core, no oversubscription.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


# -- the task ------------------------------------------------------------------------------


def run_one(spec: RunSpec, run_dir: str, recording: bool = False, figures: bool = False) -> dict:
    """Run one scenario (sim.run.runner.prepare + execute) into `run_dir` and return its row.

    Runs in a worker process. A leftover directory of an unfinished earlier attempt is
    removed first. Errors propagate: the submitting process turns them into failed rows.
    """
    from sim.run.runner import execute, prepare

    t0 = time.perf_counter()
    out = Path(run_dir)
    if out.exists():
        shutil.rmtree(out)
    if figures:  # a sweep's worker draws its figures itself: the cores are the sweep's
        import sim.figures  # noqa: F401  (loaded: sim.run.runner then starts no figure workers)
    prep = prepare(spec.scenario)  # the design through sim.run.design_cache: solved once a sweep
    summary = execute(prep, out, recording=recording, figures=figures, progress=None)
    row = row_from_summary(spec, summary, time.perf_counter() - t0)
    # how the run got its design (sim.run.design_cache: cached | solved | uncached), not a result
    row["design"] = prep.design_cache.status if prep.design_cache is not None else None
    return row


def noop(x: Any = None) -> Any:
    """A task that does nothing: for measuring an executor's overhead per task."""
    return x


# -- backends -------------------------------------------------------------------------------


class Backend(Protocol):
    """What run_sweep needs of an executor (concurrent.futures' and Dask's futures API)."""

    name: str

    def slots(self) -> int:
        """How many tasks can run at once (worker processes x threads)."""
        ...

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any: ...

    def as_completed(self, futures: Sequence[Any]) -> Iterator[Any]: ...

    def outcome(self, future: Any) -> tuple[str, Any]:
        """("ok", result) | ("raised", exception of the task) | ("lost", why): lost means
        the task did not run to an outcome (pool broken, scheduler gone, cancelled)."""
        ...

    def cancel(self, futures: Iterable[Any]) -> None: ...

    def close(self) -> None: ...


def _watch_parent(ppid: int) -> None:
    """Worker initializer: exit when the submitting process is gone (a killed sweep must not
    leave workers writing into run directories a resumed sweep is about to reuse)."""

    def watch() -> None:
        while True:
            if os.getppid() != ppid:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True).start()


def _set_worker_env() -> None:
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)


class LocalPool:
    """N worker processes on this machine (ProcessPoolExecutor, spawn start method)."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise JetracerError(f"--workers must be >= 1, got {workers}")
        _set_worker_env()  # spawned children inherit the environment
        self.workers = workers
        self.name = f"local pool, {workers} processes"
        self._pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_watch_parent,
            initargs=(os.getpid(),),
        )

    def slots(self) -> int:
        return self.workers

    def submit(self, fn: Callable[..., Any], *args: Any) -> cf.Future:
        return self._pool.submit(fn, *args)

    def as_completed(self, futures: Sequence[cf.Future]) -> Iterator[cf.Future]:
        return cf.as_completed(futures)

    def outcome(self, future: cf.Future) -> tuple[str, Any]:
        try:
            return "ok", future.result()
        except (cf.BrokenExecutor, cf.CancelledError) as exc:
            return "lost", f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # the task's own error: a failed row
            return "raised", exc

    def cancel(self, futures: Iterable[cf.Future]) -> None:
        for f in futures:
            f.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend:
    """A dask.distributed Client on `address` ("tcp://host:port", a scheduler file path
    ending in .json), or on a LocalCluster of N single-threaded worker processes it starts
    and stops for "local:N"."""

    def __init__(self, address: str) -> None:
        try:
            import distributed
        except ImportError:
            raise JetracerError(
                "--scheduler needs dask.distributed: pip install 'dask[distributed]'"
            ) from None
        self._distributed = distributed
        self._cluster = None
        if address.startswith("local:"):
            n = address.removeprefix("local:")
            if not n.isdigit() or int(n) < 1:
                raise JetracerError(f"--scheduler local:N needs N >= 1 workers, got '{address}'")
            _set_worker_env()
            self._cluster = distributed.LocalCluster(
                n_workers=int(n),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=50,  # logging.CRITICAL: a task error is in its row already
            )
            self.client = distributed.Client(self._cluster)
            self.name = f"dask LocalCluster, {n} worker processes"
        else:
            if address.endswith(".json"):
                if not Path(address).is_file():
                    raise JetracerError(f"--scheduler: scheduler file {address} not found")
            elif not re.fullmatch(r"(tcp|tls|inproc|ucx|ws|wss)://[^\s/]+", address):
                raise JetracerError(
                    f"--scheduler {address!r} is not a Dask scheduler: give tcp://HOST:PORT, "
                    "a scheduler file (.json) or local:N"
                )
            try:
                if address.endswith(".json"):
                    self.client = distributed.Client(scheduler_file=address, timeout=30)
                else:
                    self.client = distributed.Client(address, timeout=30)
            except (OSError, TimeoutError, ValueError) as exc:
                raise JetracerError(
                    f"cannot reach the Dask scheduler at {address}: {exc}"
                ) from None
            self.name = f"dask scheduler {address}"

    def slots(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(fn, *args, pure=False)

    def as_completed(self, futures: Sequence[Any]) -> Iterator[Any]:
        return iter(self._distributed.as_completed(futures))

    def outcome(self, future: Any) -> tuple[str, Any]:
        if future.status == "cancelled":
            return "lost", "cancelled (scheduler or worker gone)"
        if future.status == "error":
            return "raised", future.exception()
        try:
            return "ok", future.result()
        except Exception as exc:  # the task's own error: a failed row
            return "raised", exc

    def cancel(self, futures: Iterable[Any]) -> None:
        self.client.cancel(list(futures))

    def close(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_backend(workers: int | None = None, scheduler: str | None = None) -> Backend:
    """The local pool (default: every core this process may use) or a Dask client."""
    if scheduler is not None:
        return DaskBackend(scheduler)
    return LocalPool(workers if workers is not None else len(os.sched_getaffinity(0)))


# -- progress -------------------------------------------------------------------------------


class Progress:
    """done / failed / running / queued and an ETA on one line of stderr: rewritten in place
    (and every second) on a terminal, one line per finished run otherwise."""

    def __init__(self, total: int, skipped: int, slots: int, stream: TextIO = sys.stderr):
        self.total, self.skipped, self.slots, self.stream = total, skipped, slots, stream
        self.done = self.failed = self.lost = 0
        self.t0 = time.perf_counter()
        self.tty = stream.isatty()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        if self.tty:
            threading.Thread(target=self._tick, daemon=True).start()

    def _tick(self) -> None:
        while not self._stop.wait(1.0):
            self.show()

    def line(self) -> str:
        todo = self.total - self.skipped
        finished = self.done + self.failed + self.lost
        left = todo - finished
        running = min(left, self.slots)
        elapsed = time.perf_counter() - self.t0
        eta = f"{_hms(elapsed / finished * left)}" if finished else "?"
        prior = f" (+{self.skipped} resumed)" if self.skipped else ""
        lost = f", {self.lost} lost" if self.lost else ""
        return (
            f"sweep: {self.done + self.failed}/{todo} done{prior}, {self.failed} failed{lost}, "
            f"{running} running, {left - running} queued, elapsed {_hms(elapsed)}, ETA {eta}"
        )

    def show(self, note: str = "") -> None:
        with self._lock:
            if self.tty:
                self.stream.write("\r" + self.line() + "\x1b[K")
            else:
                self.stream.write(self.line() + (f"  [{note}]" if note else "") + "\n")
            self.stream.flush()

    def close(self) -> None:
        self._stop.set()
        if self.tty:
            with self._lock:
                self.stream.write("\n")
                self.stream.flush()


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    return (
        f"{s // 3600}h{s % 3600 // 60:02d}m{s % 60:02d}s"
        if s >= 3600
        else f"{s // 60}m{s % 60:02d}s"
    )


# -- the sweep ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did: runs in the plan, rows now present, runs run / skipped / failed
    this time, runs lost (no outcome), the table and report paths and the elapsed time (s).
    designs_solved: runs of this time that solved their design (the others read it from
    sim.run.design_cache, or have none)."""

    out: Path
    planned: int
    rows: int
    ran: int
    skipped: int
    failed: int
    lost: int
    table: Path
    report: Path
    elapsed: float
    designs_solved: int = 0


def _plan_json(sweep: Sweep, runs: Sequence[RunSpec]) -> dict[str, Any]:
    return {
        "name": sweep.name,
        "base": sweep.base,
        "keys": list(sweep.keys),
        "runs": [{"index": r.index, "id": r.run_id, "params": dict(r.params)} for r in runs],
    }


def check_sweep_dir(out: Path, sweep: Sweep, runs: Sequence[RunSpec], resume: bool) -> None:
    """Refuse (JetracerError) a non-empty directory without resume, and a directory of
    another sweep or plan with it. Writes nothing."""
    plan = _plan_json(sweep, runs)
    plan_path = out / "plan.json"
    from sim.run.rundir import check_writable

    check_writable(out, "sweep output")
    if out.exists() and any(out.iterdir()):
        if not resume:
            raise JetracerError(
                f"sweep directory {out} is not empty; pass --resume to finish that sweep, "
                "or choose another --out"
            )
        if not plan_path.is_file():
            raise JetracerError(f"{out} holds no plan.json: not a sweep directory to resume")
        try:
            old = json.loads(plan_path.read_text())
            old_ids = [r["id"] for r in old.get("runs", [])]
        except (ValueError, AttributeError, KeyError, TypeError):
            raise JetracerError(f"{plan_path} is damaged; choose another --out") from None
        if old_ids != [r["id"] for r in plan["runs"]]:
            raise JetracerError(
                f"{out} holds a different sweep (its runs differ from this file's); "
                "choose another --out to run this one"
            )


def prepare_sweep_dir(out: Path, sweep: Sweep, runs: Sequence[RunSpec], resume: bool) -> None:
    """Check the directory (check_sweep_dir), then create it with sweep.toml and plan.json."""
    check_sweep_dir(out, sweep, runs, resume)
    (out / "rows").mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    if sweep.text:
        atomic_write_text(out / "sweep.toml", sweep.text)
    atomic_write_text(out / "plan.json", json.dumps(_plan_json(sweep, runs), indent=1) + "\n")


def _reason(exc: BaseException) -> str:
    if isinstance(exc, JetracerError):
        return str(exc)
    text = str(exc).strip().splitlines()
    return f"task raised {type(exc).__name__}" + (f": {text[0]}" if text else "")


def run_sweep(
    sweep: Sweep,
    runs: Sequence[RunSpec],
    out: Path,
    backend: Backend,
    *,
    resume: bool = False,
    recording: bool = False,
    figures: bool = False,
    progress: bool = True,
    stream: TextIO = sys.stderr,
    task: Callable[..., dict] = run_one,
) -> SweepResult:
    """Run every run of the plan that has no row yet (all of them unless `resume`), write
    rows as they finish, then the table, figures and report. `task(spec, run_dir,
    recording, figures) -> row` must be importable by the workers (a module-level function).
    On KeyboardInterrupt the queued tasks are cancelled; finished rows are kept."""
    t0 = time.perf_counter()
    prepare_sweep_dir(out, sweep, runs, resume)
    rows_dir = out / "rows"
    done_ids = {p.stem for p in rows_dir.glob("*.json")}
    todo = [r for r in runs if r.run_id not in done_ids]
    skipped = len(runs) - len(todo)
    bar = Progress(len(runs), skipped, backend.slots(), stream) if progress else None
    if bar is not None and skipped:
        stream.write(f"sweep: {skipped} runs already have rows; running the other {len(todo)}\n")
    futures = {}
    for spec in todo:
        run_dir = str((out / "runs" / spec.run_id).resolve())
        futures[backend.submit(task, spec, run_dir, recording, figures)] = spec
    failed = lost = solved = 0
    try:
        for future in backend.as_completed(list(futures)):
            spec = futures.pop(future)
            kind, value = backend.outcome(future)
            if kind == "lost":
                lost += 1
                if bar is not None:
                    bar.lost += 1
                    bar.show(f"run {spec.run_id} lost: {value}")
                continue
            if kind == "raised":
                row = failed_row(spec, _reason(value))
            else:
                row = value
            write_row(rows_dir, row)
            solved += row.get("design") in ("solved", "uncached")
            if row["status"] == "failed":
                failed += 1
            if bar is not None:
                if row["status"] == "failed":
                    bar.failed += 1
                else:
                    bar.done += 1
                bar.show(f"{spec.run_id} {row['status']}")
    except KeyboardInterrupt:
        backend.cancel(list(futures))
        raise
    finally:
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - t0
    table_path, report_path = finish_sweep(sweep, runs, out, elapsed if todo else None)
    return SweepResult(
        out=out,
        planned=len(runs),
        rows=len(read_rows(rows_dir, runs)),
        ran=len(todo) - lost,
        skipped=skipped,
        failed=failed,
        lost=lost,
        table=table_path,
        report=report_path,
        elapsed=elapsed,
        designs_solved=solved,
    )


def _with_unit(key: str) -> str:
    """'reference.duration' -> 'reference.duration [s]' (units from the scenario schema)."""
    from sim.scenario.config import key_table

    units = {k: unit for k, _, unit, _ in key_table()}
    return f"{key} [{units[key]}]" if units.get(key) else key


def finish_sweep(
    sweep: Sweep, runs: Sequence[RunSpec], out: Path, elapsed: float | None = None
) -> tuple[Path, Path]:
    """(Re)build results.parquet / .csv, the figures and report.md from the rows on disk."""
    from sim.figures import sweep as figures_sweep

    rows = read_rows(out / "rows", runs)
    table = build_table(sweep, rows)
    parquet, _ = write_table(table, out)
    figs: dict[str, str] = {}
    rep = sweep.report
    if rows and rep.heatmap:
        x, y = rep.heatmap
        cells = heatmap_cells(sweep, rows, x, y, rep.metric, rep.aggregate)
        others = [k for k in sweep.keys if k not in (x, y)]
        label = rep.metric + (f", {rep.aggregate} over {', '.join(others)}" if others else "")
        figures_sweep.plot_heatmap(
            out / "figures" / "heatmap.png",
            cells,
            x_label=_with_unit(x),
            y_label=_with_unit(y),
            metric_label=label,
            log=rep.log,
            threshold=1e-2 if rep.metric.startswith(("floor", "rms_error")) else None,
        )
        figs[f"{rep.metric} over {x} and {y}"] = "figures/heatmap.png"
    if rows:
        final = [r.get("rms_error_final") for r in rows]
        figures_sweep.plot_final_errors(
            out / "figures" / "final_errors.png",
            [math.nan if v is None else v for v in final],
            [r["status"] for r in rows],
        )
        figs["final rms_error of every run"] = "figures/final_errors.png"
    report = out / "report.md"
    atomic_write_text(report, report_markdown(sweep, runs, rows, figs, elapsed))
    return parquet, report
