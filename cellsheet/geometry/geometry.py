"""Voronoi products of one configuration, each computed the first time it is asked for.

Points of the tessellation: the real cells, their periodic images within the boundary margin,
the ghosts, and the ghosts' images. Every product is derived from one Delaunay triangulation
of that set (its dual is the Voronoi diagram): the cells' triangulation (kept from step to
step by a ``MeshTracker`` when the simulation has one, see ``tracking.py``) with the ghosts
inserted into it, then one compiled pass over the triangles (``voronoi_kernels.py``).

Products (the names rules list in ``needs``):

================= ==============================================================================
``areas``         Voronoi area of each cell (its true periodic area).
``neighbours``    directed edges i -> j between cells sharing a Voronoi edge of non-zero length,
                  with separation vectors r_i - r_j (minimum image across the seam).
``coordination``  number of such neighbours (ghosts excluded).
``centroids``     centroid of each Voronoi polygon.
``vertices``      furthest Voronoi vertex of each cell and its distance from the particle.
``front_ghosts``  g_i: normalised sum of vectors from the centroid to the front ghosts it touches.
``polygons``      every cell's polygon, counter-clockwise, as a ragged array.
``ghost_contact`` whether each cell shares a Voronoi edge with a ghost (the ghost-bordered
                  outermost rows, at the front and behind the wall).
``perimeters``    perimeter of each cell's Voronoi polygon (edges to ghosts included).
``tessellation``  the Delaunay triangulation every product is read from (``Tessellation``:
                  points, their cells, triangles, adjacency, circumcentres), for rules that
                  differentiate through the Voronoi vertices (``shape_energy``).
================= ==============================================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import attrs
import numpy as np

from .. import parallel
from ..errors import NumericalInstabilityError
from . import delaunay_kernels, voronoi_kernels
from .seam_kernels import periodic_images
from .triangulation import circumcentres, delaunay_adjacency

if TYPE_CHECKING:  # annotations only: the boundary imports this package's kernels
    from ..boundary import Boundary, Ghosts


class cached_property:
    """``functools.cached_property`` without its lock (Python 3.11 takes one on every first
    access; a geometry is used by one thread, and its ten products a step made that cost
    show up in the profile). The value lands in the instance ``__dict__``, which later
    lookups find first, so ``"areas" in geo.__dict__`` still tells what was computed."""

    def __init__(self, func):
        self.func = func
        self.__doc__ = func.__doc__
        self.name = func.__name__

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.func(obj)
        return value


PRODUCTS = ("areas", "neighbours", "coordination", "centroids", "vertices", "front_ghosts",
            "polygons", "ghosts", "ghost_contact", "perimeters", "tessellation")

def sum_per_cell(rows: np.ndarray, vectors: np.ndarray, n: int) -> np.ndarray:
    """(n, 2) sums of ``vectors`` (E, 2) grouped by ``rows`` (E,): the whole-array form of
    "for each edge i -> j, add to cell i"."""
    return np.column_stack([np.bincount(rows, weights=vectors[:, 0], minlength=n),
                            np.bincount(rows, weights=vectors[:, 1], minlength=n)])


def sum_differences(rows: np.ndarray, cols: np.ndarray, values: np.ndarray,
                    n: int) -> np.ndarray:
    """(n, 2): for each edge i -> j, add values[j] - values[i] to cell i (e.g. alignment
    β Σ_j (m_j - m_i)); one compiled pass, the same numbers as ``sum_per_cell`` of the
    differences; in parallel on a large sheet, ``cellsheet.parallel``)."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    if parallel.use(n):
        start = voronoi_kernels.run_starts_parallel(rows, parallel.CHUNK)
        if len(start):
            return voronoi_kernels.sum_differences_parallel(rows, cols, values, n, start)
    return voronoi_kernels.sum_differences(rows, cols, values, n)


# A Voronoi edge shorter than this (µm) is a degenerate contact of cocircular points
# (square lattice), not a shared edge.
DEGENERATE_EDGE = 1e-9


