"""Compiled loops of the shape energy (``shape.py``): which cells it counts, and its gradient
through the Voronoi vertices.

Notation. Triangle t = (a, b, c), counter-clockwise, has circumcentre h_t, a Voronoi vertex
of the cells at its three corners. Around a corner p = corner k of t, the polygon of p runs
counter-clockwise through ... h_prev, h_t, h_next ..., where h_next is the circumcentre of the
triangle across the side p-r (opposite corner q = next(k)) and h_prev that of the triangle
across p-q (opposite r = prev(k)): ``nbr[t, next(k)]`` and ``nbr[t, prev(k)]``.

For one polygon, A = ½ Σ h_m × h_{m+1} and P = Σ |h_{m+1} − h_m| give

    ∂A/∂h_m = ½ R(h_{m+1} − h_{m−1}),  R(x, y) = (y, −x)
    ∂P/∂h_m = (h_m − h_{m−1})/|h_m − h_{m−1}| + (h_m − h_{m+1})/|h_m − h_{m+1}|

(a side of length exactly zero, four exactly cocircular points, contributes nothing: any
value in [−1, 1] of its unit vector is a subgradient of that corner of |·|). The energy's
gradient with respect to one vertex is G_t = Σ over the counted corners p of t of
2K_A(A_p − A0) ∂A_p/∂h_t + 2K_P(P_p − P0) ∂P_p/∂h_t.

The vertex moves with its triangle's corners: h solves 2(b − a)·h = |b|² − |a|² and
2(c − a)·h = |c|² − |a|². Differentiating these two lines (implicit differentiation) gives,
with u = b − a, v = c − a and (w₁, w₂) = [u v]⁻¹ G_t,

    Jᵀ_b G_t = (b − h) w₁,  Jᵀ_c G_t = (c − h) w₂,  Jᵀ_a G_t = (h − a)(w₁ + w₂)

(the three sum to G_t: a rigid translation moves h with it). The force on a cell is minus
the sum of these over every copy of it (images move with their cell), one 2x2 solve per
triangle.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def counted_cells(owner, tris, n):
    """(n,) bool: cells whose every Delaunay neighbour is a cell or an image of one, i.e.
    whose Voronoi polygon is made of cells alone. A cell with a ghost (or a fixed far point)
    among its neighbours is not counted: its polygon is closed by the boundary construction."""
    out = np.ones(n, dtype=np.bool_)
    for t in range(tris.shape[0]):
        touches = False
        for k in range(3):
            if owner[tris[t, k]] < 0:
                touches = True
        if touches:
            for k in range(3):
                p = tris[t, k]
                if p < n:
                    out[p] = False
    return out


@njit(cache=True)
def energy(areas, perimeters, counted, KA, A0, KP, P0):
    """Σ over counted cells of K_A (A − A0)² + K_P (P − P0)²."""
    e = 0.0
    for p in range(areas.shape[0]):
        if counted[p]:
            da = areas[p] - A0
            dp = perimeters[p] - P0
            e += KA * da * da + KP * dp * dp
    return e


@njit(cache=True)
def shape_force(pts, owner, tris, nbr, cc, areas, perimeters, counted, KA, A0, KP, P0, n):
    """(n, 2): −∂E/∂r_i of the shape energy over the counted cells (module docstring)."""
    m = tris.shape[0]
    g = np.zeros((m, 2))
    for t in range(m):
        hx = cc[t, 0]
        hy = cc[t, 1]
        for k in range(3):
            p = tris[t, k]
            if p >= n or not counted[p]:
                continue
            kn = k + 1 if k < 2 else 0
            kp = k - 1 if k > 0 else 2
            tn = nbr[t, kn]  # across p-r: the next vertex counter-clockwise
            tp = nbr[t, kp]  # across p-q: the previous one
            nx = cc[tn, 0]
            ny = cc[tn, 1]
            qx = cc[tp, 0]
            qy = cc[tp, 1]
            ca = 2.0 * KA * (areas[p] - A0)
            cp = 2.0 * KP * (perimeters[p] - P0)
            gx = ca * 0.5 * (ny - qy)
            gy = ca * 0.5 * (qx - nx)
            dx = hx - qx
            dy = hy - qy
            ln = np.sqrt(dx * dx + dy * dy)
            if ln > 0.0:
                gx += cp * dx / ln
                gy += cp * dy / ln
            dx = hx - nx
            dy = hy - ny
            ln = np.sqrt(dx * dx + dy * dy)
            if ln > 0.0:
                gx += cp * dx / ln
                gy += cp * dy / ln
            g[t, 0] += gx
            g[t, 1] += gy
    force = np.zeros((n, 2))
    for t in range(m):
        gx = g[t, 0]
        gy = g[t, 1]
        if gx == 0.0 and gy == 0.0:
            continue
        a = tris[t, 0]
        b = tris[t, 1]
        c = tris[t, 2]
        ux = pts[b, 0] - pts[a, 0]
        uy = pts[b, 1] - pts[a, 1]
        vx = pts[c, 0] - pts[a, 0]
        vy = pts[c, 1] - pts[a, 1]
        det = ux * vy - uy * vx
        w1 = (vy * gx - vx * gy) / det
        w2 = (ux * gy - uy * gx) / det
        hx = cc[t, 0]
        hy = cc[t, 1]
        oa = owner[a]
        ob = owner[b]
        oc = owner[c]
        # force = −gradient
        if oa >= 0:
            force[oa, 0] -= (hx - pts[a, 0]) * (w1 + w2)
            force[oa, 1] -= (hy - pts[a, 1]) * (w1 + w2)
        if ob >= 0:
            force[ob, 0] -= (pts[b, 0] - hx) * w1
            force[ob, 1] -= (pts[b, 1] - hy) * w1
        if oc >= 0:
            force[oc, 0] -= (pts[c, 0] - hx) * w2
            force[oc, 1] -= (pts[c, 1] - hy) * w2
    return force
