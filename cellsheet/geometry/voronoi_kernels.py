"""Compiled loops over the Delaunay triangulation of cells and ghosts: the Voronoi products.

Every Voronoi product of a cell is a sum over the Delaunay triangles around it, and every
Delaunay edge p -> q of a counter-clockwise triangle has exactly one other triangle across it
(the neighbour opposite the third corner). One pass over the triangles therefore gives areas,
centroids, furthest vertices and the directed neighbour edges with their dual lengths, with no
sorting or set operations. The loops are compiled with numba (cached on disk, so only the
first run of a new installation pays the compilation). Conventions: ``delaunay_kernels``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .delaunay_kernels import _next, _prev


@njit(cache=True)
def with_points(points, source, gext, gsrc, tris, nbr):
    """The cells' mesh points followed by the ghosts and their images ``gext`` (``gsrc``: the
    ghost each copies), with each point's cell (-1 for ghosts) and ghost (-1 for the rest);
    and the triangles copied into arrays with room for the insertion of every ghost. Returns
    (points, owner, ghost_index, tris, nbr, changed)."""
    ext, owner, ghost_index, out_t, out_n, changed = _room_for(points, gext, tris)
    _copy_points(0, ext.shape[0], points, source, gext, gsrc, ext, owner, ghost_index)
    _copy_triangles(tris, nbr, out_t, out_n)
    return ext, owner, ghost_index, out_t, out_n, changed


@njit(cache=True, parallel=True)
def with_points_parallel(points, source, gext, gsrc, tris, nbr, chunk):
    """``with_points``, the copies in chunks of ``chunk`` rows, in parallel."""
    ext, owner, ghost_index, out_t, out_n, changed = _room_for(points, gext, tris)
    total, m = ext.shape[0], tris.shape[0]
    for c in prange((total + chunk - 1) // chunk):
        _copy_points(c * chunk, min(total, (c + 1) * chunk), points, source, gext, gsrc, ext,
                     owner, ghost_index)
    for c in prange((m + chunk - 1) // chunk):
        t0, t1 = c * chunk, min(m, (c + 1) * chunk)
        _copy_triangles(tris[t0:t1], nbr[t0:t1], out_t[t0:t1], out_n[t0:t1])
    return ext, owner, ghost_index, out_t, out_n, changed


@njit(cache=True)
def _room_for(points, gext, tris):
    """``with_points``' arrays: the points, their cells and ghosts, and the triangles with room
    for two more per ghost (``changed`` all false)."""
    total = points.shape[0] + gext.shape[0]
    out_t = np.empty((tris.shape[0] + 2 * gext.shape[0], 3), dtype=np.int64)
    return (np.empty((total, 2)), np.empty(total, dtype=np.int64),
            np.empty(total, dtype=np.int64), out_t, np.empty_like(out_t),
            np.zeros(out_t.shape[0], dtype=np.bool_))


@njit(cache=True)
def _copy_points(r0, r1, points, source, gext, gsrc, ext, owner, ghost_index):
    """``with_points``' rows r0:r1: a cell's mesh point (its cell, no ghost), then a ghost
    (no cell, its ghost)."""
    k = points.shape[0]
    for r in range(r0, r1):
        if r < k:
            ext[r, 0] = points[r, 0]
            ext[r, 1] = points[r, 1]
            owner[r] = source[r]
            ghost_index[r] = -1
        else:
            ext[r, 0] = gext[r - k, 0]
            ext[r, 1] = gext[r - k, 1]
            owner[r] = -1
            ghost_index[r] = gsrc[r - k]


@njit(cache=True)
def _copy_triangles(tris, nbr, out_t, out_n):
    """``with_points``' copy of the triangles given and their adjacency (loops: a slice
    assignment costs seconds of compilation)."""
    for t in range(tris.shape[0]):
        for c in range(3):
            out_t[t, c] = tris[t, c]
            out_n[t, c] = nbr[t, c]


@njit(cache=True)
def corner_lists(tris, n):
    """Each cell's corners (triangle, position), grouped by cell in triangle order: (the
    offsets (n + 1,), the triangles, the positions, the first cell in no triangle or -1)."""
    m = tris.shape[0]
    if m >= 2**31:  # ct holds triangle numbers as int32 (a mesh this big fills no memory)
        raise ValueError("more than 2^31 triangles")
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
    ct = np.empty(e, dtype=np.int32)  # triangle numbers: below 2³¹ (checked above)
    ck = np.empty(e, dtype=np.int8)  # a corner's position, 0 to 2: an eighth of the bytes
    fill = count[:n].copy()
    for t in range(m):
        for k in range(3):
            p = tris[t, k]
            if p < n:
                ct[fill[p]] = t
                ck[fill[p]] = k
                fill[p] += 1
    return count, ct, ck, lost


@njit(cache=True, parallel=True)
def corner_lists_parallel(tris, n, parts):
    """``corner_lists`` with the triangles cut into ``parts`` ranges, each counted and then
    written by one thread: each range counts its corners of every cell in its own array; a
    cell's corners then start with those of range 0, then range 1, and so on, which is
    triangle order, so the lists are the same however the triangles are cut. Each thread
    reads only its own triangles (cutting the cells instead, every thread read all of
    them); ``parts`` arrays of ``n`` counts are the memory this takes
    (``parallel.corner_parts``: at most 4)."""
    m = tris.shape[0]
    if m >= 2**31:  # ct holds triangle numbers as int32 (a mesh this big fills no memory)
        raise ValueError("more than 2^31 triangles")
    per = np.zeros((parts, n), dtype=np.int64)  # corners of each cell in each range
    for r in prange(parts):
        _count_corners(tris, r * m // parts, (r + 1) * m // parts, n, per[r])
    count = np.zeros(n + 1, dtype=np.int64)
    first = np.full(parts, -1, dtype=np.int64)
    for q in prange(parts):  # cells cut into ranges: totals, first cell without a corner
        first[q] = _cell_totals(per, q * n // parts, (q + 1) * n // parts, count)
    lost = -1
    for q in range(parts):
        if first[q] >= 0:
            lost = first[q]
            break
    for q in range(1, parts):  # each range's end, then its other rows, offset by the sum
        lo, hi = q * n // parts, (q + 1) * n // parts
        if hi > lo:
            count[hi] += count[lo]
    for q in prange(parts):  # the rows before each cell, then each range's first free row
        _cell_starts(per, q * n // parts, (q + 1) * n // parts, q > 0, count)
    e = count[n]
    ct = np.empty(e, dtype=np.int32)  # triangle numbers: below 2³¹ (checked above)
    ck = np.empty(e, dtype=np.int8)  # a corner's position, 0 to 2: an eighth of the bytes
    for r in prange(parts):
        _fill_corners(tris, r * m // parts, (r + 1) * m // parts, n, per[r], ct, ck)
    return count, ct, ck, lost


@njit(cache=True)
def _count_corners(tris, t0, t1, n, per):
    """per[p] += 1 for every corner p < n of triangles t0:t1."""
    for t in range(t0, t1):
        for k in range(3):
            p = tris[t, k]
            if p < n:
                per[p] += 1


@njit(cache=True)
def _cell_totals(per, lo, hi, count):
    """count[p + 1] = the corners of cell p in all ranges, for p in lo:hi, then their running
    sum over lo:hi; returns the first of these cells in no triangle (-1 if none)."""
    lost = -1
    for p in range(lo, hi):
        c = 0
        for r in range(per.shape[0]):
            c += per[r, p]
        count[p + 1] = c
        if c == 0 and lost < 0:
            lost = p
    for p in range(lo + 1, hi):
        count[p + 1] += count[p]
    return lost


@njit(cache=True)
def _cell_starts(per, lo, hi, offset, count):
    """For cells lo:hi: their first row (``count``, offset by the rows before ``lo`` when
    ``offset``), then in ``per`` each range's first free row of the cell."""
    base = count[lo] if offset else 0
    for p in range(lo, hi):
        if offset and p > lo:
            count[p] += base
        row = count[p]
        for r in range(per.shape[0]):
            c = per[r, p]
            per[r, p] = row
            row += c


