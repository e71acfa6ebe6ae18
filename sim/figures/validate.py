"""Figure of `jetracer-ilc validate-model` (matplotlib, Agg backend; no other module of
sim/validation/validate.py draws)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from typing import TYPE_CHECKING  # noqa: E402

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

if TYPE_CHECKING:  # the figure draws results; it computes nothing of sim.validation.validate
    from sim.validation.validate import CircleResult, TyreGrid, ValidationResult

_MARKERS = ("o", "s", "^", "D", "v", "P")


def _pick(circles: tuple[CircleResult, ...], v: float, delta: float, mu: float):
    """The circle closest to (v, delta, mu) of the grid, or None."""
    ok = [c for c in circles if c.failed is None and len(c.path)]
    if not ok:
        return None
    return min(ok, key=lambda c: abs(c.v - v) + abs(c.delta - delta) + abs(c.mu - mu))


def plot_validation(result: ValidationResult, path: Path) -> Path:
    """Four panels: radius error and yaw-rate ratio against the kinematic lateral demand
    v^2 tan(delta) / (L mu g), two rear-axle paths against their kinematic circles, and the
    speed step. Writes a PNG at `path` and returns it."""
    circles = result.circles
    mus = sorted({c.mu for c in circles}, reverse=True)
    speeds = sorted({c.v for c in circles})
    cmap = plt.get_cmap("viridis")
    color = {v: cmap(i / max(len(speeds) - 1, 1)) for i, v in enumerate(speeds)}

    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), constrained_layout=True)
    ax_r, ax_y, ax_p, ax_s = axes.ravel()
    for i, mu in enumerate(mus):
        sel = [c for c in circles if c.mu == mu and c.failed is None]
        for c in sel:
            kw = dict(marker=_MARKERS[i % len(_MARKERS)], color=color[c.v], ms=5, ls="none")
            ax_r.plot(c.grip_use, 100 * c.radius_error, **kw)
            ax_y.plot(c.grip_use, c.yaw_rate_ratio, **kw)
    for i, mu in enumerate(mus):
        ax_r.plot([], [], _MARKERS[i % len(_MARKERS)], color="0.4", ls="none", label=f"mu {mu:g}")
    for v in speeds:
        ax_r.plot([], [], "o", color=color[v], ls="none", label=f"v {v:g} m/s")
    ax_r.axhspan(-3, 3, color="tab:green", alpha=0.15, label="+-3 % (target, low speed)")
    ax_r.set_yscale("symlog", linthresh=1.0)
    ax_r.set_xlabel("kinematic lateral demand v^2 tan(delta) / (L mu g)")
    ax_r.set_ylabel("turning radius error vs L / tan(delta) (%)")
    ax_r.axvline(1.0, color="0.5", ls=":")
    ax_r.legend(fontsize=7, ncol=2)
    ax_r.set_title("rear-axle turning radius")

    ax_y.axhline(1.0, color="0.5", lw=0.8)
    ax_y.axhline(0.8, color="tab:red", ls="--", lw=0.8, label="0.8 (friction-limit target)")
    ax_y.axvline(1.0, color="0.5", ls=":")
    ax_y.set_xlabel("kinematic lateral demand v^2 tan(delta) / (L mu g)")
    ax_y.set_ylabel("yaw rate / (v_cmd tan(delta) / L)")
    ax_y.set_title("yaw rate")
    ax_y.legend(fontsize=7)

    for c, style in (
        (_pick(circles, 0.3, 0.3, 1.0), "tab:blue"),
        (_pick(circles, 2.0, 0.3, 0.3), "tab:red"),
    ):
        if c is None:
            continue
        p = c.path
        ax_p.plot(p[:, 0], p[:, 1], color=style, lw=1.5, label=f"v {c.v:g}, delta {c.delta:g}, "
                  f"mu {c.mu:g}: R = {c.radius:.3f} m")  # fmt: skip
        # kinematic circle through the same first point with the same start heading
        d = np.diff(p[:2], axis=0)[0]
        heading = np.arctan2(d[1], d[0])
        rk = c.radius_kinematic
        centre = p[0] + rk * np.array([-np.sin(heading), np.cos(heading)])
        phi = np.linspace(0, 2 * np.pi, 200)
        ax_p.plot(centre[0] + rk * np.cos(phi), centre[1] + rk * np.sin(phi), color=style,
                  ls="--", lw=0.8, label=f"kinematic R = {rk:.3f} m")  # fmt: skip
    ax_p.set_aspect("equal", adjustable="datalim")
    ax_p.set_xlabel("x (m)")
    ax_p.set_ylabel("y (m)")
    ax_p.set_title("steady part of the rear-axle path")
    ax_p.legend(fontsize=7)

    s = result.speed_step
    ax_s.plot(s.time, s.speed, color="tab:blue", label="rear-axle speed")
    ax_s.axhline(s.v_cmd, color="0.4", ls="--", lw=0.8, label=f"command {s.v_cmd:g} m/s")
    ax_s.set_xlabel("t (s)")
    ax_s.set_ylabel("speed (m/s)")
    ax_s.set_title(
        f"speed step: rise {s.rise_time:.2f} s (10-90 %), steady {s.steady_speed:.3f} m/s"
    )
    ax_s.legend(fontsize=7)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tyre_validation(result: ValidationResult, path: Path, grid: TyreGrid) -> Path:
    """Four panels of the tyre-model circles (validate-model --tyre): yaw-rate gain and CoG
    sideslip against speed on the highest mu, with the linear single-track model (and the
    textbook one without the drive's yaw damping); steady lateral acceleration against the
    no-slip demand (saturation); yaw-rate error against lateral acceleration; `grid` gives
    the linear range and the tolerance drawn. PNG at `path`."""
    st = result.single_track
    if st is None or not result.tyre_circles:
        raise ValueError("plot_tyre_validation needs a result with tyre circles")
    circles = [c for c in result.tyre_circles if c.circle.failed is None]
    mus = sorted({c.circle.mu for c in circles}, reverse=True)
    deltas = sorted({c.circle.delta for c in circles})
    cmap = plt.get_cmap("plasma")
    color = {d: cmap(0.85 * i / max(len(deltas) - 1, 1)) for i, d in enumerate(deltas)}
    top = [c for c in circles if c.circle.mu == mus[0]] if mus else []
    v_line = np.linspace(0.05, max((c.circle.cog_speed for c in top), default=1.0) * 1.05, 100)

    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), constrained_layout=True)
    ax_r, ax_b, ax_a, ax_e = axes.ravel()
    for d in deltas:
        sel = [c for c in top if c.circle.delta == d]
        if not sel:
            continue
        steer = sel[0].delta_axle
        lin = np.array([st.steady_state(v, steer) for v in v_line])
        text = np.array([st.steady_state(v, steer, drive=False) for v in v_line])
        ax_r.plot(v_line, lin[:, 0] / steer, color=color[d], lw=1)
        ax_r.plot(v_line, text[:, 0] / steer, color=color[d], lw=0.8, ls="--")
        ax_b.plot(v_line, np.degrees(lin[:, 1]), color=color[d], lw=1)
        for c in sel:
            mk = "o" if c.steady else "x"
            ax_r.plot(c.circle.cog_speed, c.circle.yaw_rate / steer, mk, color=color[d], ms=5)
            ax_b.plot(c.circle.cog_speed, c.circle.sideslip_deg, mk, color=color[d], ms=5)
        ax_r.plot([], [], "o-", color=color[d], label=f"delta {d:g} rad")
    ax_r.plot(v_line, v_line / (st.l_f + st.l_r), color="0.5", ls=":", lw=0.8, label="v / L")
    ax_r.plot([], [], color="0.3", lw=1, label="single track + drive yaw damping")
    ax_r.plot([], [], color="0.3", lw=0.8, ls="--", label="textbook single track")
    ax_r.set_xlabel("CoG speed (m/s)")
    ax_r.set_ylabel("yaw rate / axle steer angle (1/s)")
    ax_r.set_title(
        f"yaw-rate gain, mu {mus[0]:g}: K_us = {st.understeer_gradient:.4f} s^2/m"
        if mus
        else "yaw-rate gain"
    )
    ax_r.legend(fontsize=7)
    ax_b.axhline(0.0, color="0.5", lw=0.8)
    ax_b.set_xlabel("CoG speed (m/s)")
    ax_b.set_ylabel("CoG sideslip beta (deg)")
    ax_b.set_title("sideslip: markers MuJoCo (x: not steady), lines single track")

    markers = ("o", "s", "^", "D")
    for i, mu in enumerate(mus):
        for c in (c for c in circles if c.circle.mu == mu and c.steady):
            kw = dict(marker=markers[i % len(markers)], color=color[c.circle.delta], ms=5)
            ax_a.plot(c.circle.grip_use, c.lateral_accel_mu_g, ls="none", **kw)
            ax_e.plot(c.lateral_accel_mu_g, 100 * c.yaw_rate_error, ls="none", **kw)
        ax_a.plot([], [], markers[i % len(markers)], color="0.4", ls="none", label=f"mu {mu:g}")
    hi = max((c.circle.grip_use for c in circles), default=1.0)
    ax_a.plot([0, hi], [0, hi], color="0.5", ls=":", lw=0.8, label="no slip")
    ax_a.axhline(1.0, color="tab:red", ls="--", lw=0.8, label="mu g")
    ax_a.axhspan(0, grid.linear_limit, color="tab:green", alpha=0.12, label="linear range")
    ax_a.set_xlim(0, hi * 1.05)
    ax_a.set_ylim(0, 1.1)
    ax_a.set_xlabel("no-slip demand v^2 tan(delta) / (L mu g)")
    ax_a.set_ylabel("steady lateral acceleration / (mu g)")
    ax_a.set_title("saturation")
    ax_a.legend(fontsize=7)
    tol = 100 * grid.yaw_rate_tol
    ax_e.axhspan(-tol, tol, color="tab:green", alpha=0.15, label=f"+-{tol:g} % (target)")
    ax_e.axvline(grid.linear_limit, color="0.5", ls=":", lw=0.8)
    ax_e.axhline(0.0, color="0.5", lw=0.8)
    ax_e.set_xlabel("steady lateral acceleration / (mu g)")
    ax_e.set_ylabel("yaw rate vs linear single track (%)")
    ax_e.set_title("linear range and beyond")
    ax_e.legend(fontsize=7)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
