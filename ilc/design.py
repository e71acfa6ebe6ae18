"""Switched ILC gains for the paper's plant: one LMI design per heading sector (Sec. 4).

`design_gains(4)` is the paper's four quadrant controllers (one vertex at each quadrant
centre); `design_gains(1, 4)` its single polytope over {pi/4, 3pi/4, 5pi/4, 7pi/4}. Each
sector gets common gains over its vertices (ilc.lmi) and a sector-level certificate over
its vertices and a heading grid (ilc.certificate). Gains have shape (2, 3): rows (v, omega),
columns (x, y, theta); the schedule stacks them as (sector, 2, 3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ilc.certificate import SectorCertificate, certify_sector
from ilc.errors import JetracerError
from ilc.lmi import LMIResult, ilc_vertices, resolve_solvers, synthesize
from ilc.sectors import SectorPartition, make_partition
from ilc.update import GainSchedule

#: decimals of the floats in to_dict() (absorbs solver noise: results are reproducible).
JSON_DECIMALS = 6


def _r(x: object) -> object:
    """Round floats (also inside lists / dicts) to JSON_DECIMALS; -0.0 becomes 0.0."""
    if isinstance(x, dict):
        return {k: _r(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_r(v) for v in x]
    if isinstance(x, np.ndarray):
        return _r(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        v = float(x)
        if not np.isfinite(v):
            return str(v)
        return round(v, JSON_DECIMALS) + 0.0
    return x


@dataclass(frozen=True)
class SectorDesign:
    """The design of one heading sector [lo, hi) (rad) with polytope vertices (rad).

    K1, K2: (2, 3). margin: LMI margin t* (ilc.lmi normalisation; <= MARGIN_TOL: only
    non-strictly feasible). strictly_feasible: margin > ilc.lmi.MARGIN_TOL.
    certificate: independent checks over the sector. lmi: the full synthesis result.
    """

    index: int
    lo: float
    hi: float
    vertices: tuple[float, ...]
    K1: np.ndarray
    K2: np.ndarray
    margin: float
    strictly_feasible: bool
    certificate: SectorCertificate | None
    solver: str
    status: str
    lmi: LMIResult

    def to_dict(self) -> dict:
        """index, lo, hi, vertices, K1, K2, margin, strictly_feasible, certificate (the
        JSON shape of issue 2; LMI diagnostics stay on `lmi`)."""
        cert = None if self.certificate is None else self.certificate.to_dict()
        return _r(
            {
                "index": self.index,
                "lo": self.lo,
                "hi": self.hi,
                "vertices": list(self.vertices),
                "K1": self.K1,
                "K2": self.K2,
                "margin": self.margin,
                "strictly_feasible": self.strictly_feasible,
                "certificate": cert,
            }
        )


@dataclass(frozen=True)
class Design:
    """Gains for every sector of a partition, designed by Lemma `lemma` (2 or 3)."""

    lemma: int
    partition: SectorPartition
    sectors: tuple[SectorDesign, ...]

    @property
    def solver(self) -> str:
        """The solver(s) used, e.g. 'CLARABEL' ('CLARABEL+SCS' if a sector fell back)."""
        names = sorted({s.solver for s in self.sectors})
        return "+".join(names)

    @property
    def schedule(self) -> GainSchedule:
        """The gains as the switched schedule of ilc.update, K1, K2 (sector, 2, 3)."""
        return GainSchedule(
            np.stack([s.K1 for s in self.sectors]), np.stack([s.K2 for s in self.sectors])
        )

    @property
    def strictly_feasible(self) -> bool:
        return all(s.strictly_feasible for s in self.sectors)

    def to_dict(self) -> dict:
        """The JSON shape of `jetracer-ilc design --json` (floats rounded to JSON_DECIMALS)."""
        return {
            "lemma": self.lemma,
            "solver": self.solver,
            "sectors": [s.to_dict() for s in self.sectors],
        }


def design_gains(
    n_sectors: int,
    vertices_per_sector: int | None = None,
    vertex_angles: Sequence[float] | None = None,
    lemma: int = 2,
    solver: str | None = None,
    *,
    certify: bool = True,
) -> Design:
    """Design switched gains: the circle split into `n_sectors` equal heading sectors, each
    a polytope of `vertices_per_sector` evenly placed vertices (default 1, the centre) or of
    the given `vertex_angles` (rad, in [0, 2pi), at least one per sector).

    lemma: 2 (eq. 17-18) or 3 (slack form, ilc.lmi docstring). solver: cvxpy solver name,
    default Clarabel with SCS as fallback. certify=False skips the sector certificates.
    Raises JetracerError for bad arguments and for a truly infeasible sector.
    """
    if isinstance(lemma, bool) or lemma not in (2, 3):
        raise JetracerError(f"lemma must be 2 or 3, got {lemma!r}")
    resolve_solvers(solver)  # a bad solver name fails before any sector is designed
    partition = make_partition(
        n_sectors,
        vertices_per_sector,
        None if vertex_angles is None else list(vertex_angles),
    )
    out = []
    for sec in partition.sectors:
        try:
            res = synthesize(ilc_vertices(sec.vertices), lemma=lemma, solver=solver)
        except JetracerError as exc:
            raise JetracerError(
                f"sector {sec.index} [{sec.lo:.4f}, {sec.hi:.4f}) rad: {exc}"
            ) from None
        cert = (
            certify_sector(res.K1, res.K2, sec.lo, sec.hi, sec.vertices, solver=solver)
            if certify
            else None
        )
        out.append(
            SectorDesign(
                index=sec.index,
                lo=sec.lo,
                hi=sec.hi,
                vertices=sec.vertices,
                K1=res.K1,
                K2=res.K2,
                margin=res.margin,
                strictly_feasible=res.strictly_feasible,
                certificate=cert,
                solver=res.solver,
                status=res.status,
                lmi=res,
            )
        )
    return Design(lemma=int(lemma), partition=partition, sectors=tuple(out))
