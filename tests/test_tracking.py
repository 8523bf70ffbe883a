"""The cells' mesh kept from step to step (cellsheet.geometry.tracking) against a tessellation
from scratch: after flips, insertions and wraps every product must be the same to the last
bit (the products are summed in an order that depends on coordinates only)."""

from __future__ import annotations

import attrs
import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from cellsheet import Boundary, Geometry
from cellsheet.geometry.tracking import MeshTracker

from conftest import DYNAMICS, NOISE, PROPERTY, lattice, make_sim


def assert_same(fast: Geometry, slow: Geometry) -> None:
    np.testing.assert_array_equal(fast.areas, slow.areas)
    np.testing.assert_array_equal(fast.centroids, slow.centroids)
    np.testing.assert_array_equal(fast.front_ghosts, slow.front_ghosts)
    np.testing.assert_array_equal(fast.vertices.point, slow.vertices.point)
    a, b = fast.neighbours, slow.neighbours
    np.testing.assert_array_equal(a.i, b.i)
    np.testing.assert_array_equal(a.j, b.j)
    np.testing.assert_array_equal(a.separation, b.separation)
    np.testing.assert_array_equal(a.edge_length, b.edge_length)


def assert_adjacency(tris: np.ndarray, nbr: np.ndarray) -> None:
    """Every side's neighbour lists the same side, reversed, and points back."""
    for t in range(len(tris)):
        for k in range(3):
            o = nbr[t, k]
            if o < 0:
                continue
            a, b = tris[t, (k + 1) % 3], tris[t, (k + 2) % 3]
            back = [j for j in range(3) if tris[o, (j + 1) % 3] == b and tris[o, (j + 2) % 3] == a]
            assert len(back) == 1 and nbr[o, back[0]] == t, \
                f"triangle {t} side {k} -> {o}: not mirrored ({tris[t]}, {tris[o]}, {nbr[o]})"


def scratch(geo: Geometry, tessellation: str = "insert") -> Geometry:
    """The same configuration with the cells triangulated afresh ("insert": the ghosts are
    inserted in the same order, so even cocircular ties come out alike; "rebuild": all of it
    by the triangulator, which may resolve ties otherwise, so agreement is to round-off)."""
    return Geometry(geo.positions, attrs.evolve(geo.boundary, tessellation=tessellation),
                    ids=geo.ids)


def assert_close(fast: Geometry, slow: Geometry) -> None:
    np.testing.assert_allclose(fast.areas, slow.areas, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fast.front_ghosts, slow.front_ghosts, rtol=0, atol=1e-11)
    real_a, real_b = fast.neighbours.edge_length > 1e-7, slow.neighbours.edge_length > 1e-7
    np.testing.assert_array_equal(fast.neighbours.j[real_a], slow.neighbours.j[real_b])


def test_a_run_with_divisions_keeps_its_mesh_and_matches_from_scratch():
    rules = DYNAMICS + NOISE + ["division", "division_timer", "area_gate"]
    sim = make_sim(rules, columns=10, rows=10, steps=400,
                   params={"division_timer": {"initial_max": 1.0, "mean_cycle": 3.0}})
    n0 = len(sim.tissue)
    for _ in range(8):
        sim.run(50)
        assert_same(sim.geometry, scratch(sim.geometry))
        assert_close(sim.geometry, scratch(sim.geometry, "rebuild"))
    tracker = sim._tracker
    assert len(sim.tissue) > n0  # daughters were inserted into the kept mesh
    assert tracker.repairs > 10 * tracker.rebuilds  # it is really kept, not rebuilt
    assert tracker.flips > 0


@PROPERTY
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.6), st.integers(0, 4))
@example(289, 0.5625, 4)  # folds leave a vertex with two triangles: a flip there was refused
def test_moves_wraps_and_new_cells_match_from_scratch(seed, step, new_cells):
    """Random jiggles up to `step` µm (enough to fold flat triangles along the hull), a drift
    in y that carries cells across the seam, and cells appended mid-way. The kept mesh's
    adjacency stays consistent at every step."""
    rng = np.random.default_rng(seed)
    pts, height = lattice(6, 6, jitter=0.1, seed=seed % 1000)
    b = Boundary(height=height)
    tracker = MeshTracker(b)
    ids = np.arange(len(pts))
    for k in range(6):
        pts = pts + rng.normal(0.0, step, pts.shape) + (0.0, 0.7)
        pts[:, 1] = np.mod(pts[:, 1], height)
        pts[:, 0] = np.maximum(pts[:, 0], 0.5)
        if k == 3 and new_cells:
            rows = rng.choice(len(pts), new_cells, replace=False)
            pts = np.concatenate([pts, pts[rows] + rng.normal(0.0, 0.5, (new_cells, 2))])
            pts[:, 1] = np.mod(pts[:, 1], height)
            ids = np.arange(len(pts))
        fast = Geometry(pts, b, ids=ids, tracker=tracker)
        assert_same(fast, scratch(fast))
        assert_adjacency(tracker._tris, tracker._nbr)


