"""Cost of the rerun recording against a run's wall time, and the file size per trial.

The run is the command line's: `sim.run.runner.execute` as `jetracer-ilc run SCENARIO --plant
mujoco --no-figures` calls it (default `ellipse` on the MuJoCo car: the paper's ellipse,
T = 2 pi s, at the robot's 60 ms period, 105 samples a trial, the car's default law,
30 trials), with the recorder `sim.run.build.recorder` makes (the scenario, setup, gains and
versions as its properties). Four runs alternate in one process, so drifting machine load
hits them alike: without the recording (`--no-recording`); with it written by the writer
process (the default, sim/recording/writer.py), started and ready before the run as the
command line starts it before the design ("process"); the same writer started by the
recorder itself, so its imports run during the trials ("cold": what a library caller of
`execute` gets without `prestart`); and written in the run's own process
(`recording.process = false`, "inline"). The design is made once, before the runs
(`prepare`).

Reported for each: the recorder's own time -- the wall time the run spends inside its calls
(constructor, every log_trial, close and the final wait for the file; for "inline" the
per-trial blocking flush and the footer) -- as a share of the recorded run, split into its
cost once per run and per trial; the recorded run's wall time against the bare one's (it
also holds what the writer or rerun's threads cost the physics through the machine, and
machine load that moved between runs); this process's CPU time and the writer process's
(on another core). Target: the recorder's own time at most 5 percent of the recorded run's
wall time. Then bytes per trial of the .rrd.

Then, in the same process, the cost of sending one trial's signal chunk (the Scalars of
every channel and the channel names and colours on the first row) through rerun's public
columnar API (rr.send_columns with rr.Scalars.columns and rr.SeriesLines.columns
partitioned onto the first row) against the recorder's Arrow fast path
(sim/recording/arrow.py), the two alternated call by call: the reason the fast path stays
(it is kept only while it is the cheaper one). No assertions.

    python bench/bench_recording.py [--scenario ellipse] [--plant mujoco|kinematic]
                                    [--trials 30] [--reps 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ilc.trial import TrialData
from sim.recording import Recorder
from sim.recording.arrow import (
    SCALARS,
    SERIES_COLORS,
    SERIES_NAMES,
    first_row_column,
    scalars_arrow,
    send_chunk,
    time_column,
)
from sim.recording.writer import RecorderProcess, prestart
from sim.robots.channels import group_columns
from sim.run.rundir import load_trials
from sim.run.runner import execute, prepare
from sim.scenario import config


class RecorderClock:
    """Wall and calling-thread CPU time (s) the run spends inside the recorder's calls,
    summed while installed: the CLI builds its own recorder (sim.run.build.recorder: a
    RecorderProcess, or a Recorder with recording.process = false), so the methods of both
    classes are wrapped -- the constructor, log_trial, close and wait (where the run waits
    for the writer process to finish the file)."""

    METHODS = {"__init__": "fixed", "log_trial": "trials", "close": "fixed", "wait": "fixed"}

    def __init__(self) -> None:
        self.fixed = self.trials = self.cpu = 0.0  # s: init + close + wait, log_trial, CPU
        self.n_trials = 0
        self._orig = {
            (cls, name): getattr(cls, name)
            for cls in (Recorder, RecorderProcess)
            for name in self.METHODS
        }

    def reset(self) -> None:
        self.fixed = self.trials = self.cpu = 0.0
        self.n_trials = 0

    def install(self) -> None:
        clock = self
        depth = [0]  # Recorder.close calls nothing timed, but keep nested calls out

        def timed(inner, bucket: str):
            def call(*args, **kwargs):
                if depth[0]:
                    return inner(*args, **kwargs)
                depth[0] += 1
                t0, c0 = time.perf_counter(), time.thread_time()
                try:
                    return inner(*args, **kwargs)
                finally:
                    depth[0] -= 1
                    setattr(clock, bucket, getattr(clock, bucket) + time.perf_counter() - t0)
                    clock.cpu += time.thread_time() - c0
                    clock.n_trials += bucket == "trials"

            return call

        for (cls, name), inner in self._orig.items():
            setattr(cls, name, timed(inner, self.METHODS[name]))

    def uninstall(self) -> None:
        for (cls, name), inner in self._orig.items():
            setattr(cls, name, inner)

    @property
    def seconds(self) -> float:
        return self.fixed + self.trials


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="ellipse")
    ap.add_argument("--plant", choices=("mujoco", "kinematic"), default="mujoco")
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--reps", type=int, default=3, help="runs of each kind, alternated")
    args = ap.parse_args()

    base = {"plant.kind": args.plant, "ilc.trials": args.trials}
    process = prepare(config.load(args.scenario, base))  # the default: a writer process
    preps = {
        "process": process,
        "cold": process,
        "inline": prepare(config.load(args.scenario, {**base, "recording.process": False})),
    }
    prep = preps["process"]
    s = prep.scenario
    print(
        f"jetracer-ilc run {args.scenario} --plant {args.plant} --trials {args.trials} "
        f"--no-figures: law {s.ilc.law}, T = {s.reference.duration:.4f} s, dt = "
        f"{s.plant.control_period} s ({len(prep.samples.time)} samples per trial); "
        f"{args.reps} reps of each, alternated: without the recording; with it written by "
        "the writer process (the default; started before the run and ready, as the command "
        "line starts it before the design: 'process'); the same started by the recorder "
        "itself, its imports inside the run ('cold'); written in the run's own process "
        "(recording.process = false: 'inline')"
    )
    clock = RecorderClock()
    kinds = ("process", "cold", "inline")
    bare, bare_cpu = [], []
    wall = {k: [] for k in kinds}
    cpu = {k: [] for k in kinds}  # s, this process (all threads)
    child_cpu = {k: [] for k in kinds}  # s, the writer process (reaped by wait)
    share = {k: [] for k in kinds}
    fixed = {k: [] for k in kinds}
    per_trial = {k: [] for k in kinds}
    rec_cpu = {k: [] for k in kinds}
    sizes = []
    clock.install()
    try:
        with tempfile.TemporaryDirectory(prefix="bench_recording_") as tmp:
            for kind in kinds:
                execute(preps[kind], Path(tmp) / f"warm-{kind}", recording=True, figures=False)
            for rep in range(args.reps):
                t0, c0 = time.perf_counter(), time.process_time()
                execute(prep, Path(tmp) / f"bare{rep}", recording=False, figures=False)
                bare.append(time.perf_counter() - t0)
                bare_cpu.append(time.process_time() - c0)
                line = [f"  rep {rep + 1}: without {bare[-1]:6.3f} s"]
                for kind in kinds:
                    out = Path(tmp) / f"{kind}{rep}"
                    if kind == "process":
                        prestart(ready=True)  # untimed, as the CLI overlaps it with the design
                    clock.reset()
                    ch0 = os.times().children_user + os.times().children_system
                    t0, c0 = time.perf_counter(), time.process_time()
                    summary = execute(preps[kind], out, recording=True, figures=False)
                    w = time.perf_counter() - t0
                    cpu[kind].append(time.process_time() - c0)
                    ch1 = os.times().children_user + os.times().children_system
                    child_cpu[kind].append(ch1 - ch0)
                    wall[kind].append(w)
                    share[kind].append(clock.seconds / w)
                    fixed[kind].append(clock.fixed)
                    rec_cpu[kind].append(clock.cpu)
                    per_trial[kind].append(clock.trials / max(clock.n_trials, 1))
                    if kind == "process":
                        sizes.append((out / "recording.rrd").stat().st_size)
                    line.append(
                        f"{kind} {w:6.3f} s (recorder {1e3 * clock.seconds:5.1f} ms, "
                        f"{100 * share[kind][-1]:4.1f} %)"
                    )
                print("   ".join(line), flush=True)
            n_done = len(summary["trials"])
            z = load_trials(out)
            last = TrialData(
                z["time"],
                z["state"][-1],
                z["input"][-1],
                z["error"][-1],
                {k[len("extra_") :]: z[k][-1] for k in z if k.startswith("extra_")},
            )
    finally:
        clock.uninstall()

    med = statistics.median
    b = med(bare)
    for kind in kinds:
        r = med(wall[kind])
        what = {
            "process": "writer process, started before the run",
            "cold": "writer process, started by the recorder",
            "inline": "in the run's process",
        }[kind]
        print(
            f"{what}: recorder's own time {100 * med(share[kind]):.1f} % of the recorded run "
            f"(median; target <= 5 %); {1e3 * med(fixed[kind]):.1f} ms once per run (start, "
            f"close, wait for the file) + {1e3 * med(per_trial[kind]):.2f} ms per trial; run "
            f"wall time {r:.3f} s against {b:.3f} s without (ratio {r / b:.3f}); CPU of this "
            f"process {med(cpu[kind]):.3f} s against {med(bare_cpu):.3f} s, the recorder's "
            f"calls {1e3 * med(rec_cpu[kind]):.0f} ms of it; the writer process "
            f"{med(child_cpu[kind]):.3f} s of CPU on another core"
        )
    size = med(sizes)
    print(
        f"file: {size / 1e6:.2f} MB for {n_done} trials = {size / n_done / 1e3:.1f} kB per "
        f"trial ({len(prep.samples.time)} samples per trial)"
    )
    pub, fast = columns_api_ratio(last)
    print(
        f"one trial's signal chunk, per call: rr.send_columns {1e6 * pub:.1f} us, fast path "
        f"{1e6 * fast:.1f} us, ratio {pub / fast:.2f}"
    )


def columns_api_ratio(trial, reps: int = 200) -> tuple[float, float]:
    """Median seconds per call of sending the trial's signal chunk (every channel's
    Scalars; names and colours on the first row) through rr.send_columns and through the
    recorder's fast path, alternated call by call into one scratch file."""
    import pyarrow as pa
    import rerun as rr

    groups = group_columns(trial)
    names = [n for g, (ns, _) in groups.items() if g != "other" for n in ns]
    values = np.hstack([v for g, (_, v) in groups.items() if g != "other"])
    colors = np.full(len(names), 0x3050A0FF, np.uint32)
    t = np.asarray(trial.time, float)
    rows = [len(names)] + [0] * (len(t) - 1)  # the style on the first row only
    public, fast = [], []
    with tempfile.TemporaryDirectory() as tmp:
        rec = rr.RecordingStream("bench", recording_id="columns", send_properties=False)
        rec.set_sinks(rr.FileSink(str(Path(tmp) / "columns.rrd")))
        native = rec.to_native()
        for i in range(reps):
            t0 = time.perf_counter()
            rec.send_columns(
                f"/public/{i}",
                indexes=[time_column(t)],
                columns=[
                    *rr.Scalars.columns(scalars=values),
                    *rr.SeriesLines.columns(names=names, colors=colors).partition(rows),
                ],
            )
            t1 = time.perf_counter()
            send_chunk(
                native,
                f"/fast/{i}",
                {"time": time_column(t).as_arrow_array()},
                {
                    SCALARS: scalars_arrow(values),
                    SERIES_NAMES: first_row_column(pa.array(names), len(t)),
                    SERIES_COLORS: first_row_column(pa.array(colors), len(t)),
                },
            )
            t2 = time.perf_counter()
            public.append(t1 - t0)
            fast.append(t2 - t1)
            if i % 20 == 19:
                rec.flush()
        rec.disconnect()
    return statistics.median(public), statistics.median(fast)


if __name__ == "__main__":
    main()
