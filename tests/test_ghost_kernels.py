"""The compiled ghost candidates equal the numpy formulation they replaced, to the last bit.

The configurations are alpha shapes of random sheets: jittered lattices (the front and the
wall), islands and holes (cells removed at random), a bare lattice (exact ties in the
angles) and sparse clouds with lone points and long edges."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from cellsheet import Boundary
from cellsheet.geometry import ghost_kernels

from conftest import PROPERTY, lattice
from reference_ghosts import _corner_ghosts, _edge_ghosts


def alpha_edges(seed: int, kind: str):
    rng = np.random.default_rng(seed)
    if kind == "cloud":
        H = 60.0
        pts = rng.uniform([0.0, 0.0], [40.0, H], (int(rng.integers(1, 60)), 2))
    else:
        pts, H = lattice(int(rng.integers(2, 9)), int(rng.integers(2, 9)),
                         jitter=0.0 if kind == "bare" else 0.15, seed=seed)
        if kind == "holes":
            pts = pts[rng.random(len(pts)) > 0.3]
    b = Boundary(height=H, alpha_radius=float(rng.choice([3.0, 6.0, 12.0])))
    mesh, bnd, covered = b._alpha_complex(pts)
    return b, mesh, bnd


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["jitter", "bare", "holes", "cloud"]),
       r=st.sampled_from([1.0, 4.0, 7.3]), h=st.sampled_from([0.7, 2.0, 5.0]))
def test_compiled_ghost_candidates_equal_numpy(seed, kind, r, h):
    b, mesh, bnd = alpha_edges(seed, kind)
    seg = mesh.points[bnd]
    np.testing.assert_array_equal(ghost_kernels.edge_ghosts(seg.reshape(-1, 2, 2), r, h),
                                  _edge_ghosts(seg, r, h).reshape(-1, 2))
    k_grid = 4 * max(1, int(np.ceil(2 * np.pi * r / h / 4)))
    step = 2 * np.pi / k_grid
    want = _corner_ghosts(seg, bnd, r, step)
    if len(seg):
        d = seg[:, 1] - seg[:, 0]
        centre, theta = ghost_kernels.corner_arcs(seg, bnd, np.arctan2(d[:, 1], d[:, 0]),
                                            np.arctan2(-d[:, 1], -d[:, 0]), len(mesh.points),
                                            step)
        got = centre + r * np.column_stack([np.cos(theta), np.sin(theta)])
    else:
        got = np.empty((0, 2))
    np.testing.assert_array_equal(got, want.reshape(-1, 2))


def test_corner_arcs_found_on_a_real_front():
    # the comparison above is not vacuous: a sheet's front has convex corners with arcs
    b, mesh, bnd = alpha_edges(3, "jitter")
    seg = mesh.points[bnd]
    d = seg[:, 1] - seg[:, 0]
    centre, theta = ghost_kernels.corner_arcs(seg, bnd, np.arctan2(d[:, 1], d[:, 0]),
                                        np.arctan2(-d[:, 1], -d[:, 0]), len(mesh.points),
                                        2 * np.pi / 16)
    assert len(theta) >= 4
    assert len(ghost_kernels.edge_ghosts(seg, 4.0, 2.0)) >= len(seg)