@njit(cache=True)
def _fill_corners(tris, t0, t1, n, fill, ct, ck):
    """The corners p < n of triangles t0:t1, each at its cell's next free row in ``fill``."""
    for t in range(t0, t1):
        for k in range(3):
            p = tris[t, k]
            if p < n:
                row = fill[p]
                ct[row] = t
                ck[row] = k
                fill[p] = row + 1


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
    count, ct, ck, lost = corner_lists(tris, n)
    e = count[n]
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


# -- parallel twins (cellsheet.parallel: used on large sheets, the same numbers) -------------
@njit(cache=True)
def _star_sums(p0, p1, pts, tris, nbr, cc, count, ct, ck, frame0, frame1, area, mom, far,
               far_t, src, dst, length):
    """``voronoi_cells``'s loop over cells p0:p1, written into the arrays; returns the first
    cell of the range with an open star (-1 if none). The same operations in the same order
    as the serial kernel's loop."""
    open_cell = -1
    widest = 0
    for p in range(p0, p1):
        widest = max(widest, count[p + 1] - count[p])
    qx = np.empty(widest)
    qy = np.empty(widest)
    for p in range(p0, p1):
        lo = count[p]
        hi = count[p + 1]
        for i in range(lo, hi):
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
            if open_cell < 0 and (nbr[t, _next(k)] < 0 or nbr[t, _prev(k)] < 0
                                  or frame0 <= q < frame1 or frame0 <= r < frame1):
                open_cell = p
            src[j] = p
            dst[j] = q
            other = nbr[t, _prev(k)]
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
    return open_cell


