"""Per-cell observables of Too et al. computed from Voronoi polygons.

Every function takes the polygons in any of three forms: a ``cellsheet.geometry.Polygons``
(the ragged array of ``geometry.polygons``), a list of (k, 2) arrays (``Frame.polygons``), or a
``Ragged`` triple. The work is whole-array numpy over the ragged vertex list.

- ``hexatic_order``: γ6 = Σ|r_i|⁶ e^{6iφ_i} / Σ|r_i|⁶, r_i from the polygon centroid to
  vertex i, φ_i its polar angle (paper: "hexatic order parameter"); |γ6| = 1 for a regular
  hexagon.
- ``polarity``: PCA of the vertex coordinates; magnitude λ1 − λ2 of the covariance matrix
  (µm², ``numpy.cov`` normalisation 1/(k − 1)), director e1 as a nematic angle in [−90°, 90°]
  from the x axis (paper: "Peripheral cells have higher polarity than bulk cells").
- ``defect_charge``: s = 6 − z, z the coordination (ghosts excluded).
- ``is_peripheral``: A ≥ 27.8 µm² (paper: peripheral vs bulk).
"""

from __future__ import annotations

import attrs
import numpy as np

PERIPHERAL_AREA = 27.8  # µm²: A >= this is a peripheral cell, below it a bulk cell (paper)


@attrs.frozen
class Ragged:
    """Polygons as one vertex array: cell k is ``vertices[offset[k]: offset[k] + count[k]]``."""

    vertices: np.ndarray  # (V, 2)
    offset: np.ndarray  # (N,)
    count: np.ndarray  # (N,)

    @property
    def owner(self) -> np.ndarray:
        """Cell index of every vertex (V,)."""
        return np.repeat(np.arange(len(self.count)), self.count)

    def __len__(self) -> int:
        return len(self.count)

    def __getitem__(self, k: int) -> np.ndarray:
        return self.vertices[self.offset[k]: self.offset[k] + self.count[k]]


def ragged(polygons) -> Ragged:
    """Any polygon collection as a ``Ragged`` (vertices in cell order)."""
    if isinstance(polygons, Ragged):
        return polygons
    if hasattr(polygons, "vertices") and hasattr(polygons, "count"):
        count = np.asarray(polygons.count, dtype=np.int64)
        offset = np.asarray(polygons.offset, dtype=np.int64)
        verts = np.asarray(polygons.vertices, dtype=np.float64).reshape(-1, 2)
        contiguous = len(count) == 0 or (
            offset[0] == 0 and np.array_equal(offset[1:], np.cumsum(count)[:-1]))
        if not contiguous:
            idx = np.concatenate([np.arange(o, o + c) for o, c in zip(offset, count)]) \
                if len(count) else np.empty(0, dtype=np.int64)
            verts = verts[idx]
            offset = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
        return Ragged(verts, offset, count)
    polys = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in polygons]
    count = np.array([len(p) for p in polys], dtype=np.int64)
    offset = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
    verts = np.concatenate(polys) if polys else np.empty((0, 2))
    return Ragged(verts, offset, count)


def _sum(r: Ragged, values: np.ndarray) -> np.ndarray:
    """Per-cell sum of a per-vertex quantity."""
    return np.bincount(r.owner, weights=values, minlength=len(r))


def _next(r: Ragged) -> np.ndarray:
    """Index of the next vertex of the same polygon (cyclic)."""
    nxt = np.arange(len(r.vertices)) + 1
    last = r.offset + r.count - 1
    ok = r.count > 0
    nxt[last[ok]] = r.offset[ok]
    return nxt


def polygon_areas(polygons) -> np.ndarray:
    """Signed shoelace area of each polygon (positive when counter-clockwise), µm²."""
    r = ragged(polygons)
    v = r.vertices
    w = v[_next(r)]
    return 0.5 * _sum(r, v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1])


