"""Cost of the rerun recording against a run's wall time, and the file size per trial.

The run: 30 trials of the paper's ellipse (T = 2 pi s) at the robot's 60 ms control period,
the paper's quadrant gains (DLRP law), u_1 = [1, 1]; on the MuJoCo plant with its defaults
(sim/mujoco_plant.py) or, where that plant cannot be imported, the kinematic plant (said in
the output). Runs without and with a Recorder attached (on_trial -> log_trial, then close)
alternate in one process, so drifting machine load hits both alike. Reported: the median
wall time of each, their ratio, the recorder's own time measured around its calls (init,
every log_trial, close) as a share of the recorded run, split into its cost once per run
and per trial, the CPU time of both runs (all threads: rerun encodes and writes on its
own), and bytes per trial of the .rrd.
Target: the recorder's own time at most 5 percent of the recorded run's wall time.

The recorder's own time is what a run waits for it: its calls, each log_trial's blocking
flush (rerun's threads encode and write the trial before the next one runs) and close's
footer. The extra wall time of the recorded run over the bare one is printed beside it: it
also holds what rerun's threads and the recorder's memory traffic cost the physics.

Then, in the same process, the cost of sending one trial's signal chunk (the Scalars of
every channel and the channel names and colours on the first row) through rerun's public
columnar API (rr.send_columns with rr.Scalars.columns and rr.SeriesLines.columns
partitioned onto the first row) against the recorder's Arrow fast path
(sim/recording/arrow.py), the two alternated call by call: the reason the fast path stays
(it is kept only while it is the cheaper one). No assertions.

    python bench/bench_recording.py [--trials 30] [--reps 3] [--plant auto|mujoco|kinematic]
                                    [--dt 0.06]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ilc.paper import paper_quadrant_gains
from ilc.update import DLRPLaw, GainSchedule
from sim.channels import EXPERIMENT_CHANNELS, group_columns
from sim.experiment import run_experiment
from sim.params import PlantParams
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
from sim.references import ellipse, time_grid
from sim.vehicle import VehicleParams

CONTROL_PERIOD = 0.06  # s, the robot's loop (the paper's 60 ms)
DURATION = 2 * np.pi  # s, the paper's ellipse


def make_plant(kind: str, dt: float):
    """(plant, description) for 'mujoco', 'kinematic' or 'auto'; period dt s."""
    if kind in ("auto", "mujoco"):
        try:
            from sim.mujoco_plant import MujocoPlant
        except ImportError as exc:
            if kind == "mujoco":
                raise
            print(f"note: MuJoCo plant unavailable ({exc}); using the kinematic plant")
        else:
            params = PlantParams(kind="mujoco", control_period=dt)
            plant = MujocoPlant(VehicleParams(), params)
            return plant, "MuJoCo plant (defaults, sim/models/jetracer.xml)"
    from sim.kinematic import KinematicPlant

    plant = KinematicPlant(params=PlantParams(control_period=dt, integrator="fixed"))
    return plant, "kinematic plant (fixed-step exact arcs)"


class TimedRecorder:
    """A Recorder with the time spent in its calls summed (s)."""

    def __init__(self, *args, **kwargs) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        self.inner = Recorder(*args, **kwargs)
        self.fixed = time.perf_counter() - t0  # s, init and close
        self.trials = 0.0  # s, in log_trial
        self.cpu = time.thread_time() - c0  # s of this thread's CPU in the recorder's calls

    @property
    def seconds(self) -> float:
        return self.fixed + self.trials

    def log_trial(self, k, trial, metrics) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        self.inner.log_trial(k, trial, metrics)
        self.trials += time.perf_counter() - t0
        self.cpu += time.thread_time() - c0

    def close(self) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        self.inner.close()
        self.fixed += time.perf_counter() - t0
        self.cpu += time.thread_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--reps", type=int, default=3, help="runs of each kind, alternated")
    ap.add_argument("--plant", choices=("auto", "mujoco", "kinematic"), default="auto")
    ap.add_argument("--dt", type=float, default=CONTROL_PERIOD, help="control period (s)")
    args = ap.parse_args()

    plant, what = make_plant(args.plant, args.dt)
    ref = ellipse(duration=DURATION)
    t = time_grid(ref.duration, args.dt)
    samples = ref.sample(t)
    K1, K2 = paper_quadrant_gains()
    law = DLRPLaw(GainSchedule(K1, K2))
    u1 = np.ones((len(t), 2))  # u_1: v = omega = 1 (the paper's first trial)
    print(
        f"{what}; ellipse T = {DURATION:.4f} s, dt = {args.dt} s ({len(t)} samples), "
        f"{args.trials} trials, {args.reps} reps of each"
    )

    bare, recorded, share, sizes, fixed, per_trial = [], [], [], [], [], []
    bare_cpu, recorded_cpu = [], []  # s of CPU, this process's threads (rerun's included)
    rec_cpu = []  # s of the calling thread's CPU inside the recorder's calls
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.reps):
            t0, c0 = time.perf_counter(), time.process_time()
            run_experiment(plant, law, t, samples.state, u1, args.trials)
            bare.append(time.perf_counter() - t0)
            bare_cpu.append(time.process_time() - c0)

            path = Path(tmp) / f"rec{rep}.rrd"
            t0, c0 = time.perf_counter(), time.process_time()
            rec = TimedRecorder(
                path,
                f"bench-{rep}",
                {"bench": {"rep": rep}},
                samples,
                args.trials,
                plant.world(),
                channels=(*plant.channels, *EXPERIMENT_CHANNELS),
            )
            result = run_experiment(
                plant, law, t, samples.state, u1, args.trials, on_trial=rec.log_trial
            )
            rec.close()
            wall = time.perf_counter() - t0
            recorded_cpu.append(time.process_time() - c0)
            recorded.append(wall)
            share.append(rec.seconds / wall)
            fixed.append(rec.fixed)
            rec_cpu.append(rec.cpu)
            per_trial.append(rec.trials / len(result.trials))
            sizes.append(path.stat().st_size)
            print(
                f"  rep {rep + 1}: without {bare[-1]:7.3f} s   with {wall:7.3f} s   "
                f"recorder {rec.seconds:6.3f} s ({100 * share[-1]:4.1f} %)"
            )
        n_done = len(result.trials)

    b, r = statistics.median(bare), statistics.median(recorded)
    size = statistics.median(sizes)
    print(
        f"run wall time, median: without recorder {b:.3f} s, with {r:.3f} s, ratio {r / b:.3f} "
        f"(the difference is {100 * (r - b) / r:.1f} % of the recorded run)"
    )
    print(
        f"recorder's own time: {100 * statistics.median(share):.1f} % of the recorded run "
        f"(median; {1e3 * statistics.median(share) * r / n_done:.1f} ms per trial; "
        "target <= 5 %)"
    )
    print(
        f"file: {size / 1e6:.2f} MB for {n_done} trials = {size / n_done / 1e3:.1f} kB per "
        f"trial ({len(t)} samples per trial)"
    )
    bc, rc = statistics.median(bare_cpu), statistics.median(recorded_cpu)
    mc = statistics.median(rec_cpu)
    print(
        f"CPU time (all threads), median: without {bc:.3f} s, with {rc:.3f} s; the "
        f"recorder's calls took {1e3 * mc:.0f} ms of the calling thread's CPU = "
        f"{100 * mc / rc:.1f} % of the recorded run's CPU (CPU time is steadier than wall "
        "time on a loaded machine; the rest of the recorder's wall time is waiting for "
        "rerun's own threads in the per-trial flush)"
    )
    print(
        f"recorder split, median: {1e3 * statistics.median(fixed):.1f} ms once per run (init: "
        f"stream, blueprint, car, statics; close: footer) + "
        f"{1e3 * statistics.median(per_trial):.2f} ms per trial"
    )
    pub, fast = columns_api_ratio(result.trials[-1])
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