@njit(cache=True, parallel=True)
def voronoi_cells_parallel(pts, tris, nbr, cc, n, frame0, frame1, chunk, parts):
    """``voronoi_cells`` with the loop over cells split into chunks of ``chunk`` cells run
    in parallel: each cell's star is sorted and summed by one thread, exactly as the serial
    kernel does it, so every output is the same to the last bit (and the open cell reported
    is the first one, as there). The corner lists are built by ``corner_lists_parallel`` in
    ``parts`` triangle ranges (``parallel.corner_parts``; built in parallel by walking each
    cell's star they took four times longer, the walks reading the triangles out of
    order)."""
    count, ct, ck, lost = corner_lists_parallel(tris, n, parts)
    e = count[n]
    area = np.empty(n)
    mom = np.empty((n, 2))
    far = np.empty(n)
    far_t = np.empty(n, dtype=np.int64)
    src = np.empty(e, dtype=np.int64)
    dst = np.empty(e, dtype=np.int64)
    length = np.empty(e)
    chunks = (n + chunk - 1) // chunk
    first_open = np.empty(chunks, dtype=np.int64)
    for c in prange(chunks):
        first_open[c] = _star_sums(c * chunk, min(n, (c + 1) * chunk), pts, tris, nbr, cc,
                                   count, ct, ck, frame0, frame1, area, mom, far, far_t,
                                   src, dst, length)
    open_cell = -1
    for c in range(chunks):  # the first open cell, as the serial loop finds it
        if first_open[c] >= 0:
            open_cell = first_open[c]
            break
    far_pt = np.empty((n, 2))
    for p in prange(n):
        t = far_t[p]
        if t >= 0:
            far_pt[p, 0] = cc[t, 0]
            far_pt[p, 1] = cc[t, 1]
        else:
            far_pt[p, 0] = np.nan
            far_pt[p, 1] = np.nan
            far[p] = 0.0
    return area, mom, far, far_pt, src, dst, length, open_cell, lost


@njit(cache=True, parallel=True, error_model="numpy")
def centroids_parallel(positions, moments, areas):
    """``centroids``, one cell per iteration, in parallel."""
    out = np.empty_like(positions)
    for i in prange(positions.shape[0]):
        out[i, 0] = positions[i, 0] + moments[i, 0] / areas[i]
        out[i, 1] = positions[i, 1] + moments[i, 1] / areas[i]
    return out


@njit(cache=True)
def _contacts_count(src, dst, length, owner, shortest):
    e = 0
    for k in range(dst.shape[0]):
        if owner[dst[k]] >= 0 and length[k] > shortest:
            e += 1
    return e


@njit(cache=True, parallel=True)
def contacts_parallel(src, dst, length, owner, pts, n, shortest, chunk):
    """``contacts`` in parallel: each chunk of edges counts its contacts, a serial prefix sum
    gives each chunk its first output row, and each chunk writes its rows in edge order (the
    same rows as the serial kernel)."""
    total = src.shape[0]
    chunks = (total + chunk - 1) // chunk
    start = np.zeros(chunks + 1, dtype=np.int64)
    for c in prange(chunks):
        a, b = c * chunk, min(total, (c + 1) * chunk)
        start[c + 1] = _contacts_count(src[a:b], dst[a:b], length[a:b], owner, shortest)
    for c in range(chunks):
        start[c + 1] += start[c]
    e = start[chunks]
    i = np.empty(e, dtype=np.int64)
    j = np.empty(e, dtype=np.int64)
    sep = np.empty((e, 2))
    ln = np.empty(e)
    for c in prange(chunks):
        a, b, r0, r1 = c * chunk, min(total, (c + 1) * chunk), start[c], start[c + 1]
        _contacts_fill(src[a:b], dst[a:b], length[a:b], owner, pts, shortest, i[r0:r1],
                       j[r0:r1], sep[r0:r1], ln[r0:r1])
    return i, j, sep, ln


