"""The boundaries: the strip (periodic in y, a wall at x = x_min, a free front) and the
periodic box (periodic in x and y; ``PeriodicBox`` below).

The free boundary is the alpha shape of the particles (the union of Delaunay triangles whose
circumradius is at most ``alpha_radius``, plus any particle that belongs to none). It is
offset outward by ``r_offset`` (a Minkowski buffer) and ghost particles are placed along the
offset curve every ``ghost_spacing`` or closer. Ghosts only close boundary cells
geometrically; they exert no force. Ghosts behind the wall zone are "rear" ghosts; all others
face free space and are the "front" ghosts that bias motility (the paper's g_i).
"""

from __future__ import annotations

import attrs
import numpy as np

from .errors import NumericalInstabilityError
from .geometry.cell_mesh import CellMesh
from . import parallel
from .geometry.ghost_kernels import (alpha_boundary, alpha_boundary_parallel, corner_arcs,
                                     edge_ghosts, keep_ghosts, wrap_y)
from .geometry.seam_kernels import box_images, periodic_images
from .geometry.tracking import anchors_and_frame
from .initial import box_width
from .geometry.triangulation import delaunay_adjacency


def alpha_complex(mesh: CellMesh, alpha: float):
    """(boundary edges as index pairs (E, 2), covered mask) of the alpha complex of a cells'
    mesh; the anchors and the frame are not lone cells."""
    _, radius = mesh.circumcentres
    args = (mesh.triangles, mesh.neighbours, radius, float(alpha), len(mesh.points),
            mesh.frame[0])
    bnd, covered = (alpha_boundary_parallel(*args, parallel.CHUNK)
                    if parallel.use(mesh.frame[0]) else alpha_boundary(*args))
    covered[mesh.frame[0]:mesh.frame[1]] = True
    return bnd, covered


def boundary_candidates(mesh: CellMesh, bnd: np.ndarray, covered: np.ndarray, r: float,
                        h: float):
    """The ghost candidates of the alpha boundary ``bnd`` (``Boundary.ghosts``'s rules), for
    a keeper (``keep_ghosts``, ``keep_ghosts_in_box``) to clear: (segments (E, 2, 2), lone
    points, the edge candidates, the corner arcs' centres and the cosines and sines of their
    angles, the ring round a lone point). The trigonometry is numpy's: its rounding is part
    of the ghosts' positions."""
    segments, lonely = mesh.points[bnd], mesh.points[~covered]
    k_grid = 4 * max(1, int(np.ceil(2 * np.pi * r / h / 4)))  # angular grid, a multiple of 4
    step = 2 * np.pi / k_grid
    d = segments[:, 1] - segments[:, 0]
    centre, theta = corner_arcs(segments, bnd, np.arctan2(d[:, 1], d[:, 0]),
                                np.arctan2(-d[:, 1], -d[:, 0]), len(mesh.points), step)
    ring = np.empty((0, 2))
    if len(lonely):
        ang = np.arange(k_grid) * step
        ring = r * np.column_stack([np.cos(ang), np.sin(ang)])
    return (segments, lonely, edge_ghosts(segments, r, h), centre, np.cos(theta),
            np.sin(theta), ring)


def coordinate_order(g: np.ndarray) -> np.ndarray:
    """``g`` in an order set by the coordinates alone: the ghosts are inserted into the
    cells' mesh in this order, so a kept mesh and a fresh one resolve cocircular ties alike;
    and one that keeps consecutive ghosts close, so each insertion's walk is short (along y,
    in bands of x)."""
    return g[np.lexsort((g[:, 0], g[:, 1], np.floor(g[:, 0] / 20.0)))]


