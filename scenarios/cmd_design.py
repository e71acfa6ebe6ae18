"""`jetracer-ilc design`: LMI gains per heading sector, with margins and certificates.

    jetracer-ilc design --sectors 4                      # the paper's quadrant controllers
    jetracer-ilc design --sectors 1 --vertices-per-sector 4   # the paper's single polytope
    jetracer-ilc design --sectors 2 --vertex-angles 0.5,2.0,4.0 --lemma 3 --json
    jetracer-ilc design --sectors 4 --model lag --duration 28   # the MuJoCo car, ellipse_slow
    jetracer-ilc design --sectors 4 --objective centre          # the LMI's analytic centre

A design is solved once and then read from the design cache (sim/run/design_cache.py; the
first line on stderr says which); --no-cache solves it again and stores nothing.
Angles are in radians, in [0, 2pi); every sector needs at least one. The gains are sized
by the design objective (ilc/objective.py, docs/design_objective.md) for a trial of
--duration s sampled every --period s on the --model design model; --objective centre
prints the LMI's analytic centre instead.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING

from ilc.errors import JetracerError

if TYPE_CHECKING:  # numpy and the design stack (cvxpy, scipy) load when a design runs
    import numpy as np

    from ilc.design import Design
    from ilc.objective import ChannelDesign


def _int_arg(name: str, text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise JetracerError(f"{name} must be an integer >= 1, got {text!r}") from None
    if not math.isfinite(value) or value != int(value) or value < 1:
        raise JetracerError(f"{name} must be an integer >= 1, got {text!r}")
    return int(value)


def _angles_arg(text: str) -> list[float]:
    parts = [p.strip() for p in text.split(",")]
    if not text.strip() or any(p == "" for p in parts):
        raise JetracerError(
            f"--vertex-angles needs comma-separated angles in radians, got {text!r}"
        )
    out = []
    for p in parts:
        try:
            a = float(p)
        except ValueError:
            raise JetracerError(
                f"--vertex-angles: {p!r} is not a number (give radians, e.g. 0.785,2.356)"
            ) from None
        if not math.isfinite(a) or a < 0.0 or a >= 2.0 * math.pi:
            raise JetracerError(f"--vertex-angles: {p} rad is outside [0, 2pi)")
        out.append(a)
    return out


def _lemma_arg(text: str) -> int:
    if text.strip() not in ("2", "3"):
        raise JetracerError(f"--lemma must be 2 or 3, got {text!r}")
    return int(text)


def _matrix_lines(name: str, K: np.ndarray) -> list[str]:
    import numpy as np

    rows = [" ".join(f"{round(v, 4) + 0.0:+8.4f}" for v in row) for row in np.asarray(K)]
    pad = " " * (len(name) + 3)
    return [f"{name} = [{rows[0]}]"] + [f"{pad}[{r}]" for r in rows[1:]]


def _positive(name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise JetracerError(f"{name} must be a number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise JetracerError(f"{name} must be a number > 0, got {text!r}")
    return value


def _range_arg(name: str, text: str) -> tuple[float, float]:
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise JetracerError(f"{name} takes LO,HI or one value, got {text!r}") from None
    if len(values) not in (1, 2) or not all(math.isfinite(v) for v in values):
        raise JetracerError(f"{name} takes LO,HI or one value, got {text!r}")
    lo, hi = values[0], values[-1]
    if lo > hi:
        raise JetracerError(f"{name}: LO must be <= HI, got {text!r}")
    return lo, hi


def channel_line(c: ChannelDesign) -> str:
    """One channel of the objective in words."""
    if not c.learnable:
        return f"{c.name} channel: not learned (the LMI's pattern or (J2) leaves it out)"
    if c.k == 0.0:
        return f"{c.name} channel: k = 0 (some frequency would grow for every k > 0 on this model)"
    return (
        f"{c.name} channel: k {c.k:.4f}, c {c.c:.4g} 1/s, lead {c.lead} sample(s) "
        f"({c.lead_s:.3g} s): contraction per trial <= {c.gamma_check:.4f} over the band "
        f"({c.contraction_w1:.4f} at w1), largest |T| over all frequencies "
        f"{c.growth_check:.6f}, current-trial bandwidth {c.bandwidth:.4g} rad/s "
        f"(decay {c.decay:.4g} 1/s)"
    )


def objective_lines(design: Design) -> list[str]:
    """The objective's value and what it means per channel (issue 13)."""
    o, lag = design.objective, design.lag
    if o is None:
        return ["gains: the analytic centre of the LMI set (no design objective)"]
    if lag is None or lag.kinematic:
        model = "kinematic (the paper's LPV model)"
    else:
        model = (
            f"lag (tau_v {lag.tau_v[0]:g}..{lag.tau_v[1]:g} s, delay {lag.delay_v[0]:g}.."
            f"{lag.delay_v[1]:g} s, tau_delta {lag.tau_delta[0]:g}..{lag.tau_delta[1]:g} s, "
            f"yaw gain {lag.yaw_gain[0]:g}..{lag.yaw_gain[1]:g})"
        )
    hi = min(o.harmonics * o.w1, o.nyquist)
    lines = [
        f"objective: contraction; design model {model}",
        f"  trial T = {o.duration:.4g} s, period {o.period:g} s, learning band "
        f"{o.w1:.4g}..{hi:.4g} rad/s ({o.harmonics} harmonics), decay rate {o.alpha:.4g} 1/s",
        f"  objective value gamma = {design.objective_value:.4f}: the worst contraction of a "
        "learnable error component per trial over the band, every sector and channel",
    ]
    if lag is not None and not lag.kinematic:
        lagv = lag.tau_v[1] + lag.delay_v[1]
        lines.append(
            f"  rectified start (ilc.options.start_window default, from rest): h = 4 (tau_v + "
            f"delay_v) v(0) / v_peak = {4 * lagv:.4g} s x v(0) / v_peak"
        )
    return lines


