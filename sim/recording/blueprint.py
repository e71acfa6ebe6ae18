"""The default blueprint: the layout a recording opens with in the viewer.

One function, `blueprint(layout, xy_bounds)`, from the channel names a run logs per signal
group (sim/robots/channels.layout) and the x-y extent of the reference.

A trial's registered signals are one entity, /signals/trial_NNN, with the channels of every
group side by side (`signal_names`); each time-series view shows some of them (a
`visible_series` default), and the display-only styles that are the same for every trial
(the applied input's wide band, the sector's steps) are view defaults too, so a trial sends
one chunk of signals (its colours and channel names on the first row).
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from sim.robots.channels import SIGNALS, WHEELS

SIGNALS_ROOT = "/signals"  # /signals/trial_NNN: every registered group's channels
OTHER_ROOT = "/signals/other"  # /signals/other/trial_NNN: what no group registers
# the signal views show the trials' entities, not the unregistered channels below them
SIGNAL_CONTENTS = [f"+ {SIGNALS_ROOT}/**", f"- {OTHER_ROOT}/**"]
APPLIED = frozenset(SIGNALS["applied_input"].channels)  # drawn as a band under the learned
LEARNED_WIDTH, APPLIED_WIDTH = 1.5, 6.0  # UI points, the input views' lines

# Per-channel views: (view title, signal group, channels shown). A view shows the chosen
# channels of every trial (the others hidden by a view default), so each trial keeps its one
# colour and the title says what is drawn. Views whose channels a run lacks are left out.
CHANNEL_VIEWS: dict[str, tuple[tuple[str, str, tuple[str, ...]], ...]] = {
    "error": (
        ("e_x (m)", "error", ("e_x",)),
        ("e_y (m)", "error", ("e_y",)),
        ("e_theta (rad)", "error", ("e_theta",)),
    ),
    "input": (
        ("v (m/s): learned (line), applied (wide band)", "input", ("v", "v_applied")),
        ("omega (rad/s): learned (line), applied (band)", "input", ("omega", "omega_applied")),
        ("steering (rad): delta, knuckles", "input", ("delta", "delta_left", "delta_right")),
        ("servo targets (rad)", "input", ("delta_cmd_left", "delta_cmd_right")),
        ("wheel speed (rad/s)", "input", tuple(f"wheel_speed_{w}" for w in WHEELS)),
        ("input saturated (1 = clipped)", "input", ("saturated",)),
    ),
    "slip": (
        ("sideslip at CoG (rad): measured, kinematic", "slip", ("sideslip", "sideslip_kinematic")),
        ("slip angle (rad)", "slip", tuple(f"slip_angle_{w}" for w in WHEELS)),
        ("slip ratio", "slip", tuple(f"slip_ratio_{w}" for w in WHEELS)),
        ("normal force (N)", "slip", tuple(f"normal_force_{w}" for w in WHEELS)),
    ),
}


def signal_names(layout: dict[str, list[str]]) -> list[str]:
    """The channels of /signals/trial_NNN, in order: every group's but "other", group
    after group as `layout` (and sim.robots.channels.group_columns) orders them."""
    return [n for group, names in layout.items() if group != "other" for n in names]


def _signal_view(title: str, names: list[str], shown: tuple[str, ...], **style) -> rrb.View:
    """A time-series view of the channels `shown` of every trial's signal entity."""
    return rrb.TimeSeriesView(
        origin=SIGNALS_ROOT,
        contents=SIGNAL_CONTENTS,
        name=title,
        defaults=[rr.SeriesLines.from_fields(visible_series=[n in shown for n in names], **style)],
        plot_legend=rrb.PlotLegend(visible=False),
    )


def _channel_views(group: str, layout: dict[str, list[str]]) -> list[rrb.View]:
    names = signal_names(layout)
    present = set(layout.get(group, []))
    views = []
    for title, grp, shown in CHANNEL_VIEWS[group]:
        if not present.intersection(shown):
            continue
        style = {}
        if grp == "input":
            # learned input: a thin line; applied: a wide band under it (drawn fainter, the
            # recorder's colours), so the two differ where a limit clipped the input
            style["widths"] = [APPLIED_WIDTH if n in APPLIED else LEARNED_WIDTH for n in names]
        views.append(_signal_view(title, names, shown, **style))
    return views


def blueprint(
    layout: dict[str, list[str]],
    xy_bounds: tuple[float, float, float, float] | None = None,
    surface_bounds: tuple[float, float, float, float] | None = None,
) -> rrb.Blueprint:
    """The layout the file opens with: 3D world and x-y paths; the error channels, inputs,
    sector and slip over time; the convergence chart, the metrics table and the error
    surface (the last two static, so in view on the default `time` timeline).

    layout: signal group -> channel names as logged; xy_bounds: (x_min, x_max, y_min,
    y_max) m of the x-y view; surface_bounds: the same of the error surface's 2D view
    (sim/recording/surface.py).
    """
    world = rrb.Spatial3DView(
        origin="/world",
        name="World (car of selected trials)",
        eye_controls=rrb.EyeControls3D(
            position=[0.0, -3.5, 3.0], look_target=[0.0, 0.0, 0.0], eye_up=[0.0, 0.0, 1.0]
        ),
    )
    bounds = None
    if xy_bounds is not None:
        x0, x1, y0, y1 = xy_bounds
        # the x-y parents are mirrored in y (see Recorder), so the view range is too
        bounds = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])
    paths = rrb.Spatial2DView(
        origin="/",
        contents=["/reference/**", "/trials/**"],
        name="x-y paths, m (Figs. 4, 8)",
        visual_bounds=bounds,
    )
    signals = rrb.Vertical(
        *_channel_views("error", layout),
        rrb.Tabs(*_channel_views("input", layout)),
        row_shares=[1, 1, 1, 1.3],
    )
    sector = _signal_view(
        "Active sector (Figs. 5, 9)",
        signal_names(layout),
        SIGNALS["sector"].channels,
        interpolation_mode="StepAfter",  # a piecewise-constant index
    )
    more: list[rrb.View] = list(_channel_views("slip", layout))
    other = [
        rrb.TimeSeriesView(
            origin=OTHER_ROOT,
            name="other plant channels",
            plot_legend=rrb.PlotLegend("RightTop"),
        )
    ]
    if not layout.get("other"):
        other = []
    elif more:  # with tyre views: a tab beside them; else a tab beside the chart (below)
        more += other
        other = []
    convergence = rrb.Tabs(
        rrb.BarChartView(
            origin="/convergence/log10_rms_error", name="log10 rms error per trial (Figs. 7, 11)"
        ),
        rrb.TimeSeriesView(
            origin="/metrics",
            name="metrics over trials (select the trial timeline)",
            plot_legend=rrb.PlotLegend("RightTop"),
        ),
        *other,
    )
    # the per-trial metrics as a table: static, so in view on the `time` timeline too
    table = rrb.TextDocumentView(origin="/summary/metrics", name="metrics per trial, newest first")
    surface = rrb.Spatial2DView(
        origin="/error_surface",
        name="log10 ||e||: trials down, time (s) across (Figs. 6, 10)",
        visual_bounds=(
            rrb.VisualBounds2D(x_range=surface_bounds[:2], y_range=surface_bounds[2:])
            if surface_bounds is not None
            else None
        ),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(world, paths),
            signals,
            rrb.Vertical(sector, *([rrb.Tabs(*more)] if more else []), convergence, table, surface),
            column_shares=[4, 4, 3],
        ),
        rrb.TimePanel(timeline="time", state="collapsed"),
        collapse_panels=True,
    )
