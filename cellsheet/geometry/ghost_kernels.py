"""Compiled loops of the boundary (``boundary.py``): the alpha boundary read off the cells'
mesh, the ghost candidates along it (edges, corner arcs, rings around lone cells) and which of
them are kept, and the wrap of y into the strip. Conventions: ``delaunay_kernels``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .delaunay_kernels import _next, _prev


@njit(cache=True)
def alpha_boundary(tris, nbr, radius, alpha, k_points, first_fixed):
    """Boundary of the alpha complex: the sides of kept triangles (circumradius <= alpha, all
    corners cells or their images, i.e. below row ``first_fixed`` where anchors and frame
    begin) whose neighbour across is not kept, oriented with the kept triangle on their left,
    and which points belong to no kept triangle."""
    m = tris.shape[0]
    kept = np.empty(m, dtype=np.bool_)
    _keep(0, m, tris, radius, alpha, first_fixed, kept)
    covered = np.zeros(k_points, dtype=np.bool_)
    nb = _cover(0, m, tris, nbr, kept, covered)
    edges = np.empty((nb, 2), dtype=np.int64)
    _sides(0, m, tris, nbr, kept, edges, 0)
    return edges, covered


@njit(cache=True, parallel=True)
def alpha_boundary_parallel(tris, nbr, radius, alpha, k_points, first_fixed, chunk):
    """``alpha_boundary`` over chunks of ``chunk`` triangles in parallel: each chunk counts its
    boundary sides, a serial prefix sum gives each its first row, and each writes its sides in
    triangle order (the serial kernel's rows). ``covered`` is set by every chunk: threads may
    store the same True into one point's byte, and nothing else is ever stored there."""
    m = tris.shape[0]
    chunks = (m + chunk - 1) // chunk
    kept = np.empty(m, dtype=np.bool_)
    for c in prange(chunks):
        _keep(c * chunk, min(m, (c + 1) * chunk), tris, radius, alpha, first_fixed, kept)
    covered = np.zeros(k_points, dtype=np.bool_)
    start = np.zeros(chunks + 1, dtype=np.int64)
    for c in prange(chunks):
        start[c + 1] = _cover(c * chunk, min(m, (c + 1) * chunk), tris, nbr, kept, covered)
    for c in range(chunks):
        start[c + 1] += start[c]
    edges = np.empty((start[chunks], 2), dtype=np.int64)
    for c in prange(chunks):
        if start[c + 1] > start[c]:  # most chunks lie inside the sheet: not read again
            _sides(c * chunk, min(m, (c + 1) * chunk), tris, nbr, kept, edges, start[c])
    return edges, covered


@njit(cache=True)
def _keep(t0, t1, tris, radius, alpha, first_fixed, kept):
    """``alpha_boundary``'s kept triangles among t0:t1."""
    for t in range(t0, t1):
        kept[t] = radius[t] <= alpha
        if (tris[t, 0] >= first_fixed or tris[t, 1] >= first_fixed
                or tris[t, 2] >= first_fixed):
            kept[t] = False


@njit(cache=True)
def _cover(t0, t1, tris, nbr, kept, covered):
    """The corners of the kept triangles among t0:t1 marked covered; returns how many of
    their sides are on the boundary."""
    nb = 0
    for t in range(t0, t1):
        if not kept[t]:
            continue
        for k in range(3):
            covered[tris[t, k]] = True
            o = nbr[t, _prev(k)]
            if o < 0 or not kept[o]:
                nb += 1
    return nb


@njit(cache=True)
def _sides(t0, t1, tris, nbr, kept, edges, j):
    """The boundary sides of the kept triangles among t0:t1, written from row ``j`` on."""
    for t in range(t0, t1):
        if not kept[t]:
            continue
        for k in range(3):
            o = nbr[t, _prev(k)]
            if o < 0 or not kept[o]:
                edges[j, 0] = tris[t, k]
                edges[j, 1] = tris[t, _next(k)]
                j += 1


@njit(cache=True)
def _bins(points, size):
    """A uniform grid of square bins of side ``size`` over ``points``: (origin x, origin y,
    bins along x, bins along y, start of each bin's run, point indices sorted by bin)."""
    k = points.shape[0]
    x0 = np.inf
    y0 = np.inf
    x1 = -np.inf
    y1 = -np.inf
    for i in range(k):
        x0 = min(x0, points[i, 0])
        y0 = min(y0, points[i, 1])
        x1 = max(x1, points[i, 0])
        y1 = max(y1, points[i, 1])
    nx = int((x1 - x0) / size) + 1
    ny = int((y1 - y0) / size) + 1
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    where = np.empty(k, dtype=np.int64)
    for i in range(k):
        b = int((points[i, 0] - x0) / size) * ny + int((points[i, 1] - y0) / size)
        where[i] = b
        start[b + 1] += 1
    for b in range(nx * ny):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    items = np.empty(k, dtype=np.int64)
    for i in range(k):
        items[fill[where[i]]] = i
        fill[where[i]] += 1
    return x0, y0, nx, ny, start, items


@njit(cache=True, inline="always")
def _near(px, py, x0, y0, size, nx, ny, start, items, out):
    """The items in the 3 x 3 bins around (px, py), written to ``out``; returns how many."""
    bx = int(np.floor((px - x0) / size))
    by = int(np.floor((py - y0) / size))
    c = 0
    for cx in range(max(bx - 1, 0), min(bx + 2, nx)):
        for cy in range(max(by - 1, 0), min(by + 2, ny)):
            b = cx * ny + cy
            for s in range(start[b], start[b + 1]):
                out[c] = items[s]
                c += 1
    return c


@njit(cache=True)
def edge_ghosts(seg, r, h):
    """Points at distance r right of (outside) each edge p -> q, m = max(1, ceil(L/h)) of
    them at p + (k + 1/2)/m (q - p), k = 0 .. m-1 (``boundary.Boundary.ghosts``)."""
    e = seg.shape[0]
    count = np.empty(e, dtype=np.int64)
    total = 0
    for k in range(e):
        ln = np.hypot(seg[k, 1, 0] - seg[k, 0, 0], seg[k, 1, 1] - seg[k, 0, 1])
        c = max(1, np.int64(np.ceil(ln / h)))
        count[k] = c
        total += c
    out = np.empty((total, 2))
    j = 0
    for k in range(e):
        dx = seg[k, 1, 0] - seg[k, 0, 0]
        dy = seg[k, 1, 1] - seg[k, 0, 1]
        ln = np.hypot(dx, dy)
        nx = dy / ln  # the unit normal to the right
        ny = -dx / ln
        c = count[k]
        for i in range(c):
            t = (i + 0.5) / c
            out[j, 0] = seg[k, 0, 0] + t * dx + r * nx
            out[j, 1] = seg[k, 0, 1] + t * dy + r * ny
            j += 1
    return out


@njit(cache=True, inline="always")
def _mod(a, b):
    """numpy's float remainder (the sign of b; exact, from fmod)."""
    m = np.fmod(a, b)
    if m != 0.0:
        if (b < 0.0) != (m < 0.0):
            m += b
    else:
        m = 0.0 if b > 0.0 else -0.0
    return m


@njit(cache=True)
def wrap_y(positions, height):
    """y into [0, height) in place: numpy's remainder (``_mod``), and exactly ``height``
    (from a tiny negative y) to 0. A y already in (0, height) is its own remainder (fmod of
    a smaller magnitude is exact), so it is left as it is: nearly every cell of a step, and
    fmod costs 7 ns a call here (the whole loop 12.7 -> 2.0 µs at 1 520 cells)."""
    for i in range(positions.shape[0]):
        y0 = positions[i, 1]
        if 0.0 < y0 < height:
            continue
        y = _mod(y0, height)
        positions[i, 1] = 0.0 if y >= height else y


@njit(cache=True)
def corner_arcs(seg, vertex, th_out, th_back, k_points, step):
    """Centres and angles of the ghosts on the offset arcs around convex corners.

    At a boundary vertex each outgoing edge pairs with the first incident boundary edge met
    clockwise from it; the exterior wedge between them carries an arc where it exceeds a
    half turn, and the ghosts sit at the grid angles k*step strictly inside it. ``vertex``
    (E, 2) names the points each edge joins (rows below ``k_points``); ``th_out`` and
    ``th_back`` are the directions of each edge leaving its start and pointing back from its
    end (numpy's arctan2, computed by the caller). Returns (centres (C, 2), angles (C,)); the
    ghost is centre + r (cos, sin)(angle)."""
    e = seg.shape[0]
    # the incident directions grouped by vertex, each group by angle (a stable sort, as
    # numpy's lexsort by vertex then angle)
    count = np.zeros(k_points + 1, dtype=np.int64)
    for i in range(e):
        count[vertex[i, 0] + 1] += 1
        count[vertex[i, 1] + 1] += 1
    for v in range(k_points):
        count[v + 1] += count[v]
    fill = count[:-1].copy()
    item = np.empty(2 * e, dtype=np.int64)  # i < e: edge i leaving; i >= e: edge i-e arriving
    ang = np.empty(2 * e)
    for i in range(2 * e):
        v = vertex[i, 0] if i < e else vertex[i - e, 1]
        a = th_out[i] if i < e else th_back[i - e]
        j = fill[v]
        fill[v] += 1
        while j > count[v] and ang[j - 1] > a:  # insertion within the group
            item[j] = item[j - 1]
            ang[j] = ang[j - 1]
            j -= 1
        item[j] = i
        ang[j] = a
    first_grid = np.empty(2 * e)
    ngrid = np.zeros(2 * e, dtype=np.int64)
    eps = 1e-9  # an arc ending exactly on a grid angle leaves it out on both sides of a mirror
    total = 0
    for v in range(k_points):
        lo_g = count[v]
        hi_g = count[v + 1]
        for j in range(lo_g, hi_g):
            prev = hi_g - 1 if j == lo_g else j - 1  # next clockwise = previous counter-clockwise
            if item[j] >= e or item[prev] < e:  # an outgoing edge after an incoming one
                continue
            arc = _mod(ang[j] - ang[prev], 2 * np.pi) - np.pi
            if not arc > 1e-12:
                continue
            lo = ang[prev] + 0.5 * np.pi  # the arc runs counter-clockwise from lo over arc
            f = np.floor((lo + eps) / step) + 1
            c = max(0, np.int64(np.ceil((lo + arc - eps) / step) - f))
            first_grid[j] = f
            ngrid[j] = c
            total += c
    centre = np.empty((total, 2))
    theta = np.empty(total)
    q = 0
    for j in range(2 * e):
        for k in range(ngrid[j]):
            i = item[j]
            centre[q, 0] = seg[i, 0, 0]
            centre[q, 1] = seg[i, 0, 1]
            theta[q] = (first_grid[j] + k) * step
            q += 1
    return centre, theta


@njit(cache=True)
def too_close(g, seg, mid, half, lonely, tol):
    """Candidates within ``tol`` of a lone point (distance <= tol) or closer than ``tol`` to a
    boundary edge (the segment distance, clamped to its ends)."""
    out = np.zeros(g.shape[0], dtype=np.bool_)
    for i in range(g.shape[0]):
        for q in range(lonely.shape[0]):
            dx = g[i, 0] - lonely[q, 0]
            dy = g[i, 1] - lonely[q, 1]
            if np.sqrt(dx * dx + dy * dy) <= tol:
                out[i] = True
    if seg.shape[0] == 0:
        return out
    size = tol + half.max()
    x0, y0, nx, ny, start, items = _bins(mid, size)
    near = np.empty(seg.shape[0], dtype=np.int64)
    for i in range(g.shape[0]):
        if out[i]:
            continue
        for q in range(_near(g[i, 0], g[i, 1], x0, y0, size, nx, ny, start, items, near)):
            e = near[q]
            px = seg[e, 0, 0]
            py = seg[e, 0, 1]
            dx = seg[e, 1, 0] - px
            dy = seg[e, 1, 1] - py
            gx = g[i, 0] - px
            gy = g[i, 1] - py
            t = (gx * dx + gy * dy) / (dx * dx + dy * dy)
            t = min(max(t, 0.0), 1.0)
            if np.hypot(gx - t * dx, gy - t * dy) < tol:
                out[i] = True
    return out


@njit(cache=True)
def clear_edges(ghosts, seg, mid, half, rounds):
    """Push ghosts out of the diametral circles of the boundary edges.

    A ghost inside the circle on edge (p, q), i.e. with (g-p)·(g-q) < 0, could replace the
    Delaunay edge p-q and cut two neighbouring boundary cells apart (this happens for edges
    longer than 2 r_offset). Each round moves every ghost inside some circle radially out of
    the one it is deepest in, all from the same positions, so the cells stay in contact and
    stay closed; ghosts still inside after the last round are flagged (the caller drops
    them). Returns (positions, inside)."""
    g = ghosts.copy()
    k = g.shape[0]
    inside = np.zeros(k, dtype=np.bool_)
    if k == 0 or seg.shape[0] == 0:
        return g, inside
    reach = 1.0 + 1e-6  # just outside the circle, off the degenerate cocircular position
    size = half.max()
    x0, y0, nx, ny, start, items = _bins(mid, size)
    deepest = np.empty(k, dtype=np.int64)
    near = np.empty(seg.shape[0], dtype=np.int64)
    for _ in range(rounds + 1):
        any_inside = False
        for i in range(k):
            best = 0.0
            deepest[i] = -1
            for q in range(_near(g[i, 0], g[i, 1], x0, y0, size, nx, ny, start, items, near)):
                e = near[q]
                dx = g[i, 0] - mid[e, 0]
                dy = g[i, 1] - mid[e, 1]
                depth = half[e] - np.sqrt(dx * dx + dy * dy)
                if depth > best or (depth > 0.0 and depth == best and e < deepest[i]):
                    best = depth
                    deepest[i] = e
            inside[i] = deepest[i] >= 0
            any_inside = any_inside or inside[i]
        if not any_inside:
            return g, inside
        for i in range(k):
            e = deepest[i]
            if e < 0:
                continue
            ox = g[i, 0] - mid[e, 0]
            oy = g[i, 1] - mid[e, 1]
            norm = np.hypot(ox, oy)
            if norm > 1e-12:
                ux = ox / max(norm, 1e-300)
                uy = oy / max(norm, 1e-300)
            else:  # a ghost exactly at a midpoint goes along the edge's outward normal
                nx_ = seg[e, 1, 1] - seg[e, 0, 1]
                ny_ = -(seg[e, 1, 0] - seg[e, 0, 0])
                nn = np.hypot(nx_, ny_)
                ux = nx_ / nn
                uy = ny_ / nn
            g[i, 0] = mid[e, 0] + ux * (half[e] * reach)
            g[i, 1] = mid[e, 1] + uy * (half[e] * reach)
    return g, inside


@njit(cache=True)
def ghost_candidates(edge, centre, cos_t, sin_t, lonely, ring, r):
    """The ghost candidates in order: edge ghosts, then corner ghosts centre + r (cos, sin),
    then the ring around each lone point."""
    total = edge.shape[0] + centre.shape[0] + lonely.shape[0] * ring.shape[0]
    cand = np.empty((total, 2))
    c = 0
    for i in range(edge.shape[0]):
        cand[c, 0] = edge[i, 0]
        cand[c, 1] = edge[i, 1]
        c += 1
    for i in range(centre.shape[0]):
        cand[c, 0] = centre[i, 0] + r * cos_t[i]
        cand[c, 1] = centre[i, 1] + r * sin_t[i]
        c += 1
    for i in range(lonely.shape[0]):
        for k in range(ring.shape[0]):
            cand[c, 0] = lonely[i, 0] + ring[k, 0]
            cand[c, 1] = lonely[i, 1] + ring[k, 1]
            c += 1
    return cand


@njit(cache=True)
def edge_circles(seg):
    """Midpoint and half length of each boundary edge (its diametral circle)."""
    e = seg.shape[0]
    mid = np.empty((e, 2))
    half = np.empty(e)
    for k in range(e):
        mid[k, 0] = 0.5 * (seg[k, 0, 0] + seg[k, 1, 0])
        mid[k, 1] = 0.5 * (seg[k, 0, 1] + seg[k, 1, 1])
        half[k] = 0.5 * np.hypot(seg[k, 1, 0] - seg[k, 0, 0], seg[k, 1, 1] - seg[k, 0, 1])
    return mid, half


@njit(cache=True)
def clear_of_boundary(g, seg, mid, half, lonely, tol, rounds):
    """The candidates ``g`` less those within ``tol`` of the boundary, pushed out of the
    diametral circles of the boundary edges (``clear_edges``); returns (ghosts, inside: still
    in a circle after ``rounds``, to be dropped)."""
    close = too_close(g, seg, mid, half, lonely, tol)
    kept = 0
    for i in range(g.shape[0]):
        if not close[i]:
            g[kept, 0] = g[i, 0]
            g[kept, 1] = g[i, 1]
            kept += 1
    return clear_edges(g[:kept], seg, mid, half, rounds)


@njit(cache=True)
def keep_ghosts(edge, centre, cos_t, sin_t, lonely, ring, r, height, seg, tol, rounds):
    """The ghost candidates (``ghost_candidates``) inside the strip [0, height), less those
    within ``tol`` of the boundary, pushed out of the diametral circles of the boundary edges
    (``clear_of_boundary``)."""
    cand = ghost_candidates(edge, centre, cos_t, sin_t, lonely, ring, r)
    inside_strip = 0
    for i in range(cand.shape[0]):
        if cand[i, 1] >= 0.0 and cand[i, 1] < height:
            cand[inside_strip, 0] = cand[i, 0]
            cand[inside_strip, 1] = cand[i, 1]
            inside_strip += 1
    mid, half = edge_circles(seg)
    g, inside = clear_of_boundary(cand[:inside_strip], seg, mid, half, lonely, tol, rounds)
    out = np.empty((g.shape[0] - np.count_nonzero(inside), 2))
    j = 0
    for i in range(g.shape[0]):
        if not inside[i]:
            out[j, 0] = g[i, 0]
            out[j, 1] = g[i, 1]
            j += 1
    return out