def polygon_centroids(polygons) -> np.ndarray:
    """Area centroid of each polygon (N, 2); NaN for polygons of zero area."""
    r = ragged(polygons)
    if len(r) == 0:
        return np.empty((0, 2))
    # relative to each polygon's first vertex, for round-off at large coordinates
    base = r.vertices[np.minimum(r.offset, max(len(r.vertices) - 1, 0))] if len(r.vertices) \
        else np.zeros((len(r), 2))
    v = r.vertices - base[r.owner]
    w = v[_next(r)]
    cross = v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]
    a = 0.5 * _sum(r, cross)
    cx = _sum(r, (v[:, 0] + w[:, 0]) * cross)
    cy = _sum(r, (v[:, 1] + w[:, 1]) * cross)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.column_stack([cx, cy]) / (6.0 * a[:, None])
    c[a == 0] = np.nan
    return c + base


def hexatic_order(polygons, centroids=None) -> np.ndarray:
    """Complex γ6 of each cell (N,); take ``np.abs`` for |γ6|.

    ``centroids`` (N, 2): where r_i is measured from; default the polygon area centroids
    (``geometry.centroids`` is the same point). NaN for a cell without vertices."""
    r = ragged(polygons)
    c = polygon_centroids(r) if centroids is None else np.asarray(centroids, dtype=np.float64)
    d = r.vertices - c[r.owner]
    rho2 = d[:, 0] ** 2 + d[:, 1] ** 2
    w = rho2 ** 3  # |r|^6
    z = (d[:, 0] + 1j * d[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        phase = (z / np.sqrt(rho2)) ** 6  # e^{6 i φ}
    phase[rho2 == 0] = 0.0
    num = _sum(r, (w * phase).real) + 1j * _sum(r, (w * phase).imag)
    den = _sum(r, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = num / den
    out[den == 0] = np.nan
    return out


@attrs.frozen
class Polarity:
    """Cell elongation from the covariance of its vertex coordinates."""

    magnitude: np.ndarray  # (N,) λ1 − λ2, µm²
    angle: np.ndarray  # (N,) director e1 from the x axis, degrees in [−90, 90]
    lambda1: np.ndarray  # (N,) larger eigenvalue
    lambda2: np.ndarray  # (N,) smaller eigenvalue

    @property
    def director(self) -> np.ndarray:
        """Unit vectors e1 (N, 2) (sign arbitrary: a nematic)."""
        a = np.deg2rad(self.angle)
        return np.column_stack([np.cos(a), np.sin(a)])


def polarity(polygons) -> Polarity:
    """PCA of each cell's Voronoi vertex coordinates (paper: cell polarity p_i)."""
    r = ragged(polygons)
    k = r.count.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.column_stack([_sum(r, r.vertices[:, 0]), _sum(r, r.vertices[:, 1])]) / k[:, None]
        d = r.vertices - mean[r.owner]
        dof = k - 1.0  # numpy.cov's unbiased normalisation
        sxx = _sum(r, d[:, 0] ** 2) / dof
        syy = _sum(r, d[:, 1] ** 2) / dof
        sxy = _sum(r, d[:, 0] * d[:, 1]) / dof
    half_tr = 0.5 * (sxx + syy)
    gap = np.hypot(sxx - syy, 2.0 * sxy)  # λ1 − λ2
    angle = np.rad2deg(0.5 * np.arctan2(2.0 * sxy, sxx - syy))  # in (−90, 90]
    bad = k < 2
    for a in (gap, angle, half_tr):
        a[bad] = np.nan
    return Polarity(magnitude=gap, angle=angle, lambda1=half_tr + 0.5 * gap,
                    lambda2=half_tr - 0.5 * gap)


def defect_charge(coordination) -> np.ndarray:
    """Topological charge s = 6 − z of each cell (z: Voronoi neighbours, ghosts excluded)."""
    return 6 - np.asarray(coordination, dtype=np.int64)


def is_peripheral(area, threshold: float = PERIPHERAL_AREA) -> np.ndarray:
    """True for peripheral cells (A ≥ threshold), False for bulk cells."""
    return np.asarray(area, dtype=np.float64) >= threshold
