"""Observables by distance to the nearest free edge: the strip's normalised-x profiles
(``profiles``) made independent of the geometry, for any boundary with a free edge.

The free edge is ``boundary.free_edges(points)``: the segments of the alpha shape that face
free space (for the strip: all but those at the wall; lone cells are segments of length zero;
the periodic box has none). The distance of a cell to it is the exact Euclidean distance from
the cell's position to the nearest point of the nearest segment, over every periodic image
of the segments (``boundary.wrap`` and ``boundary.periodic_images(points, margin)``: every
image within ``margin`` of the domain), so it works for any boundary that has
``free_edges``; one without ``periodic_images`` (or ``wrap``) is taken as not periodic.
Cells on the edge (the alpha shape's vertices are cells) are at distance 0.

Profiles (``edge_profiles``) bin the cells by that distance in bins of ``bin_width`` µm
(default ``BIN_WIDTH`` = 5 µm, about one row of cells of the reference sheet): bin k holds
k·w ≤ d < (k + 1)·w, from 0 to the furthest cell. Each bin gives the number of cells, the
mean area A, |γ6|, the defect fractions P(s⁺), P(s⁻) and P(s ≠ 0) (also over the cells that
touch no ghost alone, ``inner_*``: an edge cell has fewer cell neighbours), the mean polarity
magnitude |p| = λ1 − λ2, the mean alignment of the director with the direction to the edge
(⟨cos 2φ⟩: +1 elongated towards the edge, −1 along it, 0 for random directors), the mean
speed |v| and motility |m|. ``run_edge_profiles`` pools the cells of the frames of a run
within a time window (each cell-frame counts once). A boundary without a free edge (the
periodic box) is a ``NoFreeEdgeError``, never NaN distances.
"""

from __future__ import annotations

from pathlib import Path

import attrs
import numpy as np
from numba import njit, prange

from ..errors import CellsheetError, WindowError
from ..geometry.colony_kernels import curve_keys

BIN_WIDTH = 5.0  # µm
QUANTITIES = ("area", "hexatic", "p_plus", "p_minus", "p_defect", "inner_p_plus",
              "inner_p_minus", "inner_p_defect", "polarity", "alignment", "speed", "motility")


class NoFreeEdgeError(CellsheetError, ValueError):
    """The configuration has no free edge (a periodic box, or a sheet all at the wall)."""


@attrs.frozen
class NearestEdge:
    """For each cell: the distance to the nearest free edge (µm), the nearest point on it
    (the image nearest the cell, so ``point - position`` is the true separation) and the
    index of its segment in the segments given."""

    distance: np.ndarray  # (N,)
    point: np.ndarray  # (N, 2)
    segment: np.ndarray  # (N,) int


@njit(cache=True)
def _segment_d2(px, py, ax, ay, ux, uy):
    """Squared distance from (px, py) to the segment a + t·u, t in [0, 1], and its nearest
    point."""
    ll = ux * ux + uy * uy
    t = 0.0
    if ll > 0.0:
        t = ((px - ax) * ux + (py - ay) * uy) / ll
        t = min(max(t, 0.0), 1.0)
    cx, cy = ax + t * ux, ay + t * uy
    return (px - cx) * (px - cx) + (py - cy) * (py - cy), cx, cy


BLOCK = 32  # segments per block of the search: one bounding circle tested for all of them


