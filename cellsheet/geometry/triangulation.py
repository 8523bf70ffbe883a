"""Delaunay triangulation behind one function, with the fast triangulator first.

Shewchuk's Triangle (robust predicates) takes ~1 ms for 2k points here; scipy's Qhull is the
fallback. Both return counter-clockwise triangles; points that appear in no triangle
(exact duplicates) are reported so callers can fail clearly instead of silently.
"""

from __future__ import annotations

import numpy as np

try:  # pragma: no cover - exercised implicitly by whichever is installed
    import triangle as _triangle
except ImportError:  # pragma: no cover
    _triangle = None

from scipy.spatial import Delaunay as _QhullDelaunay


def delaunay(points: np.ndarray, backend: str = "auto") -> np.ndarray:
    """Counter-clockwise Delaunay triangles (M, 3) of ``points`` (K, 2)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    empty = np.empty((0, 3), dtype=np.int64)
    if len(points) < 3 or _collinear(points):
        return empty  # no triangle exists; callers treat every point as isolated
    if backend in ("auto", "triangle") and _triangle is not None:
        out = _triangle.triangulate({"vertices": points}, "Qz")
        if "triangles" not in out:
            return empty
        tris = out["triangles"].astype(np.int64)
    else:
        from scipy.spatial import QhullError

        try:
            tris = _QhullDelaunay(points, qhull_options="Qbb Qc Qz Q12").simplices
        except QhullError:
            return empty
        tris = tris.astype(np.int64)
    a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    flip = cross < 0
    if flip.any():
        tris[flip] = tris[flip][:, [0, 2, 1]]
    return tris


def _collinear(points: np.ndarray) -> bool:
    """All points on one line (or one point), to relative round-off."""
    c = points - points.mean(axis=0)
    scale = float(np.abs(c).max())
    if scale == 0.0:
        return True
    sv = np.linalg.svd(c / scale, compute_uv=False)
    return bool(sv[-1] <= 1e-12 * sv[0])


def circumcenters(points: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circumcentres (M, 2) and circumradii (M,) of triangles, computed relative to a corner
    to keep round-off small far from the origin.

    The corner is the first one, except where the angle there is tiny (a sliver whose other
    two corners nearly coincide): relative to it the cross product would lose digits (~4 for
    corners 1e-12 µm apart, moving the circumcentre by ~1e-4 µm, so that polygons and areas
    disagree). Those triangles are computed from the corner opposite their longest edge,
    whose two edge vectors are the short ones."""
    a, u, d2, ab2, ac2 = _relative(points, tris)
    sliver = d2 < 4e-6 * ab2 * ac2  # sin² of the angle at the first corner below 1e-6
    if sliver.any():
        t = tris[sliver]
        p = points[t]
        opposite = p[:, [1, 2, 0]] - p[:, [2, 0, 1]]  # the edge opposite corner k
        k = np.argmax(np.einsum("mkd,mkd->mk", opposite, opposite), axis=1)
        rotated = np.take_along_axis(t, (k[:, None] + np.arange(3)) % 3, axis=1)
        a[sliver], u[sliver] = _relative(points, rotated)[:2]
    return a + u, np.hypot(u[:, 0], u[:, 1])


def _relative(points: np.ndarray, tris: np.ndarray):
    """First corner a, circumcentre relative to it, and d², |ab|², |ac|² (d = 2 ab x ac)."""
    a = points[tris[:, 0]]
    ab = points[tris[:, 1]] - a
    ac = points[tris[:, 2]] - a
    d = 2.0 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    ab2 = np.einsum("ij,ij->i", ab, ab)
    ac2 = np.einsum("ij,ij->i", ac, ac)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (ac[:, 1] * ab2 - ab[:, 1] * ac2) / d
        uy = (ab[:, 0] * ac2 - ac[:, 0] * ab2) / d
    return a, np.column_stack([ux, uy]), d * d, ab2, ac2
