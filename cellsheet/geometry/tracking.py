"""The cells' Delaunay mesh kept from one step to the next.

Cells move a small fraction of their size per step, so last step's triangulation is almost
right: it is repaired by edge flips (``delaunay_kernels.repair``) and new points (daughters,
cells that came near the seam and need an image) are inserted
(``delaunay_kernels.insert_points``); only when that cannot work (a fold, cells removed, the
sheet outgrowing the frame, too many stale images) is it triangulated from scratch. The result
is the Delaunay triangulation of its points, so every product equals the one from scratch to
round-off (tested).

Each tracked point is a copy of one cell shifted by a multiple of the strip height, followed
continuously through wraps. Images are added when a cell comes within the margin of the seam
and kept when it leaves (a true periodic copy changes nothing in the strip); they are dropped
at the next rebuild, which happens when they exceed a fifth of the cells.
"""

from __future__ import annotations

import numpy as np

from .cell_mesh import CellMesh
from .. import parallel
from .delaunay_kernels import insert_points, repair, repair_parallel, sort_triangles
from .seam_kernels import (follow_copies, follow_copies_parallel, output_order,
                           output_order_parallel, same_prefix, seam_copies)
from .triangulation import delaunay_adjacency


class MeshTracker:
    """Maintains the cells' mesh of one boundary across steps (see the module doc)."""

    STALE_FRACTION = 0.2
    RESORT_FRACTION = 0.1  # re-sort the triangles once this many are new or flipped

    def __init__(self, boundary):
        # a boundary without a seam (the island) says how to track it as a strip
        self.boundary = getattr(boundary, "tracked_as", boundary)
        self._src = None  # cell row of each tracked point
        self.rebuilds = 0
        self.repairs = 0
        self.flips = 0
        self._unsorted = 0  # triangles made or flipped since the last sort

    # -- the mesh for new positions -----------------------------------------------------------
    def mesh(self, positions: np.ndarray, ids: np.ndarray):
        """The cells' mesh (a ``CellMesh``) for ``positions``, repaired if possible."""
        n = len(positions)
        if not self._update(positions, ids) or np.count_nonzero(self._wind == 0) != n:
            self._rebuild(positions, ids)
        try:
            return self._in_output_rows(n)
        except ValueError:  # not one winding-0 copy per cell (never seen): start afresh
            self._rebuild(positions, ids)
            return self._in_output_rows(n)

    def _in_output_rows(self, n: int):
        """The kept mesh relabelled into output rows (``output_order``), its triangles sorted
        again first when enough of them changed."""
        def relabel():
            args = (self._src, self._wind, n, self._pts, self._tris, self._nbr)
            if parallel.use(n):
                return output_order_parallel(*args, parallel.CHUNK)
            return output_order(*args)

        if self._unsorted > self.RESORT_FRACTION * len(self._tris):
            # keep the triangles in the order the per-cell pass reads them: by their first
            # corner in output rows
            self._tris, self._nbr = sort_triangles(self._tris, self._nbr, relabel()[0])
            self._unsorted = 0
        _, pts, source, tris, nbr = relabel()
        return CellMesh(pts, source, tris, nbr, (len(self._src), len(pts)))

    def _required(self, positions: np.ndarray):
        """(cell, winding) of every copy the strip needs: each cell, and its image across the
        seam when it is within the margin (a copy of winding w sits at y + w L_y)."""
        b = self.boundary
        return seam_copies(np.ascontiguousarray(positions, dtype=np.float64), float(b.height),
                           float(b.margin))

    def _copies(self, positions, src, wind):
        out = positions[src].copy()
        out[:, 1] += wind * self.boundary.height
        return out

    def _rebuild(self, positions: np.ndarray, ids: np.ndarray) -> None:
        b = self.boundary
        src, wind = self._required(positions)
        ext = self._copies(positions, src, wind)
        lo = ext.min(axis=0) if len(ext) else np.zeros(2)
        hi = ext.max(axis=0) if len(ext) else np.zeros(2)
        anchors, frame, self._inner = anchors_and_frame(lo, hi, b)
        self._src, self._wind = src, wind
        self._pts = np.concatenate([ext, anchors, frame])
        self._tris, self._nbr = delaunay_adjacency(self._pts, b.backend)
        self._ids = np.array(ids, copy=True)
        self._last_y = positions[:, 1].copy()
        self._unsorted = len(self._tris) + 1  # sort before first use
        self.rebuilds += 1

    def _update(self, positions: np.ndarray, ids: np.ndarray) -> bool:
        """Move, repair and extend the mesh in place; False when a rebuild is needed."""
        if self._src is None:
            return False
        n_old = len(self._ids)
        n = len(positions)
        if n < n_old or len(self._tris) == 0 or not same_prefix(ids, self._ids):
            return False
        b = self.boundary
        k = len(self._src)
        args = (positions, self._last_y, self._src, self._wind, b.height, b.margin,
                *self._inner)
        (self._wind, moved, add_src, add_wind, stale, widest,
         outside) = (follow_copies_parallel(*args, parallel.CHUNK) if parallel.use(n)
                     else follow_copies(*args))
        if outside or widest > 6:  # near the anchors; a copy that went round and round
            return False
        if stale > self.STALE_FRACTION * max(n, 1):
            return False
        pts = np.concatenate([moved, self._pts[k:]])  # the frame stays put
        tris, nbr = self._tris, self._nbr
        m = len(tris)
        # points k: (anchors and frame) stay put
        if parallel.use(n):
            flips = repair_parallel(pts, tris, nbr, m, 50 * m + 100, parallel.CHUNK, k)
        else:
            flips = repair(pts, tris, nbr, m, 50 * m + 100, k)
        if flips < 0:
            return False
        if len(add_src):
            new = self._copies(positions, add_src, add_wind)
            # new points go after the frame, so the frame keeps its rows until relabelled
            pts_all = np.concatenate([pts, new])
            t2 = np.empty((m + 2 * len(new), 3), dtype=np.int64)
            n2 = np.empty_like(t2)
            t2[:m], n2[:m] = tris, nbr
            made = insert_points(pts_all, t2, n2, m, len(pts), np.zeros(len(t2), dtype=bool))
            if made < 0:
                return False
            # move the frame rows to the end again: relabel the new points before it
            a = len(new)
            f = len(pts) - k
            relabel = np.arange(len(pts_all))
            relabel[k:k + f] = np.arange(k + a, k + a + f)
            relabel[k + f:] = np.arange(k, k + a)
            tris, nbr = relabel[t2[:made]], n2[:made]
            pts = np.concatenate([pts[:k], new, pts[k:]])
            self._src = np.concatenate([self._src, add_src])
            self._wind = np.concatenate([self._wind, add_wind])
        self._pts, self._tris, self._nbr = pts, np.ascontiguousarray(tris), nbr
        self._ids = np.array(ids, copy=True)
        self._last_y = positions[:, 1].copy()
        self.repairs += 1
        self.flips += flips
        self._unsorted += 2 * flips + (len(tris) - m)
        return True