def format_design(design: Design) -> str:
    """A readable table: K1, K2 (rows v, omega; columns x, y, theta) per sector, margin and
    certificate summary."""
    lines = [
        f"Lemma {design.lemma} design, {len(design.sectors)} sector(s), solver {design.solver}",
        "gains: rows (v, omega), columns (x, y, theta)",
        *objective_lines(design),
    ]
    for s in design.sectors:
        verts = ", ".join(f"{v:.4f}" for v in s.vertices)
        lines.append("")
        lines.append(f"sector {s.index}  [{s.lo:.4f}, {s.hi:.4f}) rad  vertices {verts}")
        k1, k2 = _matrix_lines("K1", s.K1), _matrix_lines("K2", s.K2)
        width = max(len(x) for x in k1)
        lines += [f"  {a:<{width}}   {b}" for a, b in zip(k1, k2, strict=True)]
        feas = "strictly feasible" if s.strictly_feasible else "NOT strictly feasible"
        lmi = s.lmi
        removed = ",".join(str(d) for d in lmi.removed_dims)
        eps = f", eps {lmi.eps:g}" if lmi.eps is not None else ""
        lines.append(
            f"  margin {max(s.margin, 0.0):.3g} ({feas}); face margin {lmi.face_margin:.3g} "
            f"after removing {removed} direction(s) per vertex{eps}; {s.status}"
        )
        if s.channels is not None:
            lines += [f"  {channel_line(c)}" for c in s.channels]
            chk = s.gain_check
            lines.append(
                f"  Lemma 2 with these gains fixed: {'holds' if chk.holds else 'FAILS'} "
                f"(t = {chk.t:.3g}, largest LMI eigenvalue {chk.max_eig:.2g}, non-strict)"
            )
        c = s.certificate
        if c is not None:
            rank = "holds" if c.rank_condition else "fails"
            stable = "certified" if c.stable_along_pass else "NOT certified"
            lines.append(
                f"  certificate: rank condition {rank}; rho_learning {c.rho_learning:.6f}; "
                f"max rho G {c.max_rho_G:.6f}; stability along the pass {stable}"
            )
    certs = [s.certificate for s in design.sectors if s.certificate is not None]
    if certs:
        lines.append("")
        lines.append(f"sector 0 in words: {certs[0].explanation}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Parse the arguments (user errors -> JetracerError), design, print."""
    n = _int_arg("--sectors", args.sectors)
    m = (
        None
        if args.vertices_per_sector is None
        else _int_arg("--vertices-per-sector", args.vertices_per_sector)
    )
    angles = None if args.vertex_angles is None else _angles_arg(args.vertex_angles)
    lemma = _lemma_arg(args.lemma)
    if args.objective not in ("contraction", "centre"):
        raise JetracerError(f"--objective must be contraction or centre, got {args.objective!r}")
    if args.model not in ("kinematic", "lag"):
        raise JetracerError(f"--model must be kinematic or lag, got {args.model!r}")
    lag_args = {k: getattr(args, k) for k in ("tau_v", "delay_v", "tau_delta", "yaw_gain")}
    if args.model == "kinematic" and any(v is not None for v in lag_args.values()):
        raise JetracerError("--tau-v, --delay-v, --tau-delta, --yaw-gain need --model lag")
    duration = _positive("--duration", args.duration)
    period = _positive("--period", args.period or ("0.06" if args.model == "lag" else "0.02"))
    harmonics = _int_arg("--harmonics", args.harmonics)
    from ilc.objective import DesignObjective, LagRange
    from sim.run.design_cache import design as cached_design
    from sim.scenario.config import MUJOCO_LAG

    objective = lag = None
    if args.objective == "contraction":
        objective = DesignObjective(duration, period, harmonics=harmonics)
        if args.model == "lag":
            box = {
                k: MUJOCO_LAG[k] if v is None else _range_arg(f"--{k.replace('_', '-')}", v)
                for k, v in lag_args.items()
            }
            lag = LagRange(**box)
        else:
            lag = LagRange()
    design, outcome = cached_design(
        n,
        vertices_per_sector=m,
        vertex_angles=angles,
        lemma=lemma,
        solver=args.solver,
        objective=objective,
        lag=lag,
        use_cache=not args.no_cache,
    )
    sys.stderr.write(outcome.line() + "\n")
    if args.json:
        print(json.dumps(design.to_dict()))
    else:
        print(format_design(design))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `design` subcommand."""
    p = subparsers.add_parser(
        "design",
        help="design switched ILC gains by LMI (Lemma 2 or 3) and certify them",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--sectors", required=True, metavar="N", help="number of heading sectors")
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--vertices-per-sector",
        metavar="M",
        help="evenly placed vertices per sector (default 4 for N = 1, the paper's single "
        "polytope, else 1)",
    )
    group.add_argument(
        "--vertex-angles", metavar="A,B,...", help="explicit vertex headings, radians"
    )
    p.add_argument("--lemma", default="2", metavar="2|3", help="LMI form (default 2)")
    p.add_argument(
        "--objective",
        default="contraction",
        metavar="contraction|centre",
        help="size the gains by the design objective (default) or take the LMI's centre",
    )
    p.add_argument(
        "--model",
        default="kinematic",
        metavar="kinematic|lag",
        help="design model: the paper's (default) or with the MuJoCo car's lags",
    )
    p.add_argument(
        "--duration", default=str(2 * math.pi), metavar="T", help="trial length, s (2 pi)"
    )
    p.add_argument(
        "--period", default=None, metavar="DT", help="control period, s (0.02; lag: 0.06)"
    )
    p.add_argument("--harmonics", default="10", metavar="H", help="learning band, harmonics")
    for key, unit in (("tau-v", "s"), ("delay-v", "s"), ("tau-delta", "s"), ("yaw-gain", "")):
        p.add_argument(
            f"--{key}",
            default=None,
            metavar="LO,HI",
            dest=key.replace("-", "_"),
            help=f"lag box {key} {unit} (default: the MuJoCo car's, "
            "sim.scenario.config.MUJOCO_LAG)",
        )
    p.add_argument("--solver", default=None, help="cvxpy solver (default CLARABEL, then SCS)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="solve even if the design cache has this design, and do not store it",
    )
    p.set_defaults(func=run)
