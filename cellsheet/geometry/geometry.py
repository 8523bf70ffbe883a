"""Voronoi products of one configuration, each computed the first time it is asked for.

Points of the tessellation: the real cells, their periodic images within the boundary margin,
the ghosts, and the ghosts' images. Every product is derived from one Delaunay triangulation
of that set (its dual is the Voronoi diagram), with whole-array numpy only.

Products (the names rules list in ``needs``):

``areas``         Voronoi area of each cell (its true periodic area).
``neighbours``    directed edges i -> j between cells sharing a Voronoi edge of non-zero length,
                  with separation vectors r_i - r_j (minimum image across the seam).
``coordination``  number of such neighbours (ghosts excluded).
``centroids``     centroid of each Voronoi polygon.
``vertices``      furthest Voronoi vertex of each cell and its distance from the particle.
``front_ghosts``  g_i: normalised sum of vectors from the centroid to the front ghosts it touches.
``polygons``      every cell's polygon, counter-clockwise, as a ragged array.
"""

from __future__ import annotations

from functools import cached_property

import attrs
import numpy as np

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..boundary import Boundary, Ghosts
from ..errors import NumericalInstabilityError
from .triangulation import circumcenters, delaunay

PRODUCTS = ("areas", "neighbours", "coordination", "centroids", "vertices", "front_ghosts",
            "polygons", "ghosts")

def sum_per_cell(rows: np.ndarray, vectors: np.ndarray, n: int) -> np.ndarray:
    """(n, 2) sums of ``vectors`` (E, 2) grouped by ``rows`` (E,): the whole-array form of
    "for each edge i -> j, add to cell i"."""
    return np.column_stack([np.bincount(rows, weights=vectors[:, 0], minlength=n),
                            np.bincount(rows, weights=vectors[:, 1], minlength=n)])


# A Voronoi edge shorter than this (µm) is a degenerate contact of cocircular points
# (square lattice), not a shared edge.
DEGENERATE_EDGE = 1e-9


