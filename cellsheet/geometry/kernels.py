"""Compiled loops over a Delaunay triangulation with its triangle adjacency.

Every Voronoi product of a cell is a sum over the Delaunay triangles around it, and every
Delaunay edge p -> q of a counter-clockwise triangle has exactly one other triangle across it
(the neighbour opposite the third corner). One pass over the triangles therefore gives areas,
centroids, furthest vertices and the directed neighbour edges with their dual lengths, with no
sorting or set operations. The loops are compiled with numba (cached on disk, so only the
first run of a new installation pays the compilation).

Conventions: triangles (M, 3) counter-clockwise; ``nbr[t, k]`` is the triangle opposite corner
k of triangle t (-1 on the hull), as Triangle and Qhull both report it.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _next(k):
    """(k + 1) % 3 for a corner k in 0, 1, 2, without the division (it costs a fifth of the
    per-cell pass)."""
    return k + 1 if k < 2 else 0


@njit(cache=True, inline="always")
def _prev(k):
    """(k + 2) % 3 for a corner k in 0, 1, 2."""
    return k - 1 if k > 0 else 2


@njit(cache=True, inline="always")
def _before(pts, i, j):
    """Point i sorts before point j (by x, then y): an order that depends on coordinates
    only, not on how the points or triangles happen to be numbered."""
    return pts[i, 0] < pts[j, 0] or (pts[i, 0] == pts[j, 0] and pts[i, 1] < pts[j, 1])


@njit(cache=True)
def refresh_circumcentres(pts, tris, cc_old, rad_old, changed):
    """Circumcentres (M, 2) and circumradii (M,), kept from ``cc_old``/``rad_old`` where a
    triangle kept its slot and its corners (``changed[t]`` False, t below the old count) and
    computed for the rest.

    Each is computed relative to the corner opposite the longest edge: its two edge vectors
    are the short ones, so the cross product keeps its digits even for slivers whose other
    corners nearly coincide. Ties go to the corner that sorts first, so the result does not
    depend on how a triangle is stored. (One loop with the arithmetic written out: numba
    makes a helper that writes arrays or returns a tuple two to three times slower here.)"""
    m = tris.shape[0]
    m_old = cc_old.shape[0]
    cc = np.empty((m, 2))
    rad = np.empty(m)
    for t in range(m):
        if t < m_old and not changed[t]:
            cc[t, 0] = cc_old[t, 0]
            cc[t, 1] = cc_old[t, 1]
            rad[t] = rad_old[t]
            continue
        best = 0
        longest = -1.0
        for k in range(3):  # edge opposite corner k joins corners k+1 and k+2
            b = tris[t, _next(k)]
            c = tris[t, _prev(k)]
            dx = pts[c, 0] - pts[b, 0]
            dy = pts[c, 1] - pts[b, 1]
            ln = dx * dx + dy * dy
            if ln > longest or (ln == longest and _before(pts, tris[t, k], tris[t, best])):
                longest = ln
                best = k
        a = tris[t, best]
        b = tris[t, _next(best)]
        c = tris[t, _prev(best)]
        abx = pts[b, 0] - pts[a, 0]
        aby = pts[b, 1] - pts[a, 1]
        acx = pts[c, 0] - pts[a, 0]
        acy = pts[c, 1] - pts[a, 1]
        d = 2.0 * (abx * acy - aby * acx)
        ab2 = abx * abx + aby * aby
        ac2 = acx * acx + acy * acy
        if d == 0.0:
            ux = np.inf
            uy = np.inf
        else:
            ux = (acy * ab2 - aby * ac2) / d
            uy = (abx * ac2 - acx * ab2) / d
        cc[t, 0] = pts[a, 0] + ux
        cc[t, 1] = pts[a, 1] + uy
        rad[t] = np.sqrt(ux * ux + uy * uy)
    return cc, rad


_NONE_KEPT = (np.empty((0, 2)), np.empty(0), np.zeros(0, dtype=np.bool_))


def circumcentres(pts, tris):
    """Circumcentres (M, 2) and circumradii (M,) of every triangle (see
    ``refresh_circumcentres``)."""
    return refresh_circumcentres(pts, tris, *_NONE_KEPT)


@njit(cache=True)
def voronoi_cells(pts, tris, nbr, cc, n, frame0, frame1):
    """Per-cell products for the first ``n`` points (rows frame0:frame1 are a far frame: a
    cell that reaches it is open, like one on the hull).

    Returns (areas (n,), moments (n, 2) about the particle, furthest vertex distance (n,, 0
    for a cell in no triangle) and the vertex (n, 2), edge arrays grouped by source cell:
    src, dst, length,
    the first cell with an open star (-1 if none), the first cell in no triangle (-1)).

    Each corner (t, k) of a cell p adds the two sub-triangles (p, mid(p,q), c_t) and
    (p, c_t, mid(p,r)) with q, r the next and previous corners: summed over the star they give
    the exact polygon area and first moment, obtuse triangles included. A cell's corners are
    taken in the order of their q (by coordinates), so every sum is rounded the same way
    whatever the numbering of points and triangles (a kept mesh and a fresh one agree to
    the last bit)."""
    m = tris.shape[0]
    count = np.zeros(n + 1, dtype=np.int64)
    for t in range(m):
        for k in range(3):
            p = tris[t, k]
            if p < n:
                count[p + 1] += 1
    lost = -1
    for p in range(n):
        if count[p + 1] == 0:
            lost = p
            break
    for p in range(n):
        count[p + 1] += count[p]
    e = count[n]
    ct = np.empty(e, dtype=np.int64)  # corner: triangle and position, grouped by cell
    ck = np.empty(e, dtype=np.int64)
    fill = count[:n].copy()
    for t in range(m):
        for k in range(3):
            p = tris[t, k]
            if p < n:
                ct[fill[p]] = t
                ck[fill[p]] = k
                fill[p] += 1
    area = np.zeros(n)
    mom = np.zeros((n, 2))
    far = np.full(n, -1.0)
    far_t = np.full(n, -1, dtype=np.int64)
    src = np.empty(e, dtype=np.int64)
    dst = np.empty(e, dtype=np.int64)
    length = np.empty(e)
    open_cell = -1
    widest = 0
    for p in range(n):
        widest = max(widest, count[p + 1] - count[p])
    qx = np.empty(widest)  # the star of one cell: coordinates of each corner's q
    qy = np.empty(widest)
    for p in range(n):
        lo = count[p]
        hi = count[p + 1]
        for i in range(lo, hi):  # insertion sort of the star by q (x, then y)
            t0 = ct[i]
            k0 = ck[i]
            q0 = tris[t0, _next(k0)]
            x0 = pts[q0, 0]
            y0 = pts[q0, 1]
            j = i - 1
            while j >= lo and (x0 < qx[j - lo] or (x0 == qx[j - lo] and y0 < qy[j - lo])):
                ct[j + 1] = ct[j]
                ck[j + 1] = ck[j]
                qx[j + 1 - lo] = qx[j - lo]
                qy[j + 1 - lo] = qy[j - lo]
                j -= 1
            ct[j + 1] = t0
            ck[j + 1] = k0
            qx[j + 1 - lo] = x0
            qy[j + 1 - lo] = y0
        px = pts[p, 0]
        py = pts[p, 1]
        # the sums in locals (numba cannot keep area[p] in a register: arrays may alias)
        ar = 0.0
        m0 = 0.0
        m1 = 0.0
        fd = -1.0
        ft = -1
        for j in range(lo, hi):
            t = ct[j]
            k = ck[j]
            q = tris[t, _next(k)]
            r = tris[t, _prev(k)]
            cx = cc[t, 0] - px
            cy = cc[t, 1] - py
            mqx = 0.5 * (pts[q, 0] - px)
            mqy = 0.5 * (pts[q, 1] - py)
            mrx = 0.5 * (pts[r, 0] - px)
            mry = 0.5 * (pts[r, 1] - py)
            a1 = 0.5 * (mqx * cy - mqy * cx)
            a2 = 0.5 * (cx * mry - cy * mrx)
            ar += a1 + a2
            m0 += (a1 * (mqx + cx) + a2 * (cx + mrx)) / 3.0
            m1 += (a1 * (mqy + cy) + a2 * (cy + mry)) / 3.0
            d = np.sqrt(cx * cx + cy * cy)
            if d > fd:
                fd = d
                ft = t
            # both sides of p in this triangle need a triangle across for a closed star
            if open_cell < 0 and (nbr[t, _next(k)] < 0 or nbr[t, _prev(k)] < 0
                                  or frame0 <= q < frame1 or frame0 <= r < frame1):
                open_cell = p
            src[j] = p
            dst[j] = q
            other = nbr[t, _prev(k)]  # the triangle right of p -> q
            if other < 0:
                length[j] = np.inf
            else:
                dx = cc[t, 0] - cc[other, 0]
                dy = cc[t, 1] - cc[other, 1]
                length[j] = np.sqrt(dx * dx + dy * dy)
        area[p] = ar
        mom[p, 0] = m0
        mom[p, 1] = m1
        far[p] = fd
        far_t[p] = ft
    far_pt = np.full((n, 2), np.nan)  # the furthest vertex itself (NaN for a lost cell)
    for p in range(n):
        t = far_t[p]
        if t >= 0:
            far_pt[p, 0] = cc[t, 0]
            far_pt[p, 1] = cc[t, 1]
        else:
            far[p] = 0.0
    return area, mom, far, far_pt, src, dst, length, open_cell, lost


@njit(cache=True, error_model="numpy")
def centroids(positions, moments, areas):
    """positions + moments / areas: each polygon's centroid from its first moment about the
    particle (NaN or inf for a cell of zero area, as numpy's division gives)."""
    out = np.empty_like(positions)
    for i in range(positions.shape[0]):
        out[i, 0] = positions[i, 0] + moments[i, 0] / areas[i]
        out[i, 1] = positions[i, 1] + moments[i, 1] / areas[i]
    return out


@njit(cache=True)
def alpha_boundary(tris, nbr, radius, alpha, k_points, first_fixed):
    """Boundary of the alpha complex: the sides of kept triangles (circumradius <= alpha, all
    corners cells or their images, i.e. below row ``first_fixed`` where anchors and frame
    begin) whose neighbour across is not kept, oriented with the kept triangle on their left,
    and which points belong to no kept triangle."""
    m = tris.shape[0]
    kept = np.empty(m, dtype=np.bool_)
    for t in range(m):
        kept[t] = radius[t] <= alpha
        if (tris[t, 0] >= first_fixed or tris[t, 1] >= first_fixed
                or tris[t, 2] >= first_fixed):
            kept[t] = False
    covered = np.zeros(k_points, dtype=np.bool_)
    nb = 0
    for t in range(m):
        if not kept[t]:
            continue
        for k in range(3):
            covered[tris[t, k]] = True
            o = nbr[t, _prev(k)]
            if o < 0 or not kept[o]:
                nb += 1
    edges = np.empty((nb, 2), dtype=np.int64)
    j = 0
    for t in range(m):
        if not kept[t]:
            continue
        for k in range(3):
            o = nbr[t, _prev(k)]
            if o < 0 or not kept[o]:
                edges[j, 0] = tris[t, k]
                edges[j, 1] = tris[t, _next(k)]
                j += 1
    return edges, covered


@njit(cache=True, inline="always")
def _orient(pts, a, b, px, py):
    """Twice the signed area of (a, b, p): > 0 when p is left of a -> b."""
    return ((pts[b, 0] - pts[a, 0]) * (py - pts[a, 1])
            - (pts[b, 1] - pts[a, 1]) * (px - pts[a, 0]))


@njit(cache=True, inline="always")
def _incircle(pts, a, b, c, px, py):
    """> 0 when p is strictly inside the circumcircle of the counter-clockwise (a, b, c);
    evaluated relative to p to keep the lifted terms small."""
    adx = pts[a, 0] - px
    ady = pts[a, 1] - py
    bdx = pts[b, 0] - px
    bdy = pts[b, 1] - py
    cdx = pts[c, 0] - px
    cdy = pts[c, 1] - py
    return ((adx * adx + ady * ady) * (bdx * cdy - bdy * cdx)
            + (bdx * bdx + bdy * bdy) * (cdx * ady - cdy * adx)
            + (cdx * cdx + cdy * cdy) * (adx * bdy - ady * bdx))


@njit(cache=True)
def with_ghosts(points, source, ghosts, height, margin, tris, nbr):
    """The cells' mesh points followed by the ghosts and their images across the seam within
    ``margin`` (``periodic_images``), with each point's cell (-1 for
    ghosts) and ghost (-1 for the rest); and the triangles copied into arrays with room for
    the insertion of every ghost. Returns (points, owner, ghost_index, tris, nbr, changed)."""
    k = points.shape[0]
    gext, gsrc = periodic_images(ghosts, height, margin)
    total = k + gext.shape[0]
    ext = np.empty((total, 2))
    owner = np.full(total, -1, dtype=np.int64)
    ghost_index = np.full(total, -1, dtype=np.int64)
    for i in range(k):
        ext[i, 0] = points[i, 0]
        ext[i, 1] = points[i, 1]
        owner[i] = source[i]
    for r in range(gext.shape[0]):
        ext[k + r, 0] = gext[r, 0]
        ext[k + r, 1] = gext[r, 1]
        ghost_index[k + r] = gsrc[r]
    m = tris.shape[0]
    out_t = np.empty((m + 2 * (total - k), 3), dtype=np.int64)
    out_n = np.empty_like(out_t)
    for t in range(m):  # (loops: a slice assignment costs seconds of compilation)
        for c in range(3):
            out_t[t, c] = tris[t, c]
            out_n[t, c] = nbr[t, c]
    changed = np.zeros(out_t.shape[0], dtype=np.bool_)
    return ext, owner, ghost_index, out_t, out_n, changed


@njit(cache=True)
def insert_points(pts, tris, nbr, m, first, changed):
    """Bowyer-Watson insertion of points ``first:`` into the Delaunay triangulation held in
    the first ``m`` rows of ``tris``/``nbr`` (arrays with room for two more triangles per
    point). The triangulation must cover every point to insert (a far frame encloses it).

    Each point is located by a visibility walk from the last triangle made, the triangles
    whose circumcircle contains it are removed (a star-shaped cavity), and the cavity is
    refilled by the fan from the point. Returns the new triangle count, or -1 when round-off
    made a step inconsistent (the caller then triangulates from scratch). ``changed`` (bool,
    one per row of ``tris``) is set for every triangle rewritten or made."""
    k_pts = pts.shape[0]
    stamp = np.full(tris.shape[0], -1, dtype=np.int64)
    vslot = np.full(k_pts, -1, dtype=np.int64)
    vstamp = np.full(k_pts, -1, dtype=np.int64)
    stack = np.empty(tris.shape[0], dtype=np.int64)
    cav = np.empty(tris.shape[0], dtype=np.int64)
    ba = np.empty(tris.shape[0] + 2, dtype=np.int64)
    bb = np.empty(tris.shape[0] + 2, dtype=np.int64)
    bo = np.empty(tris.shape[0] + 2, dtype=np.int64)
    slots = np.empty(tris.shape[0] + 2, dtype=np.int64)
    t = m - 1
    for ip in range(first, k_pts):
        px = pts[ip, 0]
        py = pts[ip, 1]
        # -- locate: step across any side that has the point on its outer side
        steps = 0
        rot = 0
        while True:
            moved = False
            for j in range(3):
                e = (j + rot) % 3
                a = tris[t, _next(e)]
                b = tris[t, _prev(e)]
                if _orient(pts, a, b, px, py) < 0.0:
                    o = nbr[t, e]
                    if o < 0:
                        return -1
                    t = o
                    moved = True
                    break
            if not moved:
                break
            rot = (rot + 1) % 3  # vary the first side tried: a walk cannot cycle
            steps += 1
            if steps > 4 * m + 16:
                return -1
        # -- cavity: triangles whose circumcircle strictly contains the point
        nc = 0
        ns = 1
        stack[0] = t
        stamp[t] = ip
        nb = 0
        while ns > 0:
            ns -= 1
            c = stack[ns]
            cav[nc] = c
            changed[c] = True
            nc += 1
            for e in range(3):
                o = nbr[c, e]
                if o >= 0 and stamp[o] == ip:
                    continue
                if o >= 0 and _incircle(pts, tris[o, 0], tris[o, 1], tris[o, 2], px, py) > 0.0:
                    stamp[o] = ip
                    stack[ns] = o
                    ns += 1
                else:
                    ba[nb] = tris[c, _next(e)]
                    bb[nb] = tris[c, _prev(e)]
                    bo[nb] = o
                    nb += 1
        if nb != nc + 2:  # the cavity is not a disk
            return -1
        # -- refill: triangle (a, b, ip) on each boundary side a -> b
        for i in range(nb):
            slots[i] = cav[i] if i < nc else m + (i - nc)
            if _orient(pts, ba[i], bb[i], px, py) <= 0.0:
                return -1
            if vstamp[ba[i]] == ip:  # a boundary vertex met twice: not a simple polygon
                return -1
            vstamp[ba[i]] = ip
            vslot[ba[i]] = i
        m += 2
        for i in range(nb):
            s = slots[i]
            changed[s] = True
            a = ba[i]
            b = bb[i]
            o = bo[i]
            tris[s, 0] = a
            tris[s, 1] = b
            tris[s, 2] = ip
            nbr[s, 2] = o
            if vstamp[b] != ip:
                return -1
            nbr[s, 0] = slots[vslot[b]]  # across (b, ip): the fan triangle starting at b
            if o >= 0:  # the outer triangle now faces s across b -> a
                for k in range(3):
                    if tris[o, _next(k)] == b and tris[o, _prev(k)] == a:
                        nbr[o, k] = s
                        break
        for i in range(nb):
            s = slots[i]
            nbr[slots[vslot[bb[i]]], 1] = s  # across (ip, a) of the next fan triangle
        t = slots[0]
    return m


@njit(cache=True)
def collinear(pts):
    """All points on one line (or one point), to relative round-off."""
    k = pts.shape[0]
    if k < 3:
        return True
    # the point furthest from the first, then the largest distance from that line
    far = 0
    best = -1.0
    for i in range(k):
        dx = pts[i, 0] - pts[0, 0]
        dy = pts[i, 1] - pts[0, 1]
        d = dx * dx + dy * dy
        if d > best:
            best = d
            far = i
    if best == 0.0:
        return True
    ux = pts[far, 0] - pts[0, 0]
    uy = pts[far, 1] - pts[0, 1]
    worst = 0.0
    for i in range(k):
        c = abs(ux * (pts[i, 1] - pts[0, 1]) - uy * (pts[i, 0] - pts[0, 0]))
        if c > worst:
            worst = c
    return worst <= 1e-12 * best


@njit(cache=True)
def _replace_neighbour(tris, nbr, o, old, new):
    """In triangle o, the side that faced ``old`` now faces ``new``."""
    for k in range(3):
        if nbr[o, k] == old:
            nbr[o, k] = new
            return


@njit(cache=True, inline="always")
def _illegal(pts, tris, nbr, t, e):
    """The side of triangle t opposite corner e is not Delaunay: the far corner of the
    triangle across lies strictly inside t's circumcircle (the test ``_flip`` makes; done
    here first, without touching the arrays, it makes the sweep several times faster)."""
    o = nbr[t, e]
    a = tris[t, _next(e)]
    b = tris[t, _prev(e)]
    d = tris[o, 0] + tris[o, 1] + tris[o, 2] - a - b
    return _incircle(pts, tris[t, e], a, b, pts[d, 0], pts[d, 1]) > 0.0


@njit(cache=True)
def _flip(pts, tris, nbr, t, e, need_illegal):
    """Flip the side of triangle t opposite its corner e, if the two new triangles are
    counter-clockwise (and, with ``need_illegal``, only if the side is not Delaunay).
    Returns the triangle across (now the second new triangle), or -1 if nothing changed."""
    o = nbr[t, e]
    if o < 0:
        return -1
    c = tris[t, e]
    a = tris[t, _next(e)]
    b = tris[t, _prev(e)]
    d = tris[o, 0] + tris[o, 1] + tris[o, 2] - a - b  # the corner of o off the side a-b
    if need_illegal and _incircle(pts, c, a, b, pts[d, 0], pts[d, 1]) <= 0.0:
        return -1
    f = 0
    while f < 3 and nbr[o, f] != t:
        f += 1
    if f == 3 or tris[o, f] != d:
        return -1
    # side a-b becomes c-d: t = (c, a, d), o = (c, d, b), both counter-clockwise
    if (_orient(pts, c, a, pts[d, 0], pts[d, 1]) <= 0.0
            or _orient(pts, c, d, pts[b, 0], pts[b, 1]) <= 0.0):
        return -1
    t_bc = nbr[t, _next(e)]  # opposite a in t: side b -> c
    t_ca = nbr[t, _prev(e)]  # opposite b in t: side c -> a
    t_ad = nbr[o, _next(f)]  # in o = (d, b, a): opposite b is side a -> d
    t_db = nbr[o, _prev(f)]  # opposite a is side d -> b
    # In a folded mesh a vertex can have only two or three triangles around it; then one
    # triangle lies across two of these sides and "the side that faced t" is ambiguous, so
    # the flip would corrupt the adjacency. It is refused (the repair then gives up and the
    # mesh is rebuilt); in an unfolded mesh the orientation tests above already refuse it.
    if t_bc == o or t_ca == o or t_ad == t or t_db == t:
        return -1
    if (t_bc >= 0 and (t_bc == t_ca or t_bc == t_ad or t_bc == t_db)) or (
            t_ca >= 0 and (t_ca == t_ad or t_ca == t_db)) or (t_ad >= 0 and t_ad == t_db):
        return -1
    tris[t, 0] = c
    tris[t, 1] = a
    tris[t, 2] = d
    nbr[t, 0] = t_ad
    nbr[t, 1] = o
    nbr[t, 2] = t_ca
    tris[o, 0] = c
    tris[o, 1] = d
    tris[o, 2] = b
    nbr[o, 0] = t_db
    nbr[o, 1] = t_bc
    nbr[o, 2] = t
    if t_ad >= 0:
        _replace_neighbour(tris, nbr, t_ad, o, t)
    if t_bc >= 0:
        _replace_neighbour(tris, nbr, t_bc, t, o)
    return o


@njit(cache=True, inline="always")
def _area2(pts, tris, t):
    return _orient(pts, tris[t, 0], tris[t, 1], pts[tris[t, 2], 0], pts[tris[t, 2], 1])


@njit(cache=True)
def repair(pts, tris, nbr, m, max_flips):
    """Make a triangulation whose points moved Delaunay again by edge flips.

    First any triangle the motion turned clockwise (typically a flat one along the hull
    whose middle point crossed the line of the other two) is unfolded by flipping one of its
    sides, the one that leaves both new triangles counter-clockwise. Then Lawson's flips:
    each side whose opposite point lies inside the circumcircle is flipped and the two new
    triangles are checked again, until no side is illegal. Returns the number of flips, or
    -1 (a fold no flip undoes, or more than ``max_flips``: cocircular round-off); the caller
    then triangulates from scratch."""
    flips = 0
    unfolded = False
    for _ in range(8):
        folded = 0
        for t in range(m):
            if _area2(pts, tris, t) > 0.0:
                continue
            folded += 1
            for e in range(3):
                if _flip(pts, tris, nbr, t, e, False) >= 0:
                    flips += 1
                    break
        if folded == 0:
            unfolded = True
            break
    if not unfolded:
        return -1
    # one sweep checks each side once (from the triangle with the smaller index); triangles
    # a flip changed go on a stack and have all their sides checked again
    stack = np.empty(m, dtype=np.int64)
    queued = np.zeros(m, dtype=np.bool_)
    top = 0
    for t in range(m):
        for e in range(3):
            if nbr[t, e] <= t or not _illegal(pts, tris, nbr, t, e):
                continue
            o = _flip(pts, tris, nbr, t, e, True)
            if o < 0:
                continue
            flips += 1
            for s in (t, o):
                if not queued[s]:
                    queued[s] = True
                    stack[top] = s
                    top += 1
            break
    while top > 0:
        top -= 1
        t = stack[top]
        queued[t] = False
        for e in range(3):
            if nbr[t, e] < 0 or not _illegal(pts, tris, nbr, t, e):
                continue
            o = _flip(pts, tris, nbr, t, e, True)
            if o < 0:
                continue
            flips += 1
            if flips > max_flips:
                return -1
            for s in (t, o):
                if not queued[s]:
                    queued[s] = True
                    stack[top] = s
                    top += 1
            break  # t changed: its sides are checked again when it comes round
    return flips


# -- copies across the seam ---------------------------------------------------------------------
@njit(cache=True)
def seam_copies(points, height, margin):
    """(point, winding) of every copy the strip needs, in this order: each point (winding 0),
    then the image of each point with y < margin (winding +1, at y + height), then of each
    with y >= height - margin (winding -1, at y - height), points ascending."""
    n = points.shape[0]
    lo = 0
    hi = 0
    for i in range(n):
        lo += points[i, 1] < margin
        hi += points[i, 1] >= height - margin
    src = np.empty(n + lo + hi, dtype=np.int64)
    wind = np.zeros(n + lo + hi, dtype=np.int64)
    for i in range(n):
        src[i] = i
    r = n
    for w in (1, -1):
        for i in range(n):
            if (points[i, 1] < margin) if w == 1 else (points[i, 1] >= height - margin):
                src[r] = i
                wind[r] = w
                r += 1
    return src, wind


@njit(cache=True)
def periodic_images(points, height, margin):
    """The points followed by their images across the seam (``seam_copies``): (points
    (K, 2), the point each row copies)."""
    src, wind = seam_copies(points, height, margin)
    ext = np.empty((src.shape[0], 2))
    for r in range(src.shape[0]):
        i = src[r]
        if wind[r] == 0:
            ext[r, 0] = points[i, 0]
            ext[r, 1] = points[i, 1]
        elif wind[r] == 1:  # numpy's points + (0.0, height)
            ext[r, 0] = points[i, 0] + 0.0
            ext[r, 1] = points[i, 1] + height
        else:  # numpy's points - (0.0, height)
            ext[r, 0] = points[i, 0] - 0.0
            ext[r, 1] = points[i, 1] - height
    return ext, src


# -- the kept mesh (tracking.py) ----------------------------------------------------------------
@njit(cache=True)
def follow_copies(positions, last_y, src, wind, h, margin, inner_lo, inner_hi):
    """Move the tracked copies to the new positions and list the copies the strip lacks.

    A cell whose y jumped by more than half the strip height wrapped, and each of its copies
    absorbs the jump in its winding (a copy of winding w sits at y + w h). The copies the
    strip needs are ``seam_copies``; the missing ones are listed in that order. Returns (windings,
    moved copies (K, 2), missing cells, their windings, stale copies (kept but no longer
    needed), the largest |winding|, a copy left the box [inner_lo, inner_hi])."""
    n = positions.shape[0]
    n_old = last_y.shape[0]
    k = src.shape[0]
    delta = np.zeros(n_old, dtype=np.int64)
    for c in range(n_old):
        jump = positions[c, 1] - last_y[c]
        if abs(jump) > 0.5 * h:
            delta[c] = -1 if jump > 0.0 else 1
    new_wind = np.empty(k, dtype=np.int64)
    moved = np.empty((k, 2))
    outside = False
    widest = 0
    present = np.zeros((n, 3), dtype=np.bool_)  # which of windings -1, 0, 1 each cell has
    for c in range(k):
        s = src[c]
        w = wind[c] + (delta[s] if s < n_old else 0)
        new_wind[c] = w
        x = positions[s, 0]
        y = positions[s, 1] + w * h
        moved[c, 0] = x
        moved[c, 1] = y
        if x < inner_lo[0] or y < inner_lo[1] or x > inner_hi[0] or y > inner_hi[1]:
            outside = True
        widest = max(widest, abs(w))
        if abs(w) <= 1:
            present[s, w + 1] = True
    need_src, need_wind = seam_copies(positions, h, margin)
    missing = 0
    for r in range(need_src.shape[0]):
        missing += not present[need_src[r], need_wind[r] + 1]
    add_src = np.empty(missing, dtype=np.int64)
    add_wind = np.empty(missing, dtype=np.int64)
    j = 0
    for r in range(need_src.shape[0]):
        if not present[need_src[r], need_wind[r] + 1]:
            add_src[j] = need_src[r]
            add_wind[j] = need_wind[r]
            j += 1
    needed = need_src.shape[0]
    stale = k - (needed - missing)
    return new_wind, moved, add_src, add_wind, stale, widest, outside


@njit(cache=True)
def output_order(src, wind, n, pts, tris):
    """The tracked mesh in output order: the copy of each cell inside the strip first, in
    row order, then the other images in tracked order, then the fixed points (rows from
    ``len(src)``). Returns (label: output row of each tracked point, the points, their
    cells (-1 for fixed points) and the triangles, all in output rows)."""
    k = src.shape[0]
    total = pts.shape[0]
    order = np.empty(total, dtype=np.int64)
    j = n
    for c in range(k):
        if wind[c] == 0:
            order[src[c]] = c
        else:
            order[j] = c
            j += 1
    for c in range(k, total):
        order[c] = c
    label = np.empty(total, dtype=np.int64)
    out_pts = np.empty((total, 2))
    source = np.full(total, -1, dtype=np.int64)
    for r in range(total):
        c = order[r]
        label[c] = r
        out_pts[r, 0] = pts[c, 0]
        out_pts[r, 1] = pts[c, 1]
        if c < k:
            source[r] = src[c]
    out_tris = np.empty_like(tris)
    for t in range(tris.shape[0]):
        for i in range(3):
            out_tris[t, i] = label[tris[t, i]]
    return label, out_pts, source, out_tris


@njit(cache=True)
def sort_triangles(tris, nbr, rank):
    """The triangles reordered by the smallest ``rank`` of their corners (a counting sort,
    stable), with the adjacency renumbered to match.

    The per-cell pass visits cells in row order and, for each, the triangles around it; with
    the triangles in this order those are close together in memory. On a large sheet that
    halves the pass's time (it is bound by cache misses); no number changes, since every
    product is summed in an order set by coordinates alone."""
    m = tris.shape[0]
    k = rank.shape[0]
    key = np.empty(m, dtype=np.int64)
    count = np.zeros(k + 1, dtype=np.int64)
    for t in range(m):
        r = min(rank[tris[t, 0]], rank[tris[t, 1]], rank[tris[t, 2]])
        key[t] = r
        count[r + 1] += 1
    for r in range(k):
        count[r + 1] += count[r]
    slot = np.empty(m, dtype=np.int64)
    for t in range(m):
        slot[t] = count[key[t]]
        count[key[t]] += 1
    out_t = np.empty_like(tris)
    out_n = np.empty_like(nbr)
    for t in range(m):
        s = slot[t]
        for c in range(3):
            out_t[s, c] = tris[t, c]
            o = nbr[t, c]
            out_n[s, c] = slot[o] if o >= 0 else -1
    return out_t, out_n


@njit(cache=True)
def contacts(src, dst, length, owner, pts, n, shortest):
    """The edges between cells (not ghosts) whose dual Voronoi edge is longer than
    ``shortest``: rows i, neighbour cells j, separations r_i - r_j, edge lengths."""
    e = 0
    for k in range(src.shape[0]):
        if owner[dst[k]] >= 0 and length[k] > shortest:
            e += 1
    i = np.empty(e, dtype=np.int64)
    j = np.empty(e, dtype=np.int64)
    sep = np.empty((e, 2))
    ln = np.empty(e)
    c = 0
    for k in range(src.shape[0]):
        w = dst[k]
        if owner[w] >= 0 and length[k] > shortest:
            p = src[k]
            i[c] = p
            j[c] = owner[w]
            sep[c, 0] = pts[p, 0] - pts[w, 0]
            sep[c, 1] = pts[p, 1] - pts[w, 1]
            ln[c] = length[k]
            c += 1
    return i, j, sep, ln


@njit(cache=True)
def front_bias(src, dst, length, ghost_index, front, pts, centroids, n, shortest):
    """g_i: the unit vector of the summed vectors from each cell's centroid to the front
    ghosts it shares a Voronoi edge with (zero for cells that touch none)."""
    g = np.zeros((n, 2))
    for k in range(src.shape[0]):
        gi = ghost_index[dst[k]]
        if gi >= 0 and length[k] > shortest and front[gi]:
            p = src[k]
            g[p, 0] += pts[dst[k], 0] - centroids[p, 0]
            g[p, 1] += pts[dst[k], 1] - centroids[p, 1]
    for p in range(n):
        norm = np.hypot(g[p, 0], g[p, 1])
        if norm > 0.0:
            g[p, 0] = g[p, 0] / norm
            g[p, 1] = g[p, 1] / norm
    return g


# -- ghost placement -------------------------------------------------------------------------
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
    (from a tiny negative y) to 0."""
    for i in range(positions.shape[0]):
        y = _mod(positions[i, 1], height)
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
def keep_ghosts(edge, centre, cos_t, sin_t, lonely, ring, r, height, seg, tol, rounds):
    """The ghost candidates (edge ghosts, then corner ghosts centre + r (cos, sin), then the
    ring around each lone point) inside the strip [0, height), less those within ``tol`` of
    the boundary, pushed out of the diametral circles of the boundary edges."""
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
    inside_strip = 0
    for i in range(total):
        if cand[i, 1] >= 0.0 and cand[i, 1] < height:
            cand[inside_strip, 0] = cand[i, 0]
            cand[inside_strip, 1] = cand[i, 1]
            inside_strip += 1
    g = cand[:inside_strip]
    e = seg.shape[0]
    mid = np.empty((e, 2))
    half = np.empty(e)
    for k in range(e):
        mid[k, 0] = 0.5 * (seg[k, 0, 0] + seg[k, 1, 0])
        mid[k, 1] = 0.5 * (seg[k, 0, 1] + seg[k, 1, 1])
        half[k] = 0.5 * np.hypot(seg[k, 1, 0] - seg[k, 0, 0], seg[k, 1, 1] - seg[k, 0, 1])
    close = too_close(g, seg, mid, half, lonely, tol)
    kept = 0
    for i in range(g.shape[0]):
        if not close[i]:
            g[kept, 0] = g[i, 0]
            g[kept, 1] = g[i, 1]
            kept += 1
    g, inside = clear_edges(g[:kept], seg, mid, half, rounds)
    out = np.empty((g.shape[0] - np.count_nonzero(inside), 2))
    j = 0
    for i in range(g.shape[0]):
        if not inside[i]:
            out[j, 0] = g[i, 0]
            out[j, 1] = g[i, 1]
            j += 1
    return out


# -- reductions over the neighbour edges --------------------------------------------------------
@njit(cache=True)
def smallest_around(values, i, j):
    """For each cell, the smallest of its own value and those of its neighbours j over the
    edges i -> j (a NaN anywhere in that set wins, as with ``np.minimum``)."""
    out = values.copy()
    k = 0
    e = i.shape[0]
    while k < e:  # the edges come grouped by i: one running minimum per run
        c = i[k]
        low = out[c]
        while k < e and i[k] == c:
            v = values[j[k]]
            if v < low or v != v:
                low = v
            k += 1
        out[c] = low
    return out


@njit(cache=True)
def sum_differences(i, j, values, n):
    """(n, 2): for each cell i, the sum over its edges i -> j of values[j] - values[i], added
    edge by edge in order (the same rounding as ``sum_per_cell`` of the differences)."""
    out = np.zeros((n, 2))
    for k in range(i.shape[0]):
        a = i[k]
        b = j[k]
        out[a, 0] += values[b, 0] - values[a, 0]
        out[a, 1] += values[b, 1] - values[a, 1]
    return out
