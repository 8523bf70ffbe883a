"""Compiled loops that build and keep a Delaunay triangulation with its triangle adjacency:
circumcentres, Bowyer-Watson insertion, the flip repair of a mesh whose points moved, and the
triangle order the per-cell pass reads fastest.

Conventions (of every kernel module): triangles (M, 3) counter-clockwise; ``nbr[t, k]`` is the
triangle opposite corner k of triangle t (-1 on the hull), as Triangle and Qhull both report
it. The loops are compiled with numba, cached on disk, so only the first run of a new
installation pays the compilation.

The corner helpers ``_next`` and ``_prev`` are inlined into the loops of ``voronoi_kernels``
and ``ghost_kernels`` too. numba's disk cache notices edits to a function's own file
only: after changing one of these, delete the ``__pycache__`` beside these files, or their
callers keep the old compiled code.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _next(k):
    """(k + 1) % 3 for a corner k in 0, 1, 2, without the division (it costs a fifth of the
    per-cell pass)."""
    return k + 1 if k < 2 else 0


@njit(cache=True, inline="always")
def _prev(k):
    """(k + 2) % 3 for a corner k in 0, 1, 2."""
    return k - 1 if k > 0 else 2


@njit(cache=True)
def refresh_circumcentres(pts, tris, cc_old, rad_old, changed):
    """Circumcentres (M, 2) and circumradii (M,), kept from ``cc_old``/``rad_old`` where a
    triangle kept its slot and its corners (``changed[t]`` False, t below the old count) and
    computed for the rest (``_circumcentre``)."""
    m = tris.shape[0]
    cc = np.empty((m, 2))
    rad = np.empty(m)
    _circumcentres_into(pts, tris, cc_old, rad_old, changed, cc, rad)
    return cc, rad


CC_BLOCK = 256  # triangles whose corners are read into plain arrays at a time


@njit(cache=True, inline="always", error_model="numpy")
def _circumcentre(x0, y0, x1, y1, x2, y2):
    """(centre x, centre y, radius) of the triangle of corners 0, 1, 2, computed relative to
    the corner opposite the longest edge: its two edge vectors are the short ones, so the
    cross product keeps its digits even for slivers whose other corners nearly coincide. Ties
    go to the corner that sorts first (by x, then y), so the result does not depend on how a
    triangle is stored; a flat triangle has its centre at infinity. Written without branches
    (each choice a select), so a loop over a block of triangles vectorises."""
    dx = x2 - x1  # the edge opposite corner k joins corners k+1 and k+2
    dy = y2 - y1
    ln0 = dx * dx + dy * dy
    dx = x0 - x2
    dy = y0 - y2
    ln1 = dx * dx + dy * dy
    dx = x1 - x0
    dy = y1 - y0
    ln2 = dx * dx + dy * dy
    # the longest edge, its first corner in (x, y) order on ties, as a loop over k would
    # choose it (a nan length is never longer)
    longest = ln0 if ln0 > -1.0 else -1.0
    first = x1 < x0 or (x1 == x0 and y1 < y0)
    one = ln1 > longest or (ln1 == longest and first)
    longest = ln1 if one else longest
    bx = x1 if one else x0
    by = y1 if one else y0
    first = x2 < bx or (x2 == bx and y2 < by)
    best = 2 if (ln2 > longest or (ln2 == longest and first)) else (1 if one else 0)
    ax = x0 if best == 0 else (x1 if best == 1 else x2)  # a: the corner opposite it
    ay = y0 if best == 0 else (y1 if best == 1 else y2)
    bx = x1 if best == 0 else (x2 if best == 1 else x0)  # then b, c counter-clockwise
    by = y1 if best == 0 else (y2 if best == 1 else y0)
    cx = x2 if best == 0 else (x0 if best == 1 else x1)
    cy = y2 if best == 0 else (y0 if best == 1 else y1)
    abx = bx - ax
    aby = by - ay
    acx = cx - ax
    acy = cy - ay
    d = 2.0 * (abx * acy - aby * acx)
    ab2 = abx * abx + aby * aby
    ac2 = acx * acx + acy * acy
    flat = d == 0.0
    div = 1.0 if flat else d
    ux = np.inf if flat else (acy * ab2 - aby * ac2) / div
    uy = np.inf if flat else (abx * ac2 - acx * ab2) / div
    return ax + ux, ay + uy, np.sqrt(ux * ux + uy * uy)


@njit(cache=True, error_model="numpy")
def _circumcentres_into(pts, tris, cc_old, rad_old, changed, cc, rad):
    """``refresh_circumcentres``' loop over the triangles given, written into ``cc``/``rad``
    (its parallel twin hands each chunk its slices). With no old circumcentres (a mesh's
    own, every triangle computed) the corners are read a block at a time into plain arrays
    and computed in a loop that vectorises: 53 -> 24 ms for 2·10⁶ triangles on one thread."""
    m_old = cc_old.shape[0]
    if m_old == 0:
        _circumcentres_blocks(pts, tris, cc, rad)
        return
    for t in range(tris.shape[0]):
        if t < m_old and not changed[t]:
            cc[t, 0] = cc_old[t, 0]
            cc[t, 1] = cc_old[t, 1]
            rad[t] = rad_old[t]
            continue
        p, q, r = tris[t, 0], tris[t, 1], tris[t, 2]
        cc[t, 0], cc[t, 1], rad[t] = _circumcentre(pts[p, 0], pts[p, 1], pts[q, 0], pts[q, 1],
                                                   pts[r, 0], pts[r, 1])


@njit(cache=True, error_model="numpy")
def _circumcentres_blocks(pts, tris, cc, rad):
    """``_circumcentre`` of every triangle given, ``CC_BLOCK`` at a time: the corners
    gathered, the block computed (over the gathered arrays LLVM vectorises the loop; over the
    (M, 3) rows and the points it did not), the results written out."""
    m = tris.shape[0]
    k = min(m, CC_BLOCK)
    x0, y0, x1, y1 = np.empty(k), np.empty(k), np.empty(k), np.empty(k)
    x2, y2, ox, oy, orad = np.empty(k), np.empty(k), np.empty(k), np.empty(k), np.empty(k)
    for t0 in range(0, m, CC_BLOCK):
        nb = min(CC_BLOCK, m - t0)
        for j in range(nb):
            p, q, r = tris[t0 + j, 0], tris[t0 + j, 1], tris[t0 + j, 2]
            x0[j] = pts[p, 0]
            y0[j] = pts[p, 1]
            x1[j] = pts[q, 0]
            y1[j] = pts[q, 1]
            x2[j] = pts[r, 0]
            y2[j] = pts[r, 1]
        for j in range(nb):
            ox[j], oy[j], orad[j] = _circumcentre(x0[j], y0[j], x1[j], y1[j], x2[j], y2[j])
        for j in range(nb):
            cc[t0 + j, 0] = ox[j]
            cc[t0 + j, 1] = oy[j]
            rad[t0 + j] = orad[j]


@njit(cache=True, parallel=True)
def refresh_circumcentres_parallel(pts, tris, cc_old, rad_old, changed, chunk):
    """``refresh_circumcentres`` over chunks of ``chunk`` triangles in parallel (each
    triangle by one thread: the serial kernel's numbers)."""
    m = tris.shape[0]
    cc = np.empty((m, 2))
    rad = np.empty(m)
    chunks = (m + chunk - 1) // chunk
    m_old = cc_old.shape[0]
    for c in prange(chunks):
        t0, t1 = c * chunk, min(m, (c + 1) * chunk)
        kept = min(max(m_old - t0, 0), t1 - t0)  # of these rows, those below the old count
        _circumcentres_into(pts, tris[t0:t1], cc_old[t0:t0 + kept], rad_old[t0:t0 + kept],
                            changed[t0:t0 + kept], cc[t0:t1], rad[t0:t1])
    return cc, rad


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


@njit(cache=True, inline="always")
def _all_fixed(tris, nbr, t, e, fixed):
    """The four corners of triangle t and the triangle across its side e are all points
    ``fixed:`` (t's far corner across that side included)."""
    o = nbr[t, e]
    return (tris[t, 0] >= fixed and tris[t, 1] >= fixed and tris[t, 2] >= fixed
            and tris[o, 0] >= fixed and tris[o, 1] >= fixed and tris[o, 2] >= fixed)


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
def repair(pts, tris, nbr, m, max_flips, fixed):
    """Make a triangulation whose points moved Delaunay again by edge flips.

    First any triangle the motion turned clockwise (typically a flat one along the hull
    whose middle point crossed the line of the other two) is unfolded by flipping one of its
    sides, the one that leaves both new triangles counter-clockwise. Then Lawson's flips:
    each side whose opposite point lies inside the circumcircle is flipped and the two new
    triangles are checked again, until no side is illegal. Returns the number of flips, or
    -1 (a fold no flip undoes, or more than ``max_flips``: cocircular round-off); the caller
    then triangulates from scratch.

    Points ``fixed:`` never move (the anchors and the frame of ``MeshTracker``). A side whose
    four corners are all such points is never flipped: its quadrilateral did not change, so
    it is as Delaunay as when it was made, and an illegal test there is round-off. (Two
    anchors symmetric about the middle of the ring and the two frame corners beyond them
    form an isosceles trapezoid, exactly cocircular: the test called both of its diagonals
    illegal, the repair flipped them to and fro up to ``max_flips`` and then gave up, at
    some sizes on every step. Such quadrilaterals lie outside the ring of anchors, so no
    cell's or ghost's triangles depend on their diagonal.)"""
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
            if nbr[t, e] <= t or not _illegal(pts, tris, nbr, t, e) or \
                    _all_fixed(tris, nbr, t, e, fixed):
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
            if nbr[t, e] < 0 or not _illegal(pts, tris, nbr, t, e) or \
                    _all_fixed(tris, nbr, t, e, fixed):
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


@njit(cache=True, parallel=True)
def _repair_suspects(pts, tris, nbr, m, chunk):
    """The read-only part of ``repair``'s two sweeps, in parallel: whether any triangle is
    folded, and for each triangle whether a side towards a triangle of larger index is
    illegal (what the serial sweep would test first)."""
    chunks = (m + chunk - 1) // chunk
    folded = np.zeros(chunks, dtype=np.bool_)
    suspect = np.zeros(m, dtype=np.bool_)
    for c in prange(chunks):
        for t in range(c * chunk, min(m, (c + 1) * chunk)):
            if _area2(pts, tris, t) <= 0.0:
                folded[c] = True
            for e in range(3):
                if nbr[t, e] > t and _illegal(pts, tris, nbr, t, e):
                    suspect[t] = True
                    break
    return folded.any(), suspect


@njit(cache=True)
def _repair_from(pts, tris, nbr, m, max_flips, suspect, fixed):
    """``repair`` of an unfolded mesh whose sweep visits only the triangles ``suspect``
    (found by ``_repair_suspects``) and those a flip touched: every other triangle and its
    neighbours are as the suspects' scan saw them, so the serial sweep would flip nothing
    there. The flips, in the same order, and the same stack: the same mesh (sides whose
    corners are all ``fixed:`` are skipped, as in ``repair``)."""
    flips = 0
    dirty = np.zeros(m, dtype=np.bool_)
    stack = np.empty(m, dtype=np.int64)
    queued = np.zeros(m, dtype=np.bool_)
    top = 0
    for t in range(m):
        if not suspect[t] and not dirty[t]:
            continue
        for e in range(3):
            if nbr[t, e] <= t or not _illegal(pts, tris, nbr, t, e) or \
                    _all_fixed(tris, nbr, t, e, fixed):
                continue
            o = _flip(pts, tris, nbr, t, e, True)
            if o < 0:
                continue
            flips += 1
            dirty[o] = True
            for k in range(3):  # the quad's neighbours now face other corners
                if nbr[t, k] >= 0:
                    dirty[nbr[t, k]] = True
                if nbr[o, k] >= 0:
                    dirty[nbr[o, k]] = True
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
            if nbr[t, e] < 0 or not _illegal(pts, tris, nbr, t, e) or \
                    _all_fixed(tris, nbr, t, e, fixed):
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
            break
    return flips


def repair_parallel(pts, tris, nbr, m, max_flips, chunk, fixed):
    """``repair`` with its sweeps' tests run in parallel (``_repair_suspects``) and the flips
    made serially in the serial order: the same flips, the same mesh, the same count. A mesh
    with a folded triangle goes to the serial ``repair`` as it is."""
    folded, suspect = _repair_suspects(pts, tris, nbr, m, chunk)
    if folded:
        return repair(pts, tris, nbr, m, max_flips, fixed)
    return _repair_from(pts, tris, nbr, m, max_flips, suspect, fixed)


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