def mesh_with_frame(ext: np.ndarray, src: np.ndarray, boundary) -> CellMesh:
    """Delaunay triangulation of ``ext`` (points copying the cells ``src``) with the anchors
    and far frame the kept mesh uses too (``tracking.anchors_and_frame``), so inserted
    ghosts always fall inside the hull."""
    lo, hi = (ext.min(axis=0), ext.max(axis=0)) if len(ext) else (np.zeros(2),) * 2
    anchors, frame, _ = anchors_and_frame(lo, hi, boundary)
    k, f = len(ext), len(anchors) + len(frame)
    pts = np.concatenate([ext, anchors, frame])
    tris, nbr = delaunay_adjacency(pts, boundary.backend)
    return CellMesh(pts, np.concatenate([src, np.full(f, -1)]), tris, nbr, (k, k + f))


CLEAR_ROUNDS = 4  # rounds of pushing ghosts out of the edges' diametral circles


@attrs.frozen
class Ghosts:
    """Ghost particles inside the strip [0, L_y) and which of them face free space."""

    points: np.ndarray  # (G, 2)
    front: np.ndarray  # (G,) bool
    segments: np.ndarray  # (E, 2, 2) oriented boundary edges of the alpha shape (extended strip)
    mesh: "CellMesh | None" = attrs.field(default=None, eq=False, repr=False)


