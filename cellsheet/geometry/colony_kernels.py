"""Compiled loops of the boundaries without a wall (``cellsheet.colonies``: the island and the
wound): the ghost candidates kept inside a box (both axes, unlike the strip's
``ghost_kernels.keep_ghosts``, which keeps y in [0, height)). The cells' mesh extended by the
ghosts and ghost images a boundary gives is ``voronoi_kernels.with_points``. Conventions:
``delaunay_kernels``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .ghost_kernels import clear_of_boundary, edge_circles, ghost_candidates


@njit(cache=True)
def keep_ghosts_in_box(edge, centre, cos_t, sin_t, lonely, ring, r, x_lo, x_hi, y_lo, y_hi,
                       seg, tol, rounds):
    """The ghost candidates (``ghost_kernels.ghost_candidates``) less those within ``tol`` of
    the boundary, pushed out of the diametral circles of the boundary edges
    (``ghost_kernels.clear_of_boundary``), and of those the ones inside [x_lo, x_hi) x
    [y_lo, y_hi) (infinite bounds: all)."""
    g = ghost_candidates(edge, centre, cos_t, sin_t, lonely, ring, r)
    mid, half = edge_circles(seg)
    # only the candidates near the box (each ghost is kept or moved on its own, and each
    # round of clear_edges moves it by at most the longest edge)
    reach = 0.0
    for k in range(seg.shape[0]):
        reach = max(reach, 2.0 * half[k])
    reach = (rounds + 1) * reach + r
    kept = 0
    for i in range(g.shape[0]):
        if (g[i, 0] >= x_lo - reach and g[i, 0] < x_hi + reach
                and g[i, 1] >= y_lo - reach and g[i, 1] < y_hi + reach):
            g[kept, 0] = g[i, 0]
            g[kept, 1] = g[i, 1]
            kept += 1
    g, inside = clear_of_boundary(g[:kept], seg, mid, half, lonely, tol, rounds)
    n_out = 0
    for i in range(g.shape[0]):
        if (not inside[i] and g[i, 0] >= x_lo and g[i, 0] < x_hi and g[i, 1] >= y_lo
                and g[i, 1] < y_hi):
            n_out += 1
    out = np.empty((n_out, 2))
    j = 0
    for i in range(g.shape[0]):
        if (not inside[i] and g[i, 0] >= x_lo and g[i, 0] < x_hi and g[i, 1] >= y_lo
                and g[i, 1] < y_hi):
            out[j, 0] = g[i, 0]
            out[j, 1] = g[i, 1]
            j += 1
    return out


CURVE_CELL = 20.0  # µm: the squares of ``curve_keys`` (the strip's bands of x are as wide)
CURVE_BITS = 21  # 2^21 squares a side: ±21 m about the origin


def curve_keys(points: np.ndarray) -> np.ndarray:
    """``hilbert_keys`` of ``points`` over squares of ``CURVE_CELL``: the order along which
    the colonies insert their ghosts and the edge search blocks its segments."""
    return hilbert_keys(np.ascontiguousarray(points, dtype=np.float64), CURVE_CELL, CURVE_BITS)


@njit(cache=True)
def hilbert_keys(points, cell, bits):
    """For each point, the index along a Hilbert curve of the square of side ``cell`` it
    falls in (the grid of 2^bits squares a side, centred on the origin): consecutive indices
    are neighbouring squares, so points sorted by it stay close to each other wherever the
    boundary runs (round a disc, along two sides of a gap)."""
    n = points.shape[0]
    side = 1 << bits
    half = side // 2
    keys = np.empty(n, dtype=np.int64)
    for p in range(n):
        x = min(max(int(np.floor(points[p, 0] / cell)) + half, 0), side - 1)
        y = min(max(int(np.floor(points[p, 1] / cell)) + half, 0), side - 1)
        d = 0
        s = half
        while s > 0:  # the classic xy -> d of a Hilbert curve: quadrant, then rotate
            rx = 1 if (x & s) > 0 else 0
            ry = 1 if (y & s) > 0 else 0
            d += s * s * ((3 * rx) ^ ry)
            if ry == 0:
                if rx == 1:
                    x = s - 1 - x
                    y = s - 1 - y
                x, y = y, x
            s //= 2
        keys[p] = d
    return keys
