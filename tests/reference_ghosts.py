"""The ghost candidates written with numpy, as they were before the compiled kernels: the
reference that ``ghost_kernels.edge_ghosts`` and ``ghost_kernels.corner_arcs`` must equal to
the last bit."""

from __future__ import annotations

import numpy as np


def _edge_ghosts(seg: np.ndarray, r: float, h: float) -> np.ndarray:
    """Points at distance r outside each edge, ceil(L/h) of them at t = (k + 1/2)/m."""
    if len(seg) == 0:
        return np.empty((0, 2))
    d = seg[:, 1] - seg[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    m = np.maximum(1, np.ceil(length / h).astype(np.int64))
    edge = np.repeat(np.arange(len(seg)), m)
    first = np.repeat(np.cumsum(m) - m, m)
    t = (np.arange(int(m.sum())) - first + 0.5) / m[edge]
    normal = np.column_stack([d[:, 1], -d[:, 0]]) / length[:, None]  # right of p -> q: outside
    return seg[edge, 0] + t[:, None] * d[edge] + r * normal[edge]


def _corner_ghosts(seg: np.ndarray, vertex: np.ndarray, r: float, step: float) -> np.ndarray:
    """Points on the offset arc around each convex corner, at angles k*step.

    At a boundary vertex each outgoing edge pairs with the first incident boundary edge met
    clockwise from it; the exterior wedge between them carries an arc where it exceeds a
    half turn. ``vertex`` (E, 2) names the points each edge joins."""
    if len(seg) == 0:
        return np.empty((0, 2))
    e = len(seg)
    start, end = vertex[:, 0], vertex[:, 1]
    d = seg[:, 1] - seg[:, 0]
    th_out = np.arctan2(d[:, 1], d[:, 0])  # direction of each edge leaving its start
    th_back = np.arctan2(-d[:, 1], -d[:, 0])  # direction from an edge's end back to its start
    # incident directions at each vertex: outgoing (edge leaves) and incoming (pointing back)
    v = np.concatenate([start, end])
    ang = np.concatenate([th_out, th_back])
    is_out = np.concatenate([np.ones(e, bool), np.zeros(e, bool)])
    order = np.lexsort((ang, v))
    v, ang, is_out = v[order], ang[order], is_out[order]
    pos = np.arange(len(v))
    group_start = np.searchsorted(v, v, side="left")
    group_size = np.bincount(v)[v]
    prev = group_start + (pos - group_start - 1) % group_size  # next clockwise = previous ccw
    sel = is_out & ~is_out[prev]
    th_o, th_i = ang[sel], ang[prev[sel]]
    psi = np.mod(th_o - th_i, 2 * np.pi)  # clockwise wedge from outgoing to incoming
    arc = psi - np.pi
    ok = arc > 1e-12
    if not ok.any():
        return np.empty((0, 2))
    lo = th_i[ok] + 0.5 * np.pi  # the arc runs counter-clockwise from lo over `arc`
    arc = arc[ok]
    # grid angles strictly inside (lo, lo + arc), with a margin so that an arc ending exactly on
    # a grid angle leaves it out on both sides of a mirror, whatever the round-off
    eps = 1e-9
    first = np.floor((lo + eps) / step) + 1
    count = np.maximum(0, np.ceil((lo + arc - eps) / step) - first).astype(np.int64)
    centre = np.concatenate([seg[:, 0], seg[:, 1]])[order][sel][ok]
    idx = np.repeat(np.arange(len(lo)), count)
    k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    theta = (first[idx] + k) * step
    return centre[idx] + r * np.column_stack([np.cos(theta), np.sin(theta)])