class AlphaShape:
    """The free boundary of a sheet (the strip's, the island's, the wound's): the alpha
    complex of its cells' mesh (``cell_mesh``, of the cells and their images) at
    ``alpha_radius``."""

    __slots__ = ()

    def _alpha_complex(self, points: np.ndarray, mesh: CellMesh | None = None):
        """(cells' mesh, boundary edges as index pairs (E, 2), covered mask)."""
        if mesh is None:
            mesh = self.cell_mesh(points)
        return (mesh, *alpha_complex(mesh, self.alpha_radius))

    def alpha_edges(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boundary of the alpha shape of ``points`` (with their periodic images, where
        there are any): (oriented boundary edges as segments (E, 2, 2) with the tissue on
        their left, points that belong to no alpha triangle (K, 2)). The wound's includes
        the outer rim of its periodic extension."""
        mesh, bnd, covered = self._alpha_complex(points)
        return mesh.points[bnd], mesh.points[~covered]


@attrs.define
class Boundary(AlphaShape):
    """Geometry of the domain: periodic strip of height ``height``, wall at ``x_min``."""

    height: float
    x_min: float = 0.0
    kind = "strip"  # boundary.kind of the scene (a class attribute: not a constructor argument)
    alpha_radius: float = 12.0
    r_offset: float = 4.0
    ghost_spacing: float = 2.0
    wall_zone: float = 2.0
    backend: str = "auto"
    # "track": keep the cells' mesh from step to step (repaired by flips) and insert the
    # ghosts; "insert": triangulate the cells afresh, insert the ghosts; "rebuild": triangulate
    # cells and ghosts from scratch
    tessellation: str = "track"

    @classmethod
    def from_scene(cls, scene, height: float) -> "Boundary | PeriodicBox":
        """The boundary a scene describes (``boundary.kind``), for a strip of ``height``
        (for the box: its height; the width is ``box_width(scene)``)."""
        b = scene.boundary
        if b.kind in ("island", "wound"):  # not here: colonies.py builds on this module
            raise ValueError(f"boundary.kind = '{b.kind}': use "
                             "cellsheet.colonies.boundary_from_scene")
        if b.kind == "periodic_box":
            return PeriodicBox(height=height, width=box_width(scene), x_min=scene.domain.x_min,
                               backend=b.triangulator)
        return cls(height=height, x_min=scene.domain.x_min, alpha_radius=b.alpha_radius,
                   r_offset=b.r_offset, ghost_spacing=b.ghost_spacing, wall_zone=b.wall_zone,
                   backend=b.triangulator, tessellation=b.tessellation)

    @property
    def margin(self) -> float:
        """Width of the periodic image band on each side of the seam.

        Alpha triangles touching the strip have circumcircles within 2*alpha_radius of it,
        and ghosts in the strip depend on the boundary within r_offset of them."""
        return min(2.0 * self.alpha_radius + self.r_offset + self.ghost_spacing, self.height)

    def minimum_image(self, d: np.ndarray) -> np.ndarray:
        """Separations (K, 2) brought to their shortest image across the seam, in place."""
        d[:, 1] -= self.height * np.round(d[:, 1] / self.height)
        return d

    def wrap(self, positions: np.ndarray) -> None:
        """Bring y back into [0, height) in place."""
        if positions.flags.c_contiguous and positions.dtype == np.float64:
            wrap_y(positions, float(self.height))
            return
        y = positions[:, 1]
        np.mod(y, self.height, out=y)
        # np.mod can return exactly `height` for tiny negative inputs
        y[y >= self.height] = 0.0

    def periodic_images(self, points: np.ndarray, margin: float | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Points plus their images across the seam within ``margin``; returns
        (extended points, index of the original point for each)."""
        m = self.margin if margin is None else margin
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return periodic_images(pts, float(self.height), float(m))

    # ---------------------------------------------------------------------------------
    def free_edges(self, points: np.ndarray) -> np.ndarray:
        """The boundary of the alpha shape that faces free space, as segments (E, 2, 2) with
        the tissue on their left: the edges of ``alpha_edges`` without those at the wall (an
        edge is at the wall when its midpoint, moved ``r_offset`` along its outward normal,
        lies at x <= x_min + wall_zone: where its ghosts are rear ghosts), and each lone
        point beyond the wall zone as a segment of length zero.

        One copy of each edge: the one whose first end is a cell itself, not an image, so a
        segment across the seam has its first end in [0, height) and its second possibly
        outside (each segment is its true shape; take distances with ``minimum_image``)."""
        mesh, bnd, covered = self._alpha_complex(points)
        n = len(np.asarray(points).reshape(-1, 2))
        seg = mesh.points[bnd[bnd[:, 0] < n]]
        d = seg[:, 1] - seg[:, 0]
        length = np.hypot(d[:, 0], d[:, 1])
        nx = np.divide(d[:, 1], length, out=np.zeros_like(length), where=length > 0)
        out = 0.5 * (seg[:, 0, 0] + seg[:, 1, 0]) + self.r_offset * nx
        seg = seg[out > self.x_min + self.wall_zone]
        lone = mesh.points[:n][~covered[:n]]
        lone = lone[lone[:, 0] > self.x_min + self.wall_zone]
        return np.concatenate([seg, np.repeat(lone[:, None, :], 2, axis=1)])

    def cell_mesh(self, points: np.ndarray) -> CellMesh:
        """Delaunay triangulation of the cells, their images, and the anchors and far frame
        that the kept mesh uses too (``tracking.anchors_and_frame``)."""
        return mesh_with_frame(*self.periodic_images(points), self)

    def ghosts(self, points: np.ndarray, mesh: CellMesh | None = None) -> Ghosts:
        """Ghost particles for the current positions (regenerated every step).

        Candidates, all at distance r_offset from the alpha shape: along each boundary edge,
        spaced symmetrically about its midpoint; on the arc around each convex corner and
        around each lone point, at angles on a fixed grid. Candidates nearer than r_offset to
        the boundary (concave corners, narrow gaps) or inside the diametral circle of a
        boundary edge are dropped. Every choice depends only on the shape itself, so the
        ghosts move with the sheet under translations and mirror images."""
        mesh, bnd, covered = self._alpha_complex(points, mesh)
        r = self.r_offset
        segments, lonely, edge, centre, cos, sin, ring = boundary_candidates(
            mesh, bnd, covered, r, self.ghost_spacing)
        g = coordinate_order(keep_ghosts(edge, centre, cos, sin, lonely, ring, r,
                                         float(self.height), segments, r * (1.0 - 1e-9),
                                         CLEAR_ROUNDS))
        front = g[:, 0] > self.x_min + self.wall_zone
        return Ghosts(g, front, segments, mesh)



# -- the periodic box ----------------------------------------------------------------------------
@attrs.define
class PeriodicBox:
    """A box [x_min, x_min + width) x [0, height), periodic in x and in y: no wall, no free
    boundary, no ghosts. Every cell's Voronoi polygon is its polygon in the periodic
    tessellation of the plane, built from the cells and their images within ``margin`` of the
    box (the images of all eight neighbouring boxes that come that close)."""

    height: float
    width: float
    x_min: float = 0.0
    backend: str = "auto"
    kind = "periodic_box"
    # never the kept mesh of the strip (``MeshTracker``): the box is triangulated every step
    tessellation = "rebuild"
    # the image band, in mean cell spacings √(L_x L_y / N); widened when a cell reaches further
    MARGIN_SPACINGS = 3.0

    @property
    def margin(self) -> float:
        """Width of the image band for a sheet at the reference spacing (``cell_mesh``
        chooses the band it needs for the positions it is given)."""
        return min(self.width, self.height)

    def wrap(self, positions: np.ndarray) -> None:
        """Bring x into [x_min, x_min + width) and y into [0, height), in place."""
        for axis, lo, size in ((0, self.x_min, self.width), (1, 0.0, self.height)):
            c = positions[:, axis]
            c -= lo
            np.mod(c, size, out=c)
            c[c >= size] = 0.0  # np.mod can return exactly `size` for tiny negative inputs
            c += lo

    def minimum_image(self, d: np.ndarray) -> np.ndarray:
        """Separations (K, 2) brought to their shortest periodic image, in place."""
        d[:, 0] -= self.width * np.round(d[:, 0] / self.width)
        d[:, 1] -= self.height * np.round(d[:, 1] / self.height)
        return d

    def periodic_images(self, points: np.ndarray, margin: float | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Points, then their images in the eight neighbouring boxes that lie within
        ``margin`` of the box; returns (extended points, index of the original point for
        each)."""
        m = self.margin if margin is None else float(margin)
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        # one compiled pass (the eight shifted copies and their masks in numpy cost 0.85 ms a
        # step of the 1 560-cell wound); the same rows and numbers
        return box_images(pts, float(self.x_min), float(self.width), float(self.height), m)

    def cell_mesh(self, points: np.ndarray) -> CellMesh:
        """Delaunay triangulation of the cells and their images (no anchors, no frame: the
        images enclose every cell). The image band starts at ``MARGIN_SPACINGS`` mean
        spacings and is widened until every cell's triangles have circumcircles inside it
        (twice the distance to its furthest Voronoi vertex), so each cell's star is the one
        of the infinite periodic set; a cell that reaches further than the box itself is an
        error."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        n = len(pts)
        full = max(self.width, self.height)
        margin = min(self.MARGIN_SPACINGS * np.sqrt(self.width * self.height / max(n, 1)),
                     full)
        while True:
            ext, src = self.periodic_images(pts, margin)
            tris, nbr = delaunay_adjacency(ext, self.backend)
            mesh = CellMesh(ext, src, tris, nbr, (len(ext), len(ext)))
            if not len(tris):
                return mesh
            cc, _ = mesh.circumcentres
            corner = tris.ravel()
            real = corner < n
            reach = np.hypot(*(cc[np.repeat(np.arange(len(tris)), 3)[real]]
                               - ext[corner[real]]).T)
            if not len(reach) or 2.0 * reach.max() <= margin:
                return mesh
            if margin >= full:
                raise NumericalInstabilityError(
                    f"a cell's Voronoi polygon reaches {reach.max():.3g} µm from it, more than "
                    f"half the periodic box ({self.width:g} x {self.height:g} µm): too few "
                    f"cells for the box")
            margin = min(2.0 * margin, full)

    def free_edges(self, points: np.ndarray) -> np.ndarray:
        """No free boundary: no segments, (0, 2, 2)."""
        return np.empty((0, 2, 2))

    def ghosts(self, points: np.ndarray, mesh: CellMesh | None = None) -> Ghosts:
        """No ghosts: every cell is closed by its neighbours and their images."""
        return Ghosts(np.empty((0, 2)), np.zeros(0, dtype=bool), np.empty((0, 2, 2)),
                      mesh if mesh is not None else self.cell_mesh(points))
