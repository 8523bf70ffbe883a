"""Compiled loops for the copies of cells across the periodic seam: which copies the strip
needs, the images themselves, and the kept mesh's bookkeeping of them from step to step
(``tracking.py``: windings through wraps, the copies still missing, the output order).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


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


@njit(cache=True)
def follow_copies(positions, last_y, src, wind, h, margin, inner_lo, inner_hi):
    """Move the tracked copies to the new positions and list the copies the strip lacks.

    A cell whose y jumped by more than half the strip height wrapped, and each of its copies
    absorbs the jump in its winding (a copy of winding w sits at y + w h). The copies the
    strip needs are ``seam_copies``; the missing ones are listed in that order. Returns (windings,
    moved copies (K, 2), missing cells, their windings, stale copies (kept but no longer
    needed), the largest |winding|, a copy left the box [inner_lo, inner_hi])."""
    n = positions.shape[0]
    k = src.shape[0]
    new_wind = np.empty(k, dtype=np.int64)
    moved = np.empty((k, 2))
    present = np.zeros((n, 3), dtype=np.bool_)  # which of windings -1, 0, 1 each cell has
    widest, outside = _move_copies(0, k, positions, last_y, src, wind, h, inner_lo,
                                   inner_hi, new_wind, moved, present)
    return _missing_copies(positions, h, margin, present, k, new_wind, moved, widest,
                           outside)


@njit(cache=True)
def _move_copies(c0, c1, positions, last_y, src, wind, h, inner_lo, inner_hi, new_wind, moved,
                 present):
    """``follow_copies``' copies c0:c1 moved: their windings (a cell whose y jumped by more
    than half the strip height wrapped) and positions, marked in ``present``; returns (the
    largest |winding|, whether a copy left the box)."""
    n_old = last_y.shape[0]
    outside = False
    widest = 0
    for c in range(c0, c1):
        s = src[c]
        delta = 0
        if s < n_old:
            jump = positions[s, 1] - last_y[s]
            if abs(jump) > 0.5 * h:
                delta = -1 if jump > 0.0 else 1
        w = wind[c] + delta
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
    return widest, outside


@njit(cache=True, parallel=True)
def follow_copies_parallel(positions, last_y, src, wind, h, margin, inner_lo, inner_hi, chunk):
    """``follow_copies``, the copies moved in chunks of ``chunk`` in parallel (each alone; the
    largest winding and the box check combined over the chunks), the missing ones listed
    in chunks too (``_missing_copies_parallel``)."""
    n = positions.shape[0]
    k = src.shape[0]
    new_wind = np.empty(k, dtype=np.int64)
    moved = np.empty((k, 2))
    present = np.zeros((n, 3), dtype=np.bool_)
    chunks = (k + chunk - 1) // chunk
    widest = np.zeros(max(chunks, 1), dtype=np.int64)
    outside = np.zeros(max(chunks, 1), dtype=np.bool_)
    for c in prange(chunks):
        widest[c], outside[c] = _move_copies(c * chunk, min(k, (c + 1) * chunk), positions,
                                             last_y, src, wind, h, inner_lo, inner_hi,
                                             new_wind, moved, present)
    return _missing_copies_parallel(positions, h, margin, present, k, new_wind, moved,
                                    widest.max(), outside.any(), chunk)


@njit(cache=True, parallel=True)
def _missing_copies_parallel(positions, h, margin, present, k, new_wind, moved, widest,
                             outside, chunk):
    """``_missing_copies`` over chunks of ``chunk`` cells in parallel: each chunk counts the
    copies it needs and lacks of each winding (0, +1, -1), serial prefix sums give each chunk
    its first row in each winding's part, and each chunk writes its rows in cell order (the
    serial kernel's list)."""
    n = positions.shape[0]
    chunks = (n + chunk - 1) // chunk
    count = np.zeros((chunks + 1, 5), dtype=np.int64)  # lacking w=0, needed/lacking +1, -1
    for c in prange(chunks):
        _seam_count(c * chunk, min(n, (c + 1) * chunk), positions, h, margin, present,
                    count[c + 1])
    for c in range(chunks):
        for q in range(5):
            count[c + 1, q] += count[c, q]
    total = count[chunks]
    missing = total[0] + total[2] + total[4]
    add_src = np.empty(missing, dtype=np.int64)
    add_wind = np.empty(missing, dtype=np.int64)
    for c in prange(chunks):
        _seam_fill(c * chunk, min(n, (c + 1) * chunk), positions, h, margin, present,
                   count[c, 0], total[0] + count[c, 2], total[0] + total[2] + count[c, 4],
                   add_src, add_wind)
    stale = k - (n + total[1] + total[3] - missing)
    return new_wind, moved, add_src, add_wind, stale, widest, outside


