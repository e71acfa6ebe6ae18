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
from ilc.lmi import GainCheck, LMIResult, check_gains, ilc_vertices, resolve_solvers, synthesize
from ilc.objective import (
    ChannelDesign,
    DesignObjective,
    LagRange,
    channel_gains,
    sector_channels,
)
from ilc.sectors import Sector, SectorPartition, make_partition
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
    channels: (speed, yaw) designs of the objective (ilc.objective), None for the LMI's
    analytic centre. lead: (2,) s, the designed lead per input row. gain_check: Lemma 2
    with these gains fixed (the objective's gains are inside the LMI set), None for the
    analytic centre (inside by construction).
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
    channels: tuple[ChannelDesign, ChannelDesign] | None = None
    lead: np.ndarray | None = None
    gain_check: GainCheck | None = None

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
                **(
                    {}
                    if self.channels is None
                    else {
                        "lead": self.lead,
                        "channels": [c.to_dict() for c in self.channels],
                        "lemma2_check": {
                            "t": self.gain_check.t,
                            "max_eig": self.gain_check.max_eig,
                            "holds": self.gain_check.holds,
                        },
                    }
                ),
            }
        )


@dataclass(frozen=True)
class Design:
    """Gains for every sector of a partition, designed by Lemma `lemma` (2 or 3)."""

    lemma: int
    partition: SectorPartition
    sectors: tuple[SectorDesign, ...]
    objective: DesignObjective | None = None
    lag: LagRange | None = None

    @property
    def solver(self) -> str:
        """The solver(s) used, e.g. 'CLARABEL' ('CLARABEL+SCS' if a sector fell back)."""
        names = sorted({s.solver for s in self.sectors})
        return "+".join(names)

    @property
    def schedule(self) -> GainSchedule:
        """The gains as the switched schedule of ilc.update, K1, K2 (sector, 2, 3)."""
        lead = None
        if self.objective is not None:
            lead = np.stack([s.lead for s in self.sectors])
        return GainSchedule(
            np.stack([s.K1 for s in self.sectors]),
            np.stack([s.K2 for s in self.sectors]),
            lead=lead,
        )

    @property
    def objective_value(self) -> float | None:
        """The objective's gamma: the worst contraction per trial over the learning band,
        over every sector and learnable channel (re-checked value); None for the centre."""
        if self.objective is None:
            return None
        vals = [c.gamma_check for s in self.sectors for c in s.channels if c.learnable]
        return max(vals) if vals else 1.0

    @property
    def strictly_feasible(self) -> bool:
        return all(s.strictly_feasible for s in self.sectors)

    def to_dict(self) -> dict:
        """The JSON shape of `jetracer-ilc design --json` (floats rounded to JSON_DECIMALS)."""
        out = {
            "lemma": self.lemma,
            "solver": self.solver,
            "sectors": [s.to_dict() for s in self.sectors],
        }
        if self.objective is not None:
            o = self.objective
            out["objective"] = _r(
                {
                    "kind": "contraction",
                    "value": self.objective_value,
                    "duration": o.duration,
                    "period": o.period,
                    "harmonics": o.harmonics,
                    "decay_per_trial": o.decay_per_trial,
                    "band": [o.w1, min(o.harmonics * o.w1, o.nyquist)],
                    "lag": self.lag.to_dict() if self.lag is not None else None,
                }
            )
        return out