class Tessellation(NamedTuple):
    """The Delaunay triangulation every product of one configuration is read from."""

    points: np.ndarray  # (K, 2): the cells' mesh, then the ghosts and their images
    owner: np.ndarray  # (K,) cell of each point, -1 for ghosts, anchors and frame
    ghost_index: np.ndarray  # (K,) ghost of each point, -1 for the rest
    triangles: np.ndarray  # (M, 3) counter-clockwise
    neighbours: np.ndarray  # (M, 3) triangle opposite each corner, -1 on the hull
    circumcentres: np.ndarray  # (M, 2)
    frame: tuple  # (first, end) rows of the anchors and frame corners


class Edges(NamedTuple):
    """Directed Delaunay edges p -> w of the cells, grouped by cell."""

    src: np.ndarray  # (E,) cell p
    dst: np.ndarray  # (E,) point w (a row of ``Tessellation.points``)
    length: np.ndarray  # (E,) length of the dual Voronoi edge (inf on the hull)


class CellSums(NamedTuple):
    """The per-cell pass over the triangles (``voronoi_kernels.voronoi_cells``)."""

    areas: np.ndarray  # (N,)
    moments: np.ndarray  # (N, 2) first moment of each polygon about its particle
    far_distance: np.ndarray  # (N,) distance of the furthest Voronoi vertex
    far_point: np.ndarray  # (N, 2) that vertex
    edges: Edges


