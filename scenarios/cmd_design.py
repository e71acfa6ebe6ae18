"""`jetracer-ilc design`: LMI gains per heading sector, with margins and certificates.

    jetracer-ilc design --sectors 4                      # the paper's quadrant controllers
    jetracer-ilc design --sectors 1 --vertices-per-sector 4   # the paper's single polytope
    jetracer-ilc design --sectors 2 --vertex-angles 0.5,2.0,4.0 --lemma 3 --json

Angles are in radians, in [0, 2pi); every sector needs at least one.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import TYPE_CHECKING

from ilc.errors import JetracerError

if TYPE_CHECKING:  # numpy and the design stack (cvxpy, scipy) load when a design runs
    import numpy as np

    from ilc.design import Design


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


def format_design(design: Design) -> str:
    """A readable table: K1, K2 (rows v, omega; columns x, y, theta) per sector, margin and
    certificate summary."""
    lines = [
        f"Lemma {design.lemma} design, {len(design.sectors)} sector(s), solver {design.solver}",
        "gains: rows (v, omega), columns (x, y, theta)",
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
    from ilc.design import design_gains

    design = design_gains(
        n, vertices_per_sector=m, vertex_angles=angles, lemma=lemma, solver=args.solver
    )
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
        "--vertices-per-sector", metavar="M", help="evenly placed vertices per sector (default 1)"
    )
    group.add_argument(
        "--vertex-angles", metavar="A,B,...", help="explicit vertex headings, radians"
    )
    p.add_argument("--lemma", default="2", metavar="2|3", help="LMI form (default 2)")
    p.add_argument("--solver", default=None, help="cvxpy solver (default CLARABEL, then SCS)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