def test_removed_cells_rebuild_the_mesh():
    pts, height = lattice(6, 6, jitter=0.1)
    b = Boundary(height=height)
    tracker = MeshTracker(b)
    Geometry(pts, b, tracker=tracker).areas
    keep = np.arange(1, len(pts))
    fast = Geometry(pts[keep], b, ids=keep, tracker=tracker)
    assert_same(fast, scratch(fast))
    assert tracker.rebuilds == 2


@PROPERTY
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.integers(0, 200))
def test_edge_reductions_match_numpy(seed, n, e):
    """The compiled reductions over neighbour edges give numpy's numbers exactly."""
    from cellsheet.geometry import sum_differences, sum_per_cell, voronoi_kernels

    rng = np.random.default_rng(seed)
    i, j = rng.integers(0, n, e), rng.integers(0, n, e)
    values = rng.normal(size=(n, 2))
    np.testing.assert_array_equal(sum_differences(i, j, values, n),
                                  sum_per_cell(i, values[j] - values[i], n))
    area = rng.uniform(0.0, 10.0, n)
    if n > 2:
        area[rng.integers(0, n)] = np.nan
    expected = area.copy()
    with np.errstate(invalid="ignore"):  # NaN against a number
        np.minimum.at(expected, i, area[j])
    np.testing.assert_array_equal(voronoi_kernels.smallest_around(area, i, j), expected)


def _trapezoid(rng) -> np.ndarray:
    """Two close points and two far ones, symmetric about one vertical line: an isosceles
    trapezoid, cocircular (the shape two anchors about the middle of the ring make with the
    two frame corners beyond them)."""
    cx, y0 = rng.uniform(-100, 100), rng.uniform(100, 3000)
    h, far, dy = rng.uniform(1, 10), rng.uniform(500, 2000), rng.uniform(50, 200)
    return np.array([[cx - h, y0], [cx + h, y0], [cx + far, y0 + dy], [cx - far, y0 + dy]])


def test_repair_leaves_a_cocircular_quad_of_fixed_points_alone():
    """Round-off calls both diagonals of such a trapezoid illegal: with its points movable the
    repair flips them to and fro until it gives up (-1, a rebuild), with them fixed it leaves
    the quad as it is; a quad with one movable point is still made Delaunay."""
    from cellsheet.geometry.delaunay_kernels import repair

    tris0 = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)  # diagonal 0-2
    nbr0 = np.array([[-1, 1, -1], [-1, -1, 0]], dtype=np.int64)
    rng = np.random.default_rng(5)
    cycling = [p for p in (_trapezoid(rng) for _ in range(300))
               if repair(p, tris0.copy(), nbr0.copy(), 2, 1000, 4) < 0]
    assert len(cycling) >= 5, "no trapezoid that round-off makes cycle: the test tests nothing"
    for pts in cycling:
        tris, nbr = tris0.copy(), nbr0.copy()
        assert repair(pts, tris, nbr, 2, 1000, 0) == 0
        assert np.array_equal(tris, tris0) and np.array_equal(nbr, nbr0)
        # point 1 moved into the far corners' side: 0-2 is now plainly illegal, and flipped
        moved = pts.copy()
        moved[1, 1] += 30.0
        tris, nbr = tris0.copy(), nbr0.copy()
        assert repair(moved, tris, nbr, 2, 1000, 2) == 1
        assert sorted(map(sorted, tris.tolist())) == [[0, 1, 3], [1, 2, 3]]
        assert_adjacency(tris, nbr)


def test_copies_that_are_not_one_per_cell_are_refused_and_the_mesh_rebuilt():
    """Relabelling into output rows needs exactly one winding-0 copy of each cell (rows left
    unwritten would hold an old array's values): with two copies of one cell in winding 0
    (and none of another) ``output_order`` raises, and the tracker starts afresh instead of
    handing out that mesh."""
    import pytest

    from cellsheet.geometry.seam_kernels import output_order

    pts, height = lattice(6, 8, jitter=0.1, seed=3)
    b = Boundary(height=height)
    tracker = MeshTracker(b)
    ids = np.arange(len(pts))
    first = tracker.mesh(pts, ids)
    zero = np.flatnonzero(tracker._wind == 0)
    broken = tracker._src.copy()
    broken[zero[1]] = broken[zero[0]]  # cell 1's copy now claims cell 0: n copies, not n cells
    with pytest.raises(ValueError, match="one copy of winding 0 per cell"):
        output_order(broken, tracker._wind, len(pts), tracker._pts, tracker._tris,
                     tracker._nbr)
    tracker._src = broken
    before = tracker.rebuilds
    again = tracker.mesh(pts, ids)
    assert tracker.rebuilds == before + 1
    np.testing.assert_array_equal(again.source[:len(pts)], np.arange(len(pts)))
    np.testing.assert_array_equal(again.points[:len(pts)], first.points[:len(pts)])
