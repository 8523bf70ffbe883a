"""The boundary of the strip: periodic in y, a wall at x = x_min, a free front.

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
import shapely

from .geometry.triangulation import circumcenters, delaunay


@attrs.frozen
class Ghosts:
    """Ghost particles inside the strip [0, L_y) and which of them face free space."""

    points: np.ndarray  # (G, 2)
    front: np.ndarray  # (G,) bool
    shape: object  # shapely geometry of the alpha shape (extended strip), for plots


@attrs.define
class Boundary:
    """Geometry of the domain: periodic strip of height ``height``, wall at ``x_min``."""

    height: float
    x_min: float = 0.0
    alpha_radius: float = 12.0
    r_offset: float = 4.0
    ghost_spacing: float = 2.0
    wall_zone: float = 2.0
    backend: str = "auto"

    @property
    def margin(self) -> float:
        """Width of the periodic image band on each side of the seam.

        Alpha triangles touching the strip have circumcircles within 2*alpha_radius of it,
        and ghosts in the strip depend on the boundary within r_offset of them."""
        return min(2.0 * self.alpha_radius + self.r_offset + self.ghost_spacing, self.height)

    def wrap(self, positions: np.ndarray) -> None:
        """Bring y back into [0, height) in place."""
        y = positions[:, 1]
        np.mod(y, self.height, out=y)
        # np.mod can return exactly `height` for tiny negative inputs
        y[y >= self.height] = 0.0

    def periodic_images(self, points: np.ndarray, margin: float | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Points plus their images across the seam within ``margin``; returns
        (extended points, index of the original point for each)."""
        m = self.margin if margin is None else margin
        h = self.height
        y = points[:, 1]
        lo = np.flatnonzero(y < m)
        hi = np.flatnonzero(y >= h - m)
        ext = np.concatenate([points, points[lo] + (0.0, h), points[hi] - (0.0, h)])
        src = np.concatenate([np.arange(len(points)), lo, hi])
        return ext, src

    # ---------------------------------------------------------------------------------
    def alpha_shape(self, points: np.ndarray):
        """Alpha shape of the periodic extension of ``points`` as a shapely geometry."""
        return self._alpha(points)[0]

    def _alpha(self, points: np.ndarray):
        """(alpha shape, its boundary edges as segments (E, 2, 2)) of the periodic extension."""
        ext, _ = self.periodic_images(points)
        if len(ext) >= 3:
            tris = delaunay(ext, self.backend)
            _, radius = circumcenters(ext, tris)
            kept = tris[radius <= self.alpha_radius]
        else:
            kept = np.empty((0, 3), dtype=np.int64)
        covered = np.zeros(len(ext), dtype=bool)
        covered[kept.ravel()] = True
        parts = []
        bnd = np.empty((0, 2), dtype=np.int64)
        if len(kept):
            edges = np.concatenate([kept[:, [0, 1]], kept[:, [1, 2]], kept[:, [2, 0]]])
            lo = np.minimum(edges[:, 0], edges[:, 1])
            hi = np.maximum(edges[:, 0], edges[:, 1])
            key = lo * len(ext) + hi
            _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
            bnd = edges[cnt[inv] == 1]  # oriented: tissue on the left
            parts.extend(_tissue_faces(ext, bnd))
        lonely = ext[~covered]
        if len(lonely):
            parts.append(shapely.multipoints(lonely))
        segments = ext[bnd]
        if not parts:
            return shapely.GeometryCollection(), segments
        return (shapely.union_all(parts) if len(parts) > 1 else parts[0]), segments

    def ghosts(self, points: np.ndarray) -> Ghosts:
        """Ghost particles for the current positions (regenerated every step)."""
        shape, segments = self._alpha(points)
        if shape.is_empty:
            return Ghosts(np.empty((0, 2)), np.empty(0, dtype=bool), shape)
        grown = shapely.buffer(shape, self.r_offset, quad_segs=8)
        rings = []
        for poly in getattr(grown, "geoms", [grown]):
            rings.append(poly.exterior)
            rings.extend(poly.interiors)
        samples = []
        for ring in rings:
            length = ring.length
            k = max(3, int(np.ceil(length / self.ghost_spacing)))
            d = np.arange(k) * (length / k)
            samples.append(shapely.get_coordinates(shapely.line_interpolate_point(ring, d)))
        g = np.concatenate(samples)
        g = g[(g[:, 1] >= 0.0) & (g[:, 1] < self.height)]
        g = g[~_cuts_an_edge(g, segments)]
        front = g[:, 0] > self.x_min + self.wall_zone
        return Ghosts(g, front, shape)


def _cuts_an_edge(ghosts: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Ghosts inside the diametral circle of a boundary edge (p, q), i.e. (g-p)·(g-q) < 0.

    Such a ghost could replace the Delaunay edge p-q and so cut two neighbouring boundary cells
    apart (it happens for edges longer than 2 r_offset); dropping it keeps every boundary edge
    of the alpha shape a Voronoi contact, so the sheet stays connected wherever its alpha shape
    is."""
    if len(ghosts) == 0 or len(segments) == 0:
        return np.zeros(len(ghosts), dtype=bool)
    mid = 0.5 * (segments[:, 0] + segments[:, 1])
    half = 0.5 * np.hypot(*(segments[:, 1] - segments[:, 0]).T)
    out = np.zeros(len(ghosts), dtype=bool)
    long = half > 0.0
    from scipy.spatial import cKDTree

    tree = cKDTree(ghosts)
    rmax = float(half.max())
    # candidate (edge, ghost) pairs within the largest half-length, then the exact test
    for e, near in enumerate(tree.query_ball_point(mid, rmax)):
        if not near or not long[e]:
            continue
        near = np.asarray(near)
        d = np.hypot(*(ghosts[near] - mid[e]).T)
        out[near[d < half[e]]] = True
    return out


def _tissue_faces(points: np.ndarray, oriented_edges: np.ndarray) -> list:
    """Faces of the boundary-edge graph that are tissue (not holes).

    A tissue face's counter-clockwise exterior runs along the edges in their own orientation
    (tissue on the left); a hole's runs against it."""
    lines = shapely.linestrings(points[oriented_edges])
    faces = shapely.get_parts(shapely.polygonize(lines))
    if len(faces) == 0:
        return []
    vertex = {tuple(points[i]): int(i) for i in np.unique(oriented_edges)}
    directed = set(map(tuple, oriented_edges.tolist()))
    keep = []
    for face in shapely.orient_polygons(faces, exterior_cw=False):
        c = np.asarray(face.exterior.coords)
        a, b = vertex.get(tuple(c[0])), vertex.get(tuple(c[1]))
        if (a, b) in directed:
            keep.append(face)
    return keep
