"""The circumcentres in blocks that vectorise (``delaunay_kernels._circumcentre``): the
numbers of the loop they replaced, which chose the corner opposite the longest edge by
branching, transcribed here in plain Python (the same IEEE operations in the same order)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cellsheet.geometry import delaunay_kernels
from cellsheet.geometry.delaunay_kernels import CC_BLOCK, refresh_circumcentres

from conftest import PROPERTY, same_bits


def _before(p, q):
    return p[0] < q[0] or (p[0] == q[0] and p[1] < q[1])


def reference(pts, tri):
    """The loop as it was: the longest edge by a loop over the corners, ties to the corner
    that sorts first, a flat triangle's centre at infinity (in Python floats: inf - inf is
    nan without a warning, as in the compiled loop)."""
    pts = [(float(x), float(y)) for x, y in pts]
    best, longest = 0, -1.0
    for k in range(3):
        b, c = pts[tri[(k + 1) % 3]], pts[tri[(k + 2) % 3]]
        dx, dy = c[0] - b[0], c[1] - b[1]
        ln = dx * dx + dy * dy
        if ln > longest or (ln == longest and _before(pts[tri[k]], pts[tri[best]])):
            longest, best = ln, k
    a, b, c = (pts[tri[best]], pts[tri[(best + 1) % 3]], pts[tri[(best + 2) % 3]])
    abx, aby = b[0] - a[0], b[1] - a[1]
    acx, acy = c[0] - a[0], c[1] - a[1]
    d = 2.0 * (abx * acy - aby * acx)
    ab2 = abx * abx + aby * aby
    ac2 = acx * acx + acy * acy
    if d == 0.0:
        ux = uy = math.inf
    else:  # d is finite and nonzero or nan; numpy's division gives nan for the nan
        with np.errstate(all="ignore"):
            ux = float(np.float64(acy * ab2 - aby * ac2) / np.float64(d))
            uy = float(np.float64(abx * ac2 - acx * ab2) / np.float64(d))
    return a[0] + ux, a[1] + uy, math.sqrt(ux * ux + uy * uy)  # sqrt of nan is nan


# corners drawn from few values (ties of lengths and coordinates, repeated and collinear
# points, -0.0), from near-coincident slivers and from the extremes
coords = st.one_of(st.sampled_from([0.0, -0.0, 1.0, -1.0, 2.0, 0.5, 1e-12, 3.0]),
                   st.floats(-10.0, 10.0), st.floats(allow_nan=True, allow_infinity=True))


@PROPERTY
@given(st.lists(st.tuples(coords, coords), min_size=3, max_size=12),
       st.lists(st.tuples(st.integers(0, 11), st.integers(0, 11), st.integers(0, 11)),
                min_size=1, max_size=2 * CC_BLOCK + 3), st.integers(0, 2**32 - 1))
def test_circumcentres_are_the_loops_they_replaced(points, triangles, seed):
    pts = np.array(points, dtype=np.float64)
    tris = np.array([[a % len(pts), b % len(pts), c % len(pts)] for a, b, c in triangles],
                    dtype=np.int64)
    want = np.array([reference(pts, t) for t in tris]).reshape(-1, 3)
    none = (np.empty((0, 2)), np.empty(0), np.empty(0, dtype=np.bool_))
    cc, rad = refresh_circumcentres(pts, tris, *none)  # every triangle, in blocks
    assert same_bits(cc, want[:, :2]) and same_bits(rad, want[:, 2])
    # the refresh of some (the scalar loop): kept ones copied, the others computed
    rng = np.random.default_rng(seed)
    changed = rng.random(len(tris)) < 0.5
    old_cc, old_rad = rng.normal(size=(len(tris), 2)), rng.normal(size=len(tris))
    cc, rad = refresh_circumcentres(pts, tris, old_cc, old_rad, changed)
    assert same_bits(cc, np.where(changed[:, None], want[:, :2], old_cc))
    assert same_bits(rad, np.where(changed, want[:, 2], old_rad))


@pytest.mark.parametrize("m", [1, CC_BLOCK - 1, CC_BLOCK, CC_BLOCK + 1, 5 * CC_BLOCK + 7])
def test_circumcentres_of_a_jittered_mesh_in_every_block_length(m):
    rng = np.random.default_rng(m)
    pts = rng.normal(0.0, 5.0, (40, 2))
    pts[5] = pts[6] + 1e-12  # a sliver's corners all but coincide
    tris = rng.integers(0, 40, (m, 3))
    tris[0] = (5, 6, 7)
    want = np.array([reference(pts, t) for t in tris])
    none = (np.empty((0, 2)), np.empty(0), np.empty(0, dtype=np.bool_))
    cc, rad = delaunay_kernels.refresh_circumcentres(pts, tris, *none)
    assert same_bits(cc, want[:, :2]) and same_bits(rad, want[:, 2])


@PROPERTY
@given(st.floats(-5.0, 5.0), st.floats(6.0, 20.0), st.floats(0.01, 2.0), st.booleans())
def test_ties_of_the_longest_edge_go_to_the_corner_that_sorts_first(a, b, h, flip):
    """Two equal longest edges (two corners on one vertical, the third on their bisector),
    the corners stored in every order: the loop kept the corner that sorts first (here only
    by y); computed from the other the centre differs in its last bits for most of them."""
    pts = np.array([[a, -h], [a, h], [a + b, 0.0]])
    if flip:
        pts[:, 1] *= -1.0  # now corner 1 sorts first: the tie goes to it
    tris = np.array(list(itertools.permutations(range(3))), dtype=np.int64)  # every tie place
    want = np.array([reference(pts, t) for t in tris])
    none = (np.empty((0, 2)), np.empty(0), np.empty(0, dtype=np.bool_))
    cc, rad = refresh_circumcentres(pts, tris, *none)
    assert same_bits(cc, want[:, :2]) and same_bits(rad, want[:, 2])