@njit(cache=True)
def run_starts(i, chunk):
    """Chunk boundaries of an edge list grouped by cell (``i`` non-decreasing): about
    ``chunk`` edges each, every boundary moved forward to the start of a cell's run, so a
    cell's edges all fall in one chunk. Empty when ``i`` is not non-decreasing (then the
    parallel edge sums cannot keep the serial order, and the caller runs the serial one)."""
    e = i.shape[0]
    if _descends(i, 1, e):
        return np.empty(0, dtype=np.int64)
    chunks = (e + chunk - 1) // chunk
    start = np.empty(chunks + 1, dtype=np.int64)
    for c in range(chunks):
        start[c] = _run_start(i, c * chunk)
    return _swallowed(start, e)


@njit(cache=True)
def _descends(i, k0, k1):
    """Whether i[k] < i[k - 1] for some k0 <= k < k1 (k0 >= 1): the edges are not grouped."""
    for k in range(k0, k1):
        if i[k] < i[k - 1]:
            return True
    return False


@njit(cache=True)
def _run_start(i, s):
    """The first edge at or after ``s`` that starts a cell's run."""
    e = i.shape[0]
    while 0 < s < e and i[s] == i[s - 1]:
        s += 1
    return s


@njit(cache=True)
def _swallowed(start, e):
    """``start`` closed by ``e``, each start moved back to the next one where a run longer
    than a chunk swallowed it."""
    chunks = start.shape[0] - 1
    start[chunks] = e
    for c in range(chunks - 1, -1, -1):
        if start[c] > start[c + 1]:
            start[c] = start[c + 1]
    return start


@njit(cache=True, parallel=True)
def run_starts_parallel(i, chunk):
    """``run_starts``, the grouping check and each chunk's start found in parallel (each
    chunk alone; a start depends only on ``i``), then the same backward pass."""
    e = i.shape[0]
    chunks = (e + chunk - 1) // chunk
    unsorted = np.zeros(max(chunks, 1), dtype=np.bool_)
    for c in prange(chunks):
        unsorted[c] = _descends(i, max(c * chunk, 1), min((c + 1) * chunk, e))
    if unsorted.any():
        return np.empty(0, dtype=np.int64)
    return grouped_starts(i, chunk)


@njit(cache=True, parallel=True)
def grouped_starts(i, chunk):
    """``run_starts_parallel`` of an edge list grouped by cell by construction (the per-cell
    pass's ``src``, the contacts' ``i`` drawn from it, on the parallel path): the same chunk
    starts without the grouping check, whose read of every edge cost 1 ms of the two at
    6·10⁶ edges (the grouping itself is tested: ``test_edges_come_grouped_by_cell``)."""
    e = i.shape[0]
    chunks = (e + chunk - 1) // chunk
    start = np.empty(chunks + 1, dtype=np.int64)
    for c in prange(chunks):
        start[c] = _run_start(i, c * chunk)
    return _swallowed(start, e)


@njit(cache=True, parallel=True)
def sum_differences_parallel(i, j, values, n, start):
    """``sum_differences`` over edge chunks ``start`` (``run_starts``): each cell's edges are
    added by one thread, in edge order, from zero: the serial kernel's numbers."""
    out = np.zeros((n, 2))
    for c in prange(start.shape[0] - 1):
        a, b = start[c], start[c + 1]
        difference_sums(i[a:b], j[a:b], values, out)
    return out


@njit(cache=True, parallel=True)
def smallest_around_parallel(values, i, j, start):
    """``smallest_around`` over edge chunks ``start`` (``run_starts``)."""
    out = values.copy()
    for c in prange(start.shape[0] - 1):
        a, b = start[c], start[c + 1]
        _smallest_runs(values, i[a:b], j[a:b], out)
    return out