class Geometry:
    """Lazy Voronoi geometry of ``positions`` (N, 2) inside ``boundary``."""

    def __init__(self, positions: np.ndarray, boundary: "Boundary", *, ids=None,
                 step: int | None = None, tracker=None):
        self.positions = np.asarray(positions, dtype=np.float64)
        self.boundary = boundary
        self.n = len(self.positions)
        self.ids = np.arange(self.n) if ids is None else np.asarray(ids)  # for error messages
        self.step = step
        self.tracker = tracker  # a MeshTracker keeping the cells' mesh across steps, or None
        self.computed: list[str] = []  # which products were built, in order (for tests/profiles)
        self.inserted = False  # ghosts went into the cells' mesh (False: triangulated again)

    def _mark(self, name: str) -> None:
        self.computed.append(name)

    # -- construction ------------------------------------------------------------------
    @cached_property
    def ghosts(self) -> "Ghosts":
        self._mark("ghosts")
        mesh = None
        if self.tracker is not None and self.boundary.tessellation == "track":
            mesh = self.tracker.mesh(self.positions, self.ids)
        return self.boundary.ghosts(self.positions, mesh)

    @cached_property
    def _mesh(self) -> Tessellation:
        """Extended point set, owners, triangles, their adjacency and circumcentres.

        Points: the cells' mesh (cells, their images, the frame), then the ghosts and their
        images, which are inserted into a copy of it (or, with ``tessellation = "rebuild"``
        or when round-off upsets an insertion, everything is triangulated again)."""
        self._mark("triangulation")
        b = self.boundary
        g = self.ghosts
        mesh = g.mesh if g.mesh is not None else b.cell_mesh(self.positions)
        if b.kind == "periodic_box":  # no ghosts: the cells' mesh is the tessellation
            k = len(mesh.points)
            return Tessellation(mesh.points, mesh.source, np.full(k, -1, dtype=np.int64),
                                mesh.triangles, mesh.neighbours, mesh.circumcentres[0],
                                mesh.frame)
        k = len(mesh.points)
        if hasattr(b, "ghost_images"):  # the island and the wound say which ghost images
            gext, gsrc = b.ghost_images(np.ascontiguousarray(g.points, dtype=np.float64))
        else:
            gext, gsrc = periodic_images(np.ascontiguousarray(g.points, dtype=np.float64),
                                         float(b.height), float(b.margin))
        args = (mesh.points, mesh.source, gext, gsrc, mesh.triangles, mesh.neighbours)
        ext, owner, ghost_index, tris, nbr, changed = (
            voronoi_kernels.with_points_parallel(*args, parallel.CHUNK) if parallel.use(self.n)
            else voronoi_kernels.with_points(*args))
        m = len(mesh.triangles)
        made = -1
        if b.tessellation != "rebuild" and m:
            made = delaunay_kernels.insert_points(ext, tris, nbr, m, k, changed)
            self.inserted = made >= 0
        if made >= 0:
            tris, nbr = tris[:made], nbr[:made]
            # the triangles the ghosts left alone keep their circumcentres (same corners,
            # same numbers)
            if parallel.use(self.n):
                cc, _ = delaunay_kernels.refresh_circumcentres_parallel(
                    ext, tris, *mesh.circumcentres, changed, parallel.CHUNK)
            else:
                cc, _ = delaunay_kernels.refresh_circumcentres(ext, tris, *mesh.circumcentres,
                                                              changed)
        else:
            tris, nbr = delaunay_adjacency(ext, b.backend)
            cc, _ = circumcentres(ext, tris)
        return Tessellation(ext, owner, ghost_index, tris, nbr, cc, mesh.frame)

    @cached_property
    def _cells(self) -> CellSums:
        """One compiled pass over the triangles: per-cell sums and the directed edges."""
        t = self._mesh
        if parallel.use(self.n):
            out = voronoi_kernels.voronoi_cells_parallel(
                t.points, t.triangles, t.neighbours, t.circumcentres, self.n, t.frame[0],
                t.frame[1], parallel.CHUNK, parallel.corner_parts())
        else:
            out = voronoi_kernels.voronoi_cells(t.points, t.triangles, t.neighbours,
                                                t.circumcentres, self.n, t.frame[0],
                                                t.frame[1])
        area, mom, far, far_pt, src, dst, length, open_cell, lost = out
        if lost >= 0:
            self._lost(lost)
        if open_cell >= 0:
            raise NumericalInstabilityError(
                "cell is on the hull of the tessellation (its Voronoi region is open): the "
                "ghosts do not enclose it; check boundary.r_offset and ghost_spacing",
                step=self.step, cell=int(self.ids[open_cell]))
        return CellSums(area, mom, far, far_pt, Edges(src, dst, length))

    def _lost(self, k: int) -> None:
        """A cell in no Delaunay triangle has no Voronoi region: it coincides with another
        point (or the whole set is degenerate). Fail clearly instead of giving it area 0."""
        d = np.hypot(*(self.positions - self.positions[k]).T)
        d[k] = np.inf
        other = int(np.argmin(d)) if self.n > 1 else None
        cause = (f"it coincides with cell {int(self.ids[other])} (distance {d[other]:.3g} µm)"
                 if other is not None else "the tessellation is degenerate")
        raise NumericalInstabilityError(f"cell has no Voronoi region: {cause}", step=self.step,
                                        cell=int(self.ids[k]))

    @cached_property
    def _corners(self):
        """One row per (triangle, corner) whose corner is an original real cell, grouped by
        cell: cell p and triangle t (for the polygons)."""
        tris = self._mesh.triangles
        t = np.repeat(np.arange(len(tris)), 3)
        p = tris.ravel()
        sel = np.flatnonzero(p < self.n)
        sel = sel[np.argsort(p[sel], kind="stable")]
        return p[sel], t[sel]

    # -- products ----------------------------------------------------------------------
    @cached_property
    def areas(self) -> np.ndarray:
        self._mark("areas")
        return self._cells.areas

    @cached_property
    def centroids(self) -> np.ndarray:
        self._mark("centroids")
        kernel = (voronoi_kernels.centroids_parallel if parallel.use(self.n)
                  else voronoi_kernels.centroids)
        return kernel(self.positions, self._cells.moments, self.areas)

    @cached_property
    def _edges(self) -> Edges:
        """Directed Delaunay edges p -> w of original cells with their dual edge length,
        grouped by cell."""
        return self._cells.edges

    @cached_property
    def neighbours(self) -> "Neighbours":
        self._mark("neighbours")
        t, e = self._mesh, self._edges
        if parallel.use(self.n):
            i, j, sep, ln = voronoi_kernels.contacts_parallel(
                e.src, e.dst, e.length, t.owner, t.points, self.n, DEGENERATE_EDGE,
                parallel.CHUNK)
        else:
            i, j, sep, ln = voronoi_kernels.contacts(e.src, e.dst, e.length, t.owner,
                                                     t.points, self.n, DEGENERATE_EDGE)
        return Neighbours(i=i, j=j, separation=sep, edge_length=ln)

    @cached_property
    def neighbour_chunks(self) -> np.ndarray:
        """Chunk bounds of ``neighbours``' edges for the parallel edge sums (``run_starts``
        of ``neighbours.i``, which the per-cell pass leaves grouped by cell, so the grouping
        is not checked again: ``grouped_starts``), found once for every rule of the step that
        runs a twin (only on the parallel path, so with the twin)."""
        return voronoi_kernels.grouped_starts(self.neighbours.i, parallel.CHUNK)

    @cached_property
    def coordination(self) -> np.ndarray:
        self._mark("coordination")
        return np.bincount(self.neighbours.i, minlength=self.n)

    @cached_property
    def vertices(self) -> "FurthestVertex":
        """Furthest Voronoi vertex of each cell (the division axis)."""
        self._mark("vertices")
        c = self._cells
        return FurthestVertex(point=c.far_point, distance=c.far_distance)

    @cached_property
    def front_ghosts(self) -> np.ndarray:
        """g_i (N, 2): unit vector of the summed centroid -> front-ghost vectors, else 0."""
        self._mark("front_ghosts")
        t, e = self._mesh, self._edges
        args = (e.src, e.dst, e.length, t.ghost_index, self.ghosts.front, t.points,
                self.centroids, self.n, DEGENERATE_EDGE)
        if parallel.use(self.n):  # src comes grouped by cell (the per-cell pass)
            start = voronoi_kernels.grouped_starts(e.src, parallel.CHUNK)
            if len(start):
                return voronoi_kernels.front_bias_parallel(*args, start)
        return voronoi_kernels.front_bias(*args)

    @cached_property
    def ghost_contact(self) -> np.ndarray:
        """(N,) bool: the cell shares a Voronoi edge (longer than the degenerate length) with a
        ghost, i.e. it is closed by the boundary construction on one side."""
        self._mark("ghost_contact")
        ghost_index, e = self._mesh.ghost_index, self._edges
        hit = (ghost_index[e.dst] >= 0) & (e.length > DEGENERATE_EDGE)
        return np.bincount(e.src[hit], minlength=self.n) > 0

    @cached_property
    def perimeters(self) -> np.ndarray:
        """(N,) perimeter of each cell's Voronoi polygon: the sum of its edges' lengths (a
        cell's star is closed, so every length is finite)."""
        self._mark("perimeters")
        e = self._edges
        return np.bincount(e.src, weights=e.length, minlength=self.n)

    @cached_property
    def tessellation(self) -> Tessellation:
        """The Delaunay triangulation of cells, images and ghosts that every product is read
        from: ``points`` (the first N are the cells, in row order), ``owner`` (the cell each
        point copies, -1 for ghosts and fixed points), ``ghost_index``, counter-clockwise
        ``triangles``, ``neighbours`` (``neighbours[t, k]`` is the triangle across the side
        opposite corner k, -1 on the hull) and ``circumcentres`` (the Voronoi vertices). The
        star of every cell is checked closed."""
        self._mark("tessellation")
        self._cells  # fails clearly on lost or open cells
        return self._mesh

    @cached_property
    def polygons(self) -> "Polygons":
        """Each cell's Voronoi polygon, vertices counter-clockwise around the particle."""
        self._mark("polygons")
        self._cells  # fails clearly on lost or open cells
        ext, cc = self._mesh.points, self._mesh.circumcentres
        p, t = self._corners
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