def anchors_and_frame(lo: np.ndarray, hi: np.ndarray, b):
    """Fixed points around the box [lo, hi] of the copies: a ring of anchors one alpha
    diameter and a little more outside it, every alpha_radius, and four far frame corners.

    Without the anchors the cells along the wall, nearly collinear, would sit on the hull in
    flat triangles that fold whenever the middle cell moves a hair; with them each such cell
    is joined to the anchors by well-shaped triangles. The anchors change no triangle of the
    alpha complex (they are more than 2 alpha_radius from every cell, so no circle of radius
    alpha_radius through cells reaches them, and any triangle with an anchor is wider than
    that) and no cell's Voronoi region (the ghosts, within r_offset + alpha_radius of the
    sheet, close every cell first). Returns (anchors, frame, (inner_lo, inner_hi)): the
    mesh must be rebuilt once a copy leaves the inner box."""
    a = float(b.alpha_radius)
    gap = 2.0 * a + 20.0
    alo, ahi = lo - gap, hi + gap
    nx = max(2, int(np.ceil((ahi[0] - alo[0]) / a)) + 1)
    ny = max(2, int(np.ceil((ahi[1] - alo[1]) / a)) + 1)
    xs = np.linspace(alo[0], ahi[0], nx)
    ys = np.linspace(alo[1], ahi[1], ny)[1:-1]
    anchors = np.concatenate([np.column_stack([xs, np.full(nx, alo[1])]),
                              np.column_stack([xs, np.full(nx, ahi[1])]),
                              np.column_stack([np.full(len(ys), alo[0]), ys]),
                              np.column_stack([np.full(len(ys), ahi[0]), ys])])
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(ahi - alo)) + 4.0 * (2.0 * a + b.r_offset + b.ghost_spacing)
    frame = centre + half * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    keep_out = 2.0 * a + 2.0  # rebuild before a copy comes this near the anchors
    return anchors, frame, (alo + keep_out, ahi - keep_out)