@njit(cache=True)
def _seam_count(c0, c1, positions, h, margin, present, out):
    """Of cells c0:c1: copies of winding 0 lacking, images of winding +1 needed and lacking,
    of winding -1 needed and lacking (``seam_copies``' rules)."""
    for i in range(c0, c1):
        out[0] += not present[i, 1]
        y = positions[i, 1]
        if y < margin:
            out[1] += 1
            out[2] += not present[i, 2]
        if y >= h - margin:
            out[3] += 1
            out[4] += not present[i, 0]


@njit(cache=True)
def _seam_fill(c0, c1, positions, h, margin, present, j0, j1, j2, add_src, add_wind):
    """The lacking copies of cells c0:c1, each winding's from its row (j0, j1, j2) on."""
    for i in range(c0, c1):
        if not present[i, 1]:
            add_src[j0] = i
            add_wind[j0] = 0
            j0 += 1
        y = positions[i, 1]
        if y < margin and not present[i, 2]:
            add_src[j1] = i
            add_wind[j1] = 1
            j1 += 1
        if y >= h - margin and not present[i, 0]:
            add_src[j2] = i
            add_wind[j2] = -1
            j2 += 1


@njit(cache=True)
def _missing_copies(positions, h, margin, present, k, new_wind, moved, widest, outside):
    """``follow_copies``' result: the copies the strip needs (``seam_copies``' rules and
    order: windings 0, then +1, then -1, cells ascending) that are not ``present``, and the
    count of stale ones. The loops of ``_missing_copies_parallel``, over all cells as one
    chunk."""
    n = positions.shape[0]
    count = np.zeros(5, dtype=np.int64)
    _seam_count(0, n, positions, h, margin, present, count)
    missing = count[0] + count[2] + count[4]
    add_src = np.empty(missing, dtype=np.int64)
    add_wind = np.empty(missing, dtype=np.int64)
    _seam_fill(0, n, positions, h, margin, present, 0, count[0], count[0] + count[2],
               add_src, add_wind)
    stale = k - (n + count[1] + count[3] - missing)
    return new_wind, moved, add_src, add_wind, stale, widest, outside


@njit(cache=True)
def _output_rows(src, wind, n, total):
    """``output_order``'s tracked point of each output row. Raises ``ValueError`` unless each
    of the n cells has exactly one copy of winding 0 (every row then gets one point: with
    the heap reused, a row left unwritten would hold an old array's values, not zeros)."""
    order = np.full(total, -1, dtype=np.int64)
    j = n
    for c in range(src.shape[0]):
        if wind[c] == 0:
            if src[c] < 0 or src[c] >= n or order[src[c]] >= 0:
                raise ValueError("the kept mesh has not one copy of winding 0 per cell")
            order[src[c]] = c
        else:
            if j >= src.shape[0]:
                raise ValueError("the kept mesh has not one copy of winding 0 per cell")
            order[j] = c
            j += 1
    for c in range(src.shape[0], total):
        order[c] = c
    for r in range(n):
        if order[r] < 0:
            raise ValueError("the kept mesh has not one copy of winding 0 per cell")
    return order


