"""Every run streamed to a rerun recording (.rrd); all of the project's rerun calls live here.

The package, one concept per module:
    recorder.py   Recorder: the stream, the per-trial entities, metrics, error surface
    surface.py    the error surface's placement, colour bar and tick labels
    viewer.py     `jetracer-ilc view`: the native or web viewer on a run's recording
    blueprint.py  the default blueprint (the views the file opens with)
    car.py        the car drawn in the 3D view (box car or the MJCF's geoms) and its motion
    arrow.py      Arrow columns built directly, sent through rerun's native calls (the one
                  module on rerun's private API; it says why)
The channels and their groups come from sim/robots/channels.py; what the world looks like from
the plant (`Plant.world()`, sim/robots/plant.World).

A `Recorder` is attached to `sim.run.experiment.run_experiment` through its `on_trial` callback:
each finished trial is sent with one `send_columns` call per entity and flushed, so a run
killed mid-way leaves every finished trial readable. The file carries a default blueprint
(the views below) and the run's properties; log time is disabled and the recording id is the
run id, so identical runs record identical data (chunk and row ids still differ).

Timelines: `time` (duration, s within a trial) and `trial` (sequence, 1-based).

Entities (NNN = trial number, zero-padded; trial last in the path, so rows of different
trials never overwrite each other and views filter with a trailing `/**`):

- /reference/path, /reference/start        static LineStrips2D / Points2D, x-y (m)
- /trials/path/trial_NNN                   static LineStrips2D, the trial's x-y path (m)
- /signals/trial_NNN                       every registered signal on `time`, one channel
                                           each, the groups of sim/robots/channels.py side by side
                                           in registry order (those present):
                                           error e_x (m), e_y (m), e_theta (rad);
                                           input v (m/s), omega (rad/s), v_applied,
                                           omega_applied, delta, delta_cmd_left/right,
                                           delta_left/right (rad), wheel_speed_fl..rr
                                           (rad/s), saturated (0/1); sector (the active
                                           controller, 0-based); slip sideslip,
                                           sideslip_kinematic, slip_angle_fl..rr (rad),
                                           slip_ratio_fl..rr (1), normal_force_fl..rr (N).
                                           SeriesLines names and colours (the trial's; the
                                           applied input fainter) on the first row; the
                                           views pick their channels (visible_series) and
                                           hold the shared styles as view defaults (the
                                           applied input's wide band, the sector's steps)
- /signals/other/trial_NNN                 any other extra a plant reports, by its key
                                           (names and colours on the first row)
- /metrics/per_trial                       every numeric metric, one channel each: rms_error,
                                           max_error, rms_position_error, final_error,
                                           wall_time, then the others (saturated_fraction,
                                           plant metrics); one row per trial on `trial`,
                                           sent with the summaries (after trial 1, every
                                           SUMMARY_EVERY-th, the last, and at close())
- /convergence/log10_rms_error             static BarChart of log10 rms_error over trials
                                           (Figs. 7, 11: a log scale; re-logged with the
                                           surface)
- /summary/metrics                         static markdown table of the metrics per trial,
                                           newest first (in view on every timeline;
                                           re-logged with the surface)
- /error_surface/log10_norm                static DepthImage (trial, time) of log10 ||e||,
                                           rows = trials (Figs. 6, 10; at most
                                           SURFACE_MAX_COLUMNS), stretched over [0, T] s;
                                           re-logged after trial 1, every SUMMARY_EVERY-th,
                                           the last, and at close()
- /error_surface/colorbar, .../*_axis      its colour bar (same colour map and range) and
                                           the tick labels: time (s), trials, log10 ||e||
- /world/floor, /world/patches/patch_I     static Boxes3D: floor and friction patches
- /world/reference, /world/paths/trial_NNN static LineStrips3D on the floor (the paths
                                           of the animated trials)
- /world/car/trial_NNN                     Transform3D on `time` (rear-axle pose x, y, theta)
                                           and the body's shapes (static, car frame)
- /world/car/trial_NNN/wheel_XX            Transform3D on `time` (steer, spin) and the
                                           wheel's shapes (static, wheel frame)

Channels that a plant does not report are not logged; groups and channel names are those of
sim/robots/channels.py. Signal rows are one per sample.
/reference and /trials carry a static Transform3D mirroring y, because 2D views draw y
down: the x-y view then shows y up; the logged values are the plain x, y (m).
With `connect`, the same stream also goes live to a viewer (gRPC); the file is written
either way.
"""

import importlib

# Each name is imported from its module on first use (PEP 562), so importing a submodule
# that needs none of them -- sim.recording.writer, which the run imports to start the
# writer process before the design -- does not import rerun and pyarrow (most of a second)
# into the run's own process.
_WHERE = {
    "CHANNEL_VIEWS": "blueprint",
    "blueprint": "blueprint",
    "CarGeometry": "car",
    "Shape": "car",
    "Wheel": "car",
    "box_car": "car",
    "car_geometry": "car",
    "mjcf_car": "car",
    "shape_batches": "car",
    "wheel_motion": "car",
    "wheels_motion": "car",
    "APP_ID": "recorder",
    "LOG10_FLOOR": "recorder",
    "METRIC_ORDER": "recorder",
    "SUMMARY_EVERY": "recorder",
    "SURFACE_MAX_COLUMNS": "recorder",
    "Recorder": "recorder",
    "flatten_properties": "recorder",
    "trial_path": "recorder",
}


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'sim.recording' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"sim.recording.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "APP_ID",
    "CHANNEL_VIEWS",
    "LOG10_FLOOR",
    "METRIC_ORDER",
    "SUMMARY_EVERY",
    "SURFACE_MAX_COLUMNS",
    "CarGeometry",
    "Recorder",
    "Shape",
    "Wheel",
    "blueprint",
    "box_car",
    "car_geometry",
    "flatten_properties",
    "mjcf_car",
    "shape_batches",
    "trial_path",
    "wheel_motion",
    "wheels_motion",
]