def design_gains(
    n_sectors: int,
    vertices_per_sector: int | None = None,
    vertex_angles: Sequence[float] | None = None,
    lemma: int = 2,
    solver: str | None = None,
    *,
    certify: bool = True,
    objective: DesignObjective | None = None,
    lag: LagRange | None = None,
) -> Design:
    """Design switched gains: the circle split into `n_sectors` equal heading sectors, each
    a polytope of `vertices_per_sector` evenly placed vertices (default 4 for one sector,
    the paper's single polytope, else 1, the centre: ilc.sectors.default_vertices_per_sector)
    or of the given `vertex_angles` (rad, in [0, 2pi), at least one per sector).

    lemma: 2 (eq. 17-18) or 3 (slack form, ilc.lmi docstring). solver: cvxpy solver name,
    default Clarabel with SCS as fallback. certify=False skips the sector certificates.

    objective None: the gains are the analytic centre of the LMI set (ilc.lmi). With an
    objective (ilc.objective, docs/design_objective.md) the LMI fixes the pattern and
    signs, and the objective on the design model `lag` (default: kinematic) sizes every
    entry and the lead; the gains are then re-checked against Lemma 2 (`gain_check`).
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
    import scipy.linalg  # noqa: F401  (loaded before one_blas_thread looks up the BLAS)

    from ilc.noilc import one_blas_thread

    with one_blas_thread():
        # small matrices only: a second BLAS thread never helps and, on a busy machine,
        # its wake-ups doubled the design's time (0.78 s against 0.44 s)
        out = [_design_sector(sec, lemma, solver, certify, objective, lag) for sec in
               partition.sectors]  # fmt: skip
    return Design(
        lemma=int(lemma),
        partition=partition,
        sectors=tuple(out),
        objective=objective,
        lag=(lag if lag is not None else LagRange()) if objective is not None else None,
    )


def _design_sector(
    sec: Sector,
    lemma: int,
    solver: str | None,
    certify: bool,
    objective: DesignObjective | None,
    lag: LagRange | None,
) -> SectorDesign:
    """One sector of design_gains."""
    try:
        res = synthesize(ilc_vertices(sec.vertices), lemma=lemma, solver=solver)
    except JetracerError as exc:
        raise JetracerError(f"sector {sec.index} [{sec.lo:.4f}, {sec.hi:.4f}) rad: {exc}") from None
    K1, K2, channels, lead, check = res.K1, res.K2, None, None, None
    if objective is not None:
        K1, K2, channels, lead, check = _objective_gains(
            res, sec, objective, lag if lag is not None else LagRange(), solver
        )
    cert = certify_sector(K1, K2, sec.lo, sec.hi, sec.vertices, solver=solver) if certify else None
    return SectorDesign(
        index=sec.index,
        lo=sec.lo,
        hi=sec.hi,
        vertices=sec.vertices,
        K1=K1,
        K2=K2,
        margin=res.margin,
        strictly_feasible=res.strictly_feasible,
        certificate=cert,
        solver=res.solver,
        status=res.status,
        lmi=res,
        channels=channels,
        lead=lead,
        gain_check=check,
    )


#: an LMI gain entry below this fraction of the largest counts as zero (the pattern).
PATTERN_TOL = 1e-6


def _objective_gains(res: LMIResult, sec, objective: DesignObjective, lag: LagRange, solver):
    """The objective's gains inside the LMI's pattern: the speed channel along the
    direction of the LMI's K2 position entries (absent when they are zero: two or more
    vertices per sector), the yaw channel where K2[1, 2] is non-zero."""
    scale = max(np.abs(res.K2).max(), 1e-300)
    pos = res.K2[0, :2]
    theta_c = None
    if np.abs(pos).max() > PATTERN_TOL * scale:
        theta_c = float(np.arctan2(pos[1], pos[0]))
    learn_theta = abs(res.K2[1, 2]) > PATTERN_TOL * scale
    solvers = resolve_solvers(solver)
    speed, yaw = sector_channels(
        sec.lo, sec.hi, sec.vertices, theta_c, learn_theta, objective, lag, solvers
    )
    K1, K2, lead = channel_gains(theta_c, speed, yaw)
    if not (np.abs(K2).max() > 0):
        raise JetracerError(
            "the design objective learns nothing in this sector (every channel grows at some "
            "frequency for any k > 0 on this design model); use more sectors or a lead"
        )
    check = check_gains(ilc_vertices(sec.vertices), K1, K2, solver)
    if not check.holds:
        raise JetracerError(
            f"the objective's gains fail the Lemma 2 re-check (t = {check.t:.3g}, largest "
            f"eigenvalue {check.max_eig:.3g}); try solver='SCS'"
        )
    return K1, K2, (speed, yaw), lead, check