@njit(cache=True, parallel=True)
def output_order_parallel(src, wind, n, pts, tris, nbr, chunk):
    """``output_order``: its rows found serially (a running count of the images: 0.8 ms at
    10⁶ cells; in parallel chunks, whose loops numba compiles slower inside a prange, 2 ms on
    2 threads), the points and triangles relabelled in chunks of ``chunk`` rows, in
    parallel."""
    total = pts.shape[0]
    order = _output_rows(src, wind, n, total)
    label = np.empty(total, dtype=np.int64)
    out_pts = np.empty((total, 2))
    source = np.empty(total, dtype=np.int64)
    for c in prange((total + chunk - 1) // chunk):
        _relabel_points(c * chunk, min(total, (c + 1) * chunk), order, src, pts, label,
                        out_pts, source)
    out_tris = np.empty_like(tris)
    out_nbr = np.empty_like(nbr)
    m = tris.shape[0]
    for c in prange((m + chunk - 1) // chunk):
        t0, t1 = c * chunk, min(m, (c + 1) * chunk)
        _relabel_triangles(label, tris[t0:t1], nbr[t0:t1], out_tris[t0:t1], out_nbr[t0:t1])
    return label, out_pts, source, out_tris, out_nbr


@njit(cache=True)
def output_order(src, wind, n, pts, tris, nbr):
    """The tracked mesh in output order: the copy of each cell inside the strip first, in
    row order, then the other images in tracked order, then the fixed points (rows from
    ``len(src)``). Returns (label: output row of each tracked point, the points, their
    cells (-1 for fixed points) and the triangles, all in output rows, and a copy of the
    adjacency ``nbr``, made in the same pass: the mesh handed out must not change when the
    tracker repairs its own next step, in place)."""
    total = pts.shape[0]
    order = _output_rows(src, wind, n, total)
    label = np.empty(total, dtype=np.int64)
    out_pts = np.empty((total, 2))
    source = np.empty(total, dtype=np.int64)
    _relabel_points(0, total, order, src, pts, label, out_pts, source)
    out_tris = np.empty_like(tris)
    out_nbr = np.empty_like(nbr)
    _relabel_triangles(label, tris, nbr, out_tris, out_nbr)
    return label, out_pts, source, out_tris, out_nbr


@njit(cache=True)
def _relabel_points(r0, r1, order, src, pts, label, out_pts, source):
    """``output_order``'s rows r0:r1: each point's output row, position and cell."""
    k = src.shape[0]
    for r in range(r0, r1):
        c = order[r]
        label[c] = r
        out_pts[r, 0] = pts[c, 0]
        out_pts[r, 1] = pts[c, 1]
        source[r] = src[c] if c < k else -1


@njit(cache=True)
def _relabel_triangles(label, tris, nbr, out_tris, out_nbr):
    """``output_order``'s triangles given, in output rows, and their adjacency copied."""
    for t in range(tris.shape[0]):
        for i in range(3):
            out_tris[t, i] = label[tris[t, i]]
            out_nbr[t, i] = nbr[t, i]


@njit(cache=True)
def _box_image_rows(points, x_min, width, height, margin, ext, src, r):
    """The images of ``box_images`` after its first ``r`` rows: written into ``ext``/``src``
    when they are given room (``ext`` of at least the rows), else only counted; returns
    the row after the last."""
    lo_x = x_min - margin
    lo_y = -margin
    hi_x = x_min + width + margin
    hi_y = height + margin
    write = ext.shape[0] > 0
    for sx in range(-1, 2):
        for sy in range(-1, 2):
            if sx == 0 and sy == 0:
                continue
            dx = sx * width
            dy = sy * height
            for i in range(points.shape[0]):
                x = points[i, 0] + dx
                y = points[i, 1] + dy
                if x >= lo_x and x < hi_x and y >= lo_y and y < hi_y:
                    if write:
                        ext[r, 0] = x
                        ext[r, 1] = y
                        src[r] = i
                    r += 1
    return r


@njit(cache=True)
def box_images(points, x_min, width, height, margin):
    """The points followed by their images in the eight neighbouring boxes of the box
    [x_min, x_min + width) x [0, height) that lie within ``margin`` of it, box by box in the
    order (sx, sy) = (-1, -1), (-1, 0), ..., (1, 1) and by point within each: (points (K, 2),
    the point each row copies). The same numbers as shifting the array by (sx·width,
    sy·height) with numpy and keeping the rows inside the band."""
    n = points.shape[0]
    count = _box_image_rows(points, x_min, width, height, margin, np.empty((0, 2)),
                            np.empty(0, dtype=np.int64), n)
    ext = np.empty((count, 2))
    src = np.empty(count, dtype=np.int64)
    for i in range(n):
        ext[i, 0] = points[i, 0]
        ext[i, 1] = points[i, 1]
        src[i] = i
    _box_image_rows(points, x_min, width, height, margin, ext, src, n)
    return ext, src


@njit(cache=True)
def same_prefix(ids, kept):
    """Whether ``ids`` starts with ``kept`` (``np.array_equal(ids[:len(kept)], kept)`` for
    ``len(ids) >= len(kept)``, without its temporaries: the kept mesh's check, every step,
    that no cell was removed or reordered)."""
    if ids.shape[0] < kept.shape[0]:
        return False
    for k in range(kept.shape[0]):
        if ids[k] != kept[k]:
            return False
    return True
