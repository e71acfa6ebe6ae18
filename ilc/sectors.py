"""Heading sectors: the circle split into N equal sectors, each a polytope of LPV vertices.

Sector i covers [i*2pi/N, (i+1)*2pi/N). Its polytope has M vertices at the angles
lo + w*(j + 0.5)/M, j = 0..M-1 (w = 2pi/N), or an explicit list of angles inside it.
N=1, M=4 (the default for one sector) gives {pi/4, 3pi/4, 5pi/4, 7pi/4} (the paper's single
polytope); N=4, M=1 the quadrant centres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ilc.errors import JetracerError

TWO_PI = 2.0 * np.pi
#: most sectors of a partition (1 deg each); each is one LMI design, ~0.1 s
MAX_SECTORS = 360
#: most vertices of one sector's polytope (one LMI block each). Measured (`jetracer-ilc
#: design --sectors 1`): 8 vertices take 3 s under Lemma 2 and 57 s under Lemma 3, 16 take
#: 47 s and more than 400 s; the paper uses 4, docs/design_study.md up to 5
MAX_VERTICES_PER_SECTOR = 8
#: most vertices of a whole partition: 360 one-vertex sectors take 45 s (Lemma 2)
MAX_VERTICES = 360
#: largest design, the sum over sectors of their vertices squared: a sector's solve time
#: grows about as its vertices squared (Lemma 2, measured: 0.12 s with one vertex, 3.5 s
#: with eight), so 360 is what 360 one-vertex sectors cost, 45 s. Lemma 3 costs more at
#: the cap: 5 sectors of 8 vertices (size 320) take 4 s under Lemma 2, 159 s under Lemma 3
MAX_DESIGN_SIZE = 360


def sector_index(theta: np.ndarray | float, n_sectors: int) -> np.ndarray:
    """Index of the sector holding each heading theta (rad, any winding), as int array.

    Floor division (exact in floating point, unlike floor(theta / w), which rounds a heading
    just below a boundary up into the next sector); `sector_of` is the same for one float.
    """
    wrapped = np.mod(np.asarray(theta, dtype=float), TWO_PI)
    idx = np.floor_divide(wrapped, TWO_PI / n_sectors).astype(int)
    # mod can return exactly 2pi for tiny negative inputs; fold it back into sector N-1.
    return np.minimum(idx, n_sectors - 1)


def sector_of(theta: float, n_sectors: int) -> int:
    """`sector_index` of one heading (rad), without numpy's per-call cost (the plants' loop)."""
    return min(int((float(theta) % TWO_PI) // (TWO_PI / n_sectors)), n_sectors - 1)


@dataclass(frozen=True)
class Sector:
    """One heading sector [lo, hi) (rad) and the vertex headings of its polytope (rad)."""

    index: int
    lo: float
    hi: float
    vertices: tuple[float, ...]


@dataclass(frozen=True)
class SectorPartition:
    """The circle split into `n_sectors` equal sectors with their polytope vertices."""

    sectors: tuple[Sector, ...]

    @property
    def n_sectors(self) -> int:
        return len(self.sectors)

    def index(self, theta: np.ndarray | float) -> np.ndarray:
        """Sector index of each heading (rad)."""
        return sector_index(theta, self.n_sectors)


def default_vertices_per_sector(n_sectors: int) -> int:
    """The vertices of each sector when neither their number nor their angles are given: 4
    for one sector (the paper's single polytope), else 1, the sector's centre (two or more
    vertices in a sector force zero position gains, docs/design_study.md)."""
    return 4 if n_sectors == 1 else 1


def make_partition(
    n_sectors: int,
    vertices_per_sector: int | None = None,
    vertex_angles: list[float] | None = None,
) -> SectorPartition:
    """Build the partition; `vertex_angles` (rad) are sorted into their sectors.

    With explicit angles every sector must receive at least one and every angle must lie in
    [0, 2pi). Without either option, `default_vertices_per_sector` evenly placed vertices.
    The one check of the sector keys: the scenario check (sim.scenario.config.resolve) calls it.
    """
    if isinstance(n_sectors, bool) or not isinstance(n_sectors, int | np.integer):
        raise JetracerError(f"sectors must be an integer >= 1, got {n_sectors!r}")
    if not 1 <= n_sectors <= MAX_SECTORS:
        raise JetracerError(f"sectors must lie in [1, {MAX_SECTORS}], got {n_sectors}")
    if vertices_per_sector is not None and vertex_angles is not None:
        raise JetracerError("give either vertices_per_sector or vertex_angles, not both")
    w = TWO_PI / n_sectors
    bounds = [(i * w, (i + 1) * w) for i in range(n_sectors)]
    if vertex_angles is not None:
        angles = [float(a) for a in vertex_angles]
        if len(angles) > MAX_VERTICES:
            raise JetracerError(
                f"vertex_angles holds {len(angles)} angles; at most {MAX_VERTICES} (one LMI block "
                "each)"
            )
        per: list[list[float]] = [[] for _ in range(n_sectors)]
        for a in angles:
            if not np.isfinite(a) or a < 0.0 or a >= TWO_PI:
                raise JetracerError(
                    f"vertex angle {a} rad is outside [0, 2pi); give angles in radians"
                )
            per[int(sector_index(a, n_sectors))].append(a)
        for i, vs in enumerate(per):
            if not vs:
                lo, hi = bounds[i]
                raise JetracerError(
                    f"sector {i} [{lo:.4f}, {hi:.4f}) rad has no vertex angle; "
                    "give at least one angle inside every sector"
                )
            if len(vs) > MAX_VERTICES_PER_SECTOR:
                raise JetracerError(
                    f"sector {i} holds {len(vs)} of the vertex_angles; at most "
                    f"{MAX_VERTICES_PER_SECTOR} per sector (the LMI's cost grows steeply "
                    "with them): give fewer angles or more sectors"
                )
        verts = [tuple(sorted(v)) for v in per]
    else:
        m = vertices_per_sector
        if m is None:
            m = default_vertices_per_sector(n_sectors)
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
            raise JetracerError(f"vertices_per_sector must be an integer >= 1, got {m!r}")
        if m > MAX_VERTICES_PER_SECTOR:
            raise JetracerError(
                f"vertices_per_sector must be at most {MAX_VERTICES_PER_SECTOR}, got {m}"
            )
        verts = [tuple(lo + w * (j + 0.5) / m for j in range(m)) for lo, _ in bounds]
    size = sum(len(v) ** 2 for v in verts)
    if size > MAX_DESIGN_SIZE:
        raise JetracerError(
            f"{n_sectors} sectors with {max(len(v) for v in verts)} vertices at most: the "
            f"design's size (the sum of each sector's vertices squared) is {size}; at most "
            f"{MAX_DESIGN_SIZE}, the cost of {MAX_DESIGN_SIZE} one-vertex sectors (45 s): use "
            "fewer sectors or vertices"
        )
    return SectorPartition(tuple(Sector(i, lo, hi, verts[i]) for i, (lo, hi) in enumerate(bounds)))
