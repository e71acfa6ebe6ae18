"""The run's figures drawn by worker processes started when the run starts (issue 27).

Importing matplotlib and laying out the first text cost ~0.8 s, drawing the five figures
of a 50-trial run ~1 s: a run that drew them itself after its last trial paid both. A
`FigureWorkers` starts WORKERS processes (`python -m sim.run.figure_workers`) when the run
starts; each imports matplotlib and draws a throw-away figure (fonts loaded) while the
trials run, then waits. `render` hands each its share of the figures (the trials pickled
into a pipe) and waits for the paths: the figures are drawn side by side on the machine's
cores while the run has nothing else to do. A worker that cannot be started or dies makes
the run draw its share itself; an error while drawing is raised in the run.

Protocol: length-prefixed pickles; the run sends (names, args, kwargs) of
sim.figures.render_figures, the worker answers ("ok", paths) or ("error", exception).
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import struct
import subprocess
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

_HEADER = struct.Struct("<Q")
#: the run's figures in the order sim.figures.FIGURE_NAMES gives them (named here too: the
#: run imports this module and must not load matplotlib; tests/test_figures.py checks both)
FIGURE_NAMES = (
    "fig04_08_trajectories.png",
    "fig05_09_switching.png",
    "fig06_10_error_surfaces.png",
    "fig07_11_error_norm.png",
    "inputs.png",
)
_ROOT = Path(__file__).resolve().parents[2]  # the directory holding the `sim` package
#: worker processes (the machines this rig runs on have 2 cores and more).
WORKERS = 2
#: the extras of a trial that sim.figures reads.
FIGURE_EXTRAS = ("sector", "applied_input", "saturated")
#: the figures of each worker: the error surfaces alone cost about what the others do.
SHARES = (
    ("fig06_10_error_surfaces.png", "fig05_09_switching.png"),
    ("fig04_08_trajectories.png", "fig07_11_error_norm.png", "inputs.png"),
)


def _send(fh: BinaryIO, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=5)
    fh.write(_HEADER.pack(len(data)) + data)
    fh.flush()


def _recv(fh: BinaryIO) -> Any:
    head = fh.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise EOFError("the figure worker went away")
    (size,) = _HEADER.unpack(head)
    data = fh.read(size)
    if len(data) < size:
        raise EOFError("the figure worker went away")
    return pickle.loads(data)


class FigureWorkers:
    """WORKERS figure processes, started now, importing while the run goes on."""

    def __init__(self, workers: int = WORKERS) -> None:
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_ROOT), env.get("PYTHONPATH")) if p)
        self.procs: list[subprocess.Popen | None] = []
        for _ in range(workers):
            try:
                proc = subprocess.Popen(
                    [sys.executable, "-m", "sim.run.figure_workers"],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    env=env,
                    start_new_session=True,  # a Ctrl-C of the run does not reach it
                )
            except OSError:
                proc = None
            self.procs.append(proc)

    def render(
        self,
        out_dir: Path,
        reference: Any,
        trials: Sequence[Any],
        metrics: Sequence[dict],
        n_sectors: int,
        vehicle: Any = None,
        wheels: Any = None,
    ) -> list[Path]:
        """sim.figures.render_figures, the figures shared among the workers; the paths in
        render_figures' order (none, and no folder, without a trial)."""
        if not trials:
            self.close()
            return []
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        # only what the figures draw goes through the pipes (a MuJoCo trial has ~40
        # channels of extras; the figures read three)
        slim = [
            dataclasses.replace(t, extras={k: t.extras[k] for k in FIGURE_EXTRAS if k in t.extras})
            for t in trials
        ]
        args = (out_dir, reference, slim, list(metrics), n_sectors)
        kwargs = {"vehicle": vehicle, "wheels": wheels}
        sent, mine = [], []
        for proc, share in zip(self.procs, SHARES, strict=False):
            try:
                if proc is None:
                    raise OSError
                _send(proc.stdin, (share, args, kwargs))
                sent.append((proc, share))
            except OSError:
                mine += share
        assigned = {n for s in SHARES[: len(self.procs)] for n in s}
        mine += [n for n in FIGURE_NAMES if n not in assigned]
        paths = []
        for proc, share in sent:
            try:
                kind, value = _recv(proc.stdout)
            except (EOFError, OSError, pickle.UnpicklingError):
                mine += share
                continue
            if kind == "error":
                self.close()
                raise value
            paths += value
        if mine:
            from sim.figures import render_figures

            paths += render_figures(*args, only=mine, **kwargs)
        self.close()
        order = {name: i for i, name in enumerate(FIGURE_NAMES)}
        return sorted(paths, key=lambda p: order[Path(p).name])

    def close(self) -> None:
        """End the workers: an idle one exits when its pipe closes, one that has answered
        exits by itself; each is reaped by a thread, so the run does not wait for their
        interpreters to shut down."""
        for proc in self.procs:
            if proc is None:
                continue
            for fh in (proc.stdin, proc.stdout):
                try:
                    fh.close()
                except OSError:
                    pass
            threading.Thread(target=_reap, args=(proc,), daemon=True).start()
        self.procs = []


def _reap(proc: subprocess.Popen) -> None:
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def main() -> int:
    """The worker: import, warm up, draw one share of figures, answer, exit."""
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing else may write into the answer pipe
    import sim.figures as figures

    figures.warm_up()  # fonts and the 3D toolkit loaded before the trials end
    try:
        names, args, kwargs = _recv(stdin)
    except EOFError:
        return 0
    try:
        paths = figures.render_figures(*args, only=names, **kwargs)
        _send(stdout, ("ok", paths))
    except Exception as exc:  # reported to the run, which raises it
        _send(stdout, ("error", exc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