@njit(cache=True)
def _blocks(a, ab, block):
    """Each segment's midpoint and half length, and for each block of ``block`` consecutive
    segments the centre and radius of a circle holding every point of them."""
    m = a.shape[0]
    mx = a[:, 0] + 0.5 * ab[:, 0]
    my = a[:, 1] + 0.5 * ab[:, 1]
    h = 0.5 * np.sqrt(ab[:, 0] * ab[:, 0] + ab[:, 1] * ab[:, 1])
    nb = (m + block - 1) // block
    cx = np.zeros(nb)
    cy = np.zeros(nb)
    rad = np.zeros(nb)
    for b in range(nb):
        j0, j1 = b * block, min(m, (b + 1) * block)
        for j in range(j0, j1):
            cx[b] += mx[j]
            cy[b] += my[j]
        cx[b] /= j1 - j0
        cy[b] /= j1 - j0
        for j in range(j0, j1):
            rad[b] = max(rad[b], np.sqrt((mx[j] - cx[b]) ** 2 + (my[j] - cy[b]) ** 2) + h[j])
    return mx, my, h, cx, cy, rad


@njit(cache=True)
def _nearest_range(i0, i1, pts, a, ab, index, block, mx, my, h, cx, cy, rad, dist, near,
                   which):
    """``_nearest_segments`` for points i0:i1."""
    m = a.shape[0]
    for i in range(i0, i1):
        px, py = pts[i, 0], pts[i, 1]
        # a first bound: the first segment of the block whose centre is nearest
        b0 = 0
        d0 = np.inf
        for b in range(cx.shape[0]):
            d = (px - cx[b]) ** 2 + (py - cy[b]) ** 2
            if d < d0:
                d0, b0 = d, b
        bj = b0 * block
        best, bx, by = _segment_d2(px, py, a[bj, 0], a[bj, 1], ab[bj, 0], ab[bj, 1])
        reach = np.sqrt(best)
        for b in range(cx.shape[0]):
            dx, dy = px - cx[b], py - cy[b]
            r = reach + rad[b]
            if dx * dx + dy * dy > r * r * (1.0 + 1e-12) + 1e-300:
                continue  # every point of the block is further than the best so far
            for j in range(b * block, min(m, (b + 1) * block)):
                dx, dy = px - mx[j], py - my[j]
                r = reach + h[j]
                if dx * dx + dy * dy > r * r * (1.0 + 1e-12) + 1e-300:
                    continue  # every point of j is further than the best so far
                d2, qx, qy = _segment_d2(px, py, a[j, 0], a[j, 1], ab[j, 0], ab[j, 1])
                if d2 < best or (d2 == best and index[j] < index[bj]):
                    best, bx, by, bj = d2, qx, qy, j
                    reach = np.sqrt(best)
        dist[i] = np.sqrt(best)
        near[i, 0], near[i, 1] = bx, by
        which[i] = bj