class Geometry:
    """Lazy Voronoi geometry of ``positions`` (N, 2) inside ``boundary``."""

    def __init__(self, positions: np.ndarray, boundary: "Boundary", *, ids=None,
                 step: int | None = None):
        self.positions = np.asarray(positions, dtype=np.float64)
        self.boundary = boundary
        self.n = len(self.positions)
        self.ids = np.arange(self.n) if ids is None else np.asarray(ids)  # for error messages
        self.step = step
        self.computed: list[str] = []  # which products were built, in order (for tests/profiles)

    def _mark(self, name: str) -> None:
        self.computed.append(name)

    # -- construction ------------------------------------------------------------------
    @cached_property
    def ghosts(self) -> "Ghosts":
        self._mark("ghosts")
        return self.boundary.ghosts(self.positions)

    @cached_property
    def _mesh(self):
        """Extended point set, owners, triangles and circumcentres."""
        self._mark("triangulation")
        b = self.boundary
        g = self.ghosts
        pts = np.concatenate([self.positions, g.points])
        ext, src = b.periodic_images(pts)
        n = self.n
        owner = np.where(src < n, src, -1)  # real cell index, or -1 for ghosts
        ghost_index = np.where(src >= n, src - n, -1)
        tris = delaunay(ext, b.backend)
        present = np.zeros(len(ext), dtype=bool)
        present[tris.ravel()] = True
        if n and not present[:n].all():
            self._lost(np.flatnonzero(~present[:n]))
        cc, _ = circumcenters(ext, tris)
        return ext, owner, ghost_index, tris, cc

    def _lost(self, rows: np.ndarray) -> None:
        """A cell in no Delaunay triangle has no Voronoi region: it coincides with another
        point (or the whole set is degenerate). Fail clearly instead of giving it area 0."""
        k = int(rows[0])
        d = np.hypot(*(self.positions - self.positions[k]).T)
        d[k] = np.inf
        other = int(np.argmin(d)) if self.n > 1 else None
        cause = (f"it coincides with cell {int(self.ids[other])} (distance {d[other]:.3g} µm)"
                 if other is not None else "the tessellation is degenerate")
        raise NumericalInstabilityError(f"cell has no Voronoi region: {cause}", step=self.step,
                                        cell=int(self.ids[k]))

    @cached_property
    def _corners(self):
        """One row per (triangle, corner) whose corner is an original real cell:
        cell p, next vertex q, previous vertex r (counter-clockwise), triangle t."""
        ext, owner, _, tris, _ = self._mesh
        n = self.n
        t = np.repeat(np.arange(len(tris)), 3)
        k = np.tile(np.arange(3), len(tris))
        p = tris[t, k]
        q = tris[t, (k + 1) % 3]
        r = tris[t, (k + 2) % 3]
        sel = np.flatnonzero(p < n)
        sel = sel[np.argsort(p[sel], kind="stable")]  # grouped by cell: reductions use reduceat
        return p[sel], q[sel], r[sel], t[sel]

    @cached_property
    def _groups(self) -> np.ndarray:
        """Start of each cell's run of corners (every cell has one once the mesh is valid)."""
        p = self._corners[0]
        return np.flatnonzero(np.r_[True, p[1:] != p[:-1]])

    # -- products ----------------------------------------------------------------------
    @cached_property
    def _pieces(self):
        """Signed areas and first moments of the two sub-triangles each corner adds to its
        cell: (p, mid(p,q), c) and (p, c, mid(p,r)). Summed over a cell they give the exact
        polygon area and centroid, obtuse triangles included."""
        ext, _, _, _, cc = self._mesh
        p, q, r, t = self._corners
        xp = ext[p]
        c = cc[t] - xp
        mq = 0.5 * (ext[q] - xp)
        mr = 0.5 * (ext[r] - xp)
        a1 = 0.5 * (mq[:, 0] * c[:, 1] - mq[:, 1] * c[:, 0])
        a2 = 0.5 * (c[:, 0] * mr[:, 1] - c[:, 1] * mr[:, 0])
        m1 = a1[:, None] * (mq + c) / 3.0  # moments relative to the particle
        m2 = a2[:, None] * (c + mr) / 3.0
        return a1 + a2, m1 + m2

    @cached_property
    def areas(self) -> np.ndarray:
        self._mark("areas")
        a, _ = self._pieces
        p = self._corners[0]
        return np.bincount(p, weights=a, minlength=self.n)

    @cached_property
    def centroids(self) -> np.ndarray:
        self._mark("centroids")
        _, m = self._pieces
        p = self._corners[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = sum_per_cell(p, m, self.n) / self.areas[:, None]
        return self.positions + rel

    @cached_property
    def _edges(self):
        """Directed Delaunay edges p -> w of original cells with their dual edge length."""
        ext, _, _, _, cc = self._mesh
        p, q, r, t = self._corners
        k = len(ext)
        key_left = p * k + q  # triangle t lies left of p -> q
        key_right = p * k + r  # triangle t lies right of p -> r
        ol = np.argsort(key_left, kind="stable")
        orr = np.argsort(key_right, kind="stable")
        kl, kr = key_left[ol], key_right[orr]
        # Every interior edge is in both lists exactly once; keep those (hull edges of the
        # extended set never touch an original cell when the margin is adequate).
        if len(kl) == len(kr) and np.array_equal(kl, kr):  # every star closed: the usual case
            src, dst = kl // k, kl % k
            length = np.hypot(*(cc[t[ol]] - cc[t[orr]]).T)
            return src, dst, length
        both = np.intersect1d(kl, kr, assume_unique=True)
        if len(both) < len(kl):  # an edge with a triangle on one side only: an open cell
            lone = np.setdiff1d(kl, both, assume_unique=True)[0] // k
            raise NumericalInstabilityError(
                "cell is on the hull of the tessellation (its Voronoi region is open): the "
                "ghosts do not enclose it; check boundary.r_offset and ghost_spacing",
                step=self.step, cell=int(self.ids[lone]))
        il = ol[np.searchsorted(kl, both)]
        ir = orr[np.searchsorted(kr, both)]
        src = both // k
        dst = both % k
        length = np.hypot(*(cc[t[il]] - cc[t[ir]]).T)
        return src, dst, length

    @cached_property
    def neighbours(self) -> "Neighbours":
        self._mark("neighbours")
        ext, owner, _, _, _ = self._mesh
        src, dst, length = self._edges
        sel = (owner[dst] >= 0) & (length > DEGENERATE_EDGE)
        i, w = src[sel], dst[sel]
        return Neighbours(i=i, j=owner[w], separation=self.positions[i] - ext[w],
                          edge_length=length[sel])

    @cached_property
    def coordination(self) -> np.ndarray:
        self._mark("coordination")
        return np.bincount(self.neighbours.i, minlength=self.n)

    @cached_property
    def vertices(self) -> "FurthestVertex":
        """Furthest Voronoi vertex of each cell (the division axis)."""
        self._mark("vertices")
        ext, _, _, _, cc = self._mesh
        p, _, _, t = self._corners
        d = np.hypot(*(cc[t] - ext[p]).T)
        starts = self._groups
        best = np.maximum.reduceat(d, starts)
        is_best = d == np.repeat(best, np.diff(np.r_[starts, len(d)]))
        idx = np.flatnonzero(is_best)
        rows = idx[np.r_[True, p[idx][1:] != p[idx][:-1]]]  # first furthest corner per cell
        point = np.full((self.n, 2), np.nan)
        dist = np.zeros(self.n)
        point[p[rows]] = cc[t[rows]]
        dist[p[rows]] = d[rows]
        return FurthestVertex(point=point, distance=dist)

    @cached_property
    def front_ghosts(self) -> np.ndarray:
        """g_i (N, 2): unit vector of the summed centroid -> front-ghost vectors, else 0."""
        self._mark("front_ghosts")
        ext, owner, ghost_index, _, _ = self._mesh
        src, dst, length = self._edges
        gi = ghost_index[dst]
        sel = (gi >= 0) & (length > DEGENERATE_EDGE)
        sel[sel] = self.ghosts.front[gi[sel]]
        i = src[sel]
        vec = ext[dst[sel]] - self.centroids[i]
        g = sum_per_cell(i, vec, self.n)
        norm = np.hypot(g[:, 0], g[:, 1])
        out = np.zeros_like(g)
        ok = norm > 0
        out[ok] = g[ok] / norm[ok, None]
        return out

    @cached_property
    def polygons(self) -> "Polygons":
        """Each cell's Voronoi polygon, vertices counter-clockwise around the particle."""
        self._mark("polygons")
        ext, _, _, _, cc = self._mesh
        p, _, _, t = self._corners
        rel = cc[t] - ext[p]
        ang = np.arctan2(rel[:, 1], rel[:, 0])
        order = np.lexsort((ang, p))
        verts, cell = cc[t[order]], p[order]
        # cocircular points repeat a Voronoi vertex (to round-off): keep one of each run. The
        # vertices are sorted by angle, so a run is consecutive, possibly wrapping around from
        # the last vertex of a cell to its first: drop a vertex equal to the one before it or
        # to its cell's first vertex (which is always kept).
        start = np.r_[True, cell[1:] != cell[:-1]]
        first_of = np.maximum.accumulate(np.where(start, np.arange(len(cell)), 0))
        prev = np.maximum(np.arange(len(cell)) - 1, 0)
        dup = (np.hypot(*(verts - verts[prev]).T) <= DEGENERATE_EDGE) | \
              (np.hypot(*(verts - verts[first_of]).T) <= DEGENERATE_EDGE)
        dup &= ~start  # each cell keeps its first vertex
        verts, cell = verts[~dup], cell[~dup]
        count = np.bincount(cell, minlength=self.n)
        offset = np.concatenate([[0], np.cumsum(count)[:-1]])
        return Polygons(vertices=verts, offset=offset, count=count)


@attrs.frozen
class Neighbours:
    i: np.ndarray  # (E,) cell row
    j: np.ndarray  # (E,) neighbour cell row
    separation: np.ndarray  # (E, 2) r_i - r_j (minimum image)
    edge_length: np.ndarray  # (E,) length of the shared Voronoi edge


@attrs.frozen
class FurthestVertex:
    point: np.ndarray  # (N, 2)
    distance: np.ndarray  # (N,)


@attrs.frozen
class Polygons:
    vertices: np.ndarray  # (V, 2), cell k is vertices[offset[k]: offset[k] + count[k]]
    offset: np.ndarray
    count: np.ndarray

    def __getitem__(self, k: int) -> np.ndarray:
        return self.vertices[self.offset[k]: self.offset[k] + self.count[k]]