@njit(cache=True, parallel=True)
def front_bias_parallel(src, dst, length, ghost_index, front, pts, centroids, n, shortest,
                        start):
    """``front_bias`` over edge chunks ``start`` (``run_starts`` of ``src``)."""
    g = np.zeros((n, 2))
    for c in prange(start.shape[0] - 1):
        a, b = start[c], start[c + 1]
        _front_sums(src[a:b], dst[a:b], length[a:b], ghost_index, front, pts, centroids,
                    shortest, g)
    for p in prange(n):
        _unit_row(g, p)
    return g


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
def contacts(src, dst, length, owner, pts, n, shortest):
    """The edges between cells (not ghosts) whose dual Voronoi edge is longer than
    ``shortest``: rows i, neighbour cells j, separations r_i - r_j, edge lengths."""
    e = _contacts_count(src, dst, length, owner, shortest)
    i = np.empty(e, dtype=np.int64)
    j = np.empty(e, dtype=np.int64)
    sep = np.empty((e, 2))
    ln = np.empty(e)
    _contacts_fill(src, dst, length, owner, pts, shortest, i, j, sep, ln)
    return i, j, sep, ln


# -- the edge loops of the kernels below, over the edges they are given --------------------------
# The serial kernel runs one over every edge, its parallel twin one per chunk from a prange,
# on that chunk's slices: the same operations in the same order, and a loop compiled on its
# own (inside a prange body numba compiled these loops three to four times slower, and over
# a range of the whole arrays from an offset 10-25 % slower).
@njit(cache=True)
def _contacts_fill(src, dst, length, owner, pts, shortest, i, j, sep, ln):
    """``contacts``' rows of the edges given, in order, from the first of ``i`` on."""
    row = 0
    for k in range(dst.shape[0]):
        w = dst[k]
        if owner[w] >= 0 and length[k] > shortest:
            p = src[k]
            i[row] = p
            j[row] = owner[w]
            sep[row, 0] = pts[p, 0] - pts[w, 0]
            sep[row, 1] = pts[p, 1] - pts[w, 1]
            ln[row] = length[k]
            row += 1


@njit(cache=True)
def _front_sums(src, dst, length, ghost_index, front, pts, centroids, shortest, g):
    """``front_bias``'s sums of the edges given into ``g``."""
    for k in range(src.shape[0]):
        gi = ghost_index[dst[k]]
        if gi >= 0 and length[k] > shortest and front[gi]:
            p = src[k]
            g[p, 0] += pts[dst[k], 0] - centroids[p, 0]
            g[p, 1] += pts[dst[k], 1] - centroids[p, 1]


@njit(cache=True)
def _smallest_runs(values, i, j, out):
    """``smallest_around``'s running minima of the edges given (whole runs of a cell) into
    ``out``."""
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


@njit(cache=True)
def difference_sums(i, j, values, out):
    """``sum_differences``' sums of the edges given into ``out``."""
    for k in range(i.shape[0]):
        a = i[k]
        b = j[k]
        out[a, 0] += values[b, 0] - values[a, 0]
        out[a, 1] += values[b, 1] - values[a, 1]


@njit(cache=True)
def front_bias(src, dst, length, ghost_index, front, pts, centroids, n, shortest):
    """g_i: the unit vector of the summed vectors from each cell's centroid to the front
    ghosts it shares a Voronoi edge with (zero for cells that touch none)."""
    g = np.zeros((n, 2))
    _front_sums(src, dst, length, ghost_index, front, pts, centroids, shortest, g)
    for p in range(n):
        _unit_row(g, p)
    return g


@njit(cache=True, inline="always")
def _unit_row(g, p):
    """Row p of ``g`` scaled to unit length (a zero row stays zero): ``front_bias``' last
    step, in both twins."""
    norm = np.hypot(g[p, 0], g[p, 1])
    if norm > 0.0:
        g[p, 0] = g[p, 0] / norm
        g[p, 1] = g[p, 1] / norm


# -- reductions over the neighbour edges --------------------------------------------------------
@njit(cache=True)
def smallest_around(values, i, j):
    """For each cell, the smallest of its own value and those of its neighbours j over the
    edges i -> j (a NaN anywhere in that set wins, as with ``np.minimum``)."""
    out = values.copy()
    _smallest_runs(values, i, j, out)
    return out


@njit(cache=True)
def sum_differences(i, j, values, n):
    """(n, 2): for each cell i, the sum over its edges i -> j of values[j] - values[i], added
    edge by edge in order (the same rounding as ``sum_per_cell`` of the differences)."""
    out = np.zeros((n, 2))
    difference_sums(i, j, values, out)
    return out