@njit(cache=True, parallel=True)
def _nearest_segments(pts, a, ab, index, block):
    """For each point: the distance to the nearest of the segments a + t·ab (t in [0, 1]),
    that nearest point and the segment's position (of equals, the one of lowest ``index``).
    The segments come in blocks of ``block`` (in an order that keeps a block's segments
    close together): a first bound from the block with the nearest centre, then a block
    whose bounding circle lies beyond the best distance so far is skipped whole, a segment
    whose own circle (about its midpoint, of its half length) does, unmeasured. Each point
    is measured alone, in parallel chunks (the same numbers at any thread count)."""
    n = pts.shape[0]
    mx, my, h, cx, cy, rad = _blocks(a, ab, block)
    dist = np.empty(n)
    near = np.empty((n, 2))
    which = np.empty(n, dtype=np.int64)
    step = 1024
    for c in prange((n + step - 1) // step):
        _nearest_range(c * step, min(n, (c + 1) * step), pts, a, ab, index, block, mx, my, h,
                       cx, cy, rad, dist, near, which)
    return dist, near, which


def nearest_free_edge(points, segments, boundary) -> NearestEdge:
    """The nearest point of ``segments`` (E, 2, 2) to each of ``points`` (N, 2), over every
    periodic image of the segments in ``boundary``.

    Exact: the points and the segments' midpoints are wrapped into the domain, the segments
    copied across every periodic direction (``boundary.periodic_images`` of the midpoints with
    a margin as large as the whole configuration, so every image that can be nearest is
    there); each point is measured against every copy whose bounding circle comes nearer
    than the best so far (``_nearest_segments``: the copies along a Hilbert curve, in blocks
    whose bounding circles are tested first; ties to the lowest copy index)."""
    given = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    pts = given.copy()
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    if not len(seg):
        raise NoFreeEdgeError("no free edge: every cell is surrounded by cells (periodic box) "
                              "or by the wall, so there is no distance to a free edge")
    n = len(pts)
    if n == 0:
        return NearestEdge(np.empty(0), np.empty((0, 2)), np.empty(0, dtype=np.int64))
    wrap = getattr(boundary, "wrap", None)
    half = 0.5 * (seg[:, 1] - seg[:, 0])
    mid = seg[:, 0] + half
    mid0 = mid.copy()
    if wrap is not None:
        wrap(pts)
        wrap(mid)
    h_max = float(np.hypot(half[:, 0], half[:, 1]).max())
    both = np.concatenate([pts, mid])
    reach = float(np.hypot(*(both.max(axis=0) - both.min(axis=0)))) + 2.0 * h_max + 1.0
    if hasattr(boundary, "periodic_images"):
        img, src = boundary.periodic_images(mid, reach)
    else:  # no periodic direction
        img, src = mid, np.arange(len(mid))
    # the copies along a Hilbert curve, so that each block of BLOCK of them lies close
    # together; ties still go to the lowest copy index, as over the copies in their order
    order = np.lexsort((np.arange(len(img)), curve_keys(img)))
    src, shift = src[order], (img - mid0[src])[order]
    a = seg[src, 0] + shift  # each copy's first end (exactly a for no shift)
    dist, near, j = _nearest_segments(pts, np.ascontiguousarray(a),
                                      np.ascontiguousarray(seg[src, 1] - seg[src, 0]), order,
                                      BLOCK)
    near += given - pts  # beside the points as given (wrapped or not)
    return NearestEdge(dist, near, src[j])


def edge_distance(points, segments, boundary) -> np.ndarray:
    """Distance (N,) of each point to the nearest of ``segments`` (``nearest_free_edge``)."""
    return nearest_free_edge(points, segments, boundary).distance


def free_edge_distance(snapshot) -> NearestEdge:
    """The nearest free edge of each cell of a ``Snapshot`` (its boundary's ``free_edges``)."""
    boundary = snapshot.geometry.boundary
    if not hasattr(boundary, "free_edges"):
        raise NoFreeEdgeError(f"the {getattr(boundary, 'kind', type(boundary).__name__)} "
                              "boundary defines no free edges")
    seg = boundary.free_edges(snapshot.position)
    if not len(seg):
        kind = getattr(boundary, "kind", type(boundary).__name__)
        raise NoFreeEdgeError(f"no free edge at step {snapshot.step} (t = {snapshot.time:g} hr, "
                              f"{kind} boundary): every cell is surrounded by cells or by the "
                              "wall, so there is no distance to a free edge")
    return nearest_free_edge(snapshot.position, seg, boundary)


def alignment(director, position, nearest: NearestEdge) -> np.ndarray:
    """cos 2φ, φ the angle between each cell's director and the direction to its nearest
    edge point: +1 elongated towards the edge, −1 along it; NaN for a cell on the edge."""
    u = nearest.point - np.asarray(position, dtype=np.float64)
    d = nearest.distance
    out = np.full(len(d), np.nan)
    ok = d > 0
    c = np.einsum("nc,nc->n", director[ok], u[ok]) / d[ok]
    out[ok] = 2.0 * c * c - 1.0
    return out


# -- profiles -----------------------------------------------------------------------------
@attrs.frozen
class EdgeProfiles:
    """Profiles by distance to the nearest free edge; every array has one value per bin."""

    edges: np.ndarray  # (B + 1,) bin edges, µm
    distance: np.ndarray  # (B,) bin centres, µm
    count: np.ndarray  # cells (cell-frames for a run) per bin
    area: np.ndarray  # mean A, µm²
    hexatic: np.ndarray  # mean |γ6|
    p_plus: np.ndarray  # fraction with s = 6 − z > 0
    p_minus: np.ndarray  # fraction with s < 0
    p_defect: np.ndarray  # fraction with s ≠ 0
    # the same fractions over the cells that touch no ghost (a cell on the edge has fewer cell
    # neighbours, so s > 0 there is mostly geometry; as ``Profiles.inner_p_plus``)
    inner_count: np.ndarray
    inner_p_plus: np.ndarray
    inner_p_minus: np.ndarray
    inner_p_defect: np.ndarray
    polarity: np.ndarray  # mean λ1 − λ2, µm²
    alignment: np.ndarray  # mean cos 2φ (director against the direction to the edge)
    speed: np.ndarray  # mean |v|, µm/hr
    motility: np.ndarray  # mean |m|, µm/hr
    frames: int = 1  # frames pooled
    times: tuple = (0.0, 0.0)  # first and last time pooled, hr


def _cell_values(snapshot, nearest: NearestEdge) -> dict:
    s = np.asarray(snapshot.charge)
    pol = snapshot.polarity
    m = snapshot.motility
    inner = np.where(np.asarray(snapshot.ghost_contact, dtype=bool), np.nan, 1.0)
    return {"area": snapshot.area, "hexatic": snapshot.hexatic,
            "p_plus": (s > 0).astype(float), "p_minus": (s < 0).astype(float),
            "p_defect": (s != 0).astype(float), "inner_p_plus": inner * (s > 0),
            "inner_p_minus": inner * (s < 0), "inner_p_defect": inner * (s != 0),
            "polarity": pol.magnitude,
            "alignment": alignment(pol.director, snapshot.position, nearest),
            "speed": snapshot.speed, "motility": np.hypot(m[:, 0], m[:, 1])}


class _Pool:
    """Sums and counts per bin, grown as further bins are needed."""

    def __init__(self, bin_width: float, max_distance: float | None):
        if not bin_width > 0:
            raise ValueError(f"edge profiles: bin_width must be positive, got {bin_width}")
        self.w = float(bin_width)
        self.nmax = None if max_distance is None else max(1, int(np.ceil(max_distance / self.w)))
        self.count = np.zeros(0)
        self.n = {q: np.zeros(0) for q in QUANTITIES}
        self.s = {q: np.zeros(0) for q in QUANTITIES}
        self.frames, self.t = 0, []

    def add(self, distance, values: dict, time: float) -> None:
        b = np.floor(np.asarray(distance) / self.w).astype(np.int64)
        keep = b >= 0 if self.nmax is None else (b >= 0) & (b < self.nmax)
        b = b[keep]
        nb = int(b.max()) + 1 if len(b) else 0
        nb = max(nb, len(self.count)) if self.nmax is None else self.nmax
        grow = lambda a: np.concatenate([a, np.zeros(nb - len(a))])  # noqa: E731
        self.count = grow(self.count) + np.bincount(b, minlength=nb)
        for q in QUANTITIES:
            v = np.asarray(values[q], dtype=np.float64)[keep]
            ok = np.isfinite(v)
            self.n[q] = grow(self.n[q]) + np.bincount(b[ok], minlength=nb)
            self.s[q] = grow(self.s[q]) + np.bincount(b[ok], weights=v[ok], minlength=nb)
        self.frames += 1
        self.t.append(float(time))

    def result(self) -> EdgeProfiles:
        nb = len(self.count)
        edges = np.arange(nb + 1) * self.w
        means = {}
        for q in QUANTITIES:
            out = np.full(nb, np.nan)
            np.divide(self.s[q], self.n[q], out=out, where=self.n[q] > 0)
            means[q] = out
        times = (min(self.t), max(self.t)) if self.t else (np.nan, np.nan)
        return EdgeProfiles(edges=edges, distance=0.5 * (edges[1:] + edges[:-1]),
                            count=self.count.astype(np.int64), frames=self.frames,
                            inner_count=self.n["inner_p_defect"].astype(np.int64),
                            times=times, **means)


def edge_profiles(snapshot, *, bin_width: float = BIN_WIDTH,
                  max_distance: float | None = None) -> EdgeProfiles:
    """Profiles of one ``Snapshot`` by distance to the nearest free edge (bins of
    ``bin_width`` µm from 0 to the furthest cell, or to ``max_distance``: cells beyond it
    are left out)."""
    nearest = free_edge_distance(snapshot)
    pool = _Pool(bin_width, max_distance)
    pool.add(nearest.distance, _cell_values(snapshot, nearest), snapshot.time)
    return pool.result()


def run_edge_profiles(path, *, t_min: float | None = None, t_max: float | None = None,
                      max_frames: int | None = None, frames=None, bin_width: float = BIN_WIDTH,
                      max_distance: float | None = None) -> EdgeProfiles:
    """Profiles by distance to the free edge pooled over the frames of the run at ``path``
    with t_min ≤ t ≤ t_max (default: all), at most ``max_frames`` of them, evenly spaced
    (default: all), or over the frame indices ``frames``; every cell of every frame pooled
    counts once. Frames without a free edge (a wound once it has closed) are left out; if no
    frame has one, ``NoFreeEdgeError``."""
    from ..io import open_run
    from .snapshot import Snapshot, run_boundary

    with open_run(Path(path)) as run:
        boundary = run_boundary(run)
        times = np.asarray(run.times)
        if frames is None:
            lo = -np.inf if t_min is None else t_min - 1e-9
            hi = np.inf if t_max is None else t_max + 1e-9
            ks = np.flatnonzero((times >= lo) & (times <= hi))
            if max_frames is not None and len(ks) > max_frames:
                pick = np.linspace(0, len(ks) - 1, max(int(max_frames), 1)).round()
                ks = ks[np.unique(pick.astype(int))]
        else:
            ks = np.asarray(frames, dtype=np.int64).reshape(-1) % max(len(times), 1)
        if not len(ks):
            raise WindowError(f"{path}: no frame between t = {t_min} and {t_max} hr (the run "
                              f"has {len(times)} frames)")
        pool = _Pool(bin_width, max_distance)
        closed = None
        for k in ks:
            snap = Snapshot.from_frame(run.frame(int(k)), boundary)
            try:
                nearest = free_edge_distance(snap)
            except NoFreeEdgeError as e:
                closed = e
                continue
            pool.add(nearest.distance, _cell_values(snap, nearest), snap.time)
        if closed is not None and not pool.frames:
            raise NoFreeEdgeError(f"{path}: no free edge in any of the {len(ks)} frames asked "
                                  f"for ({closed})")
    return pool.result()


def time_windows(times, windows: int, max_frames: int | None = None) -> list[np.ndarray]:
    """The frame indices of ``windows`` equal spans of time over the run's ``times`` (the
    last span closed, the others half open), each thinned to at most ``max_frames`` evenly
    spaced frames; spans without a frame are left out."""
    times = np.asarray(times, dtype=np.float64)
    if not len(times):
        return []
    cuts = np.linspace(times[0], times[-1], int(windows) + 1)
    out = []
    for i in range(int(windows)):
        last = i == int(windows) - 1
        ks = np.flatnonzero((times >= cuts[i]) & ((times <= cuts[i + 1]) if last
                                                   else (times < cuts[i + 1])))
        if max_frames is not None and len(ks) > max_frames:
            ks = ks[np.unique(np.linspace(0, len(ks) - 1, int(max_frames)).round()
                              .astype(int))]
        if len(ks):
            out.append(ks)
    return out
