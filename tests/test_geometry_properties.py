"""Properties of the Voronoi geometry (cellsheet.geometry.Geometry inside a Boundary) on random
and degenerate configurations, and of short runs.

What is exactly checkable, independent of the construction:
* the real cells' polygons have disjoint interiors, in the plane *and* once folded into the
  periodic strip: sum(areas) == area(union) == area(union of the copies shifted by 0, ±L_y
  and clipped to 0 <= y < L_y);
* each polygon is convex, counter-clockwise, contains its particle, and its shoelace area and
  centroid are the reported ``areas`` and ``centroids``;
* the areas equal those of an independent Voronoi diagram (scipy/Qhull) of the same
  tessellation points (cells, ghosts and their periodic images);
* neighbour relations are symmetric with antisymmetric minimum-image separations;
* cells far from every ghost are determined by the cells alone, so their areas do not change
  when the whole configuration is translated in y (mod L_y).
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, Voronoi

from cellsheet import Boundary, Geometry
from cellsheet.initial import hexagonal_sheet

from conftest import (DIVISION, DYNAMICS, NOISE, PROPERTY, lattice, make_sim, match_points,
                      min_image, mirror, mirror_symmetric_sheet)

# -- configurations -------------------------------------------------------------------------


def spread_points(rng, n: int, width: float, H: float) -> np.ndarray:
    """Up to ``n`` uniform points in [0.5, 0.5 + width) x [0, H), no two closer than 0.4 µm
    (minimum image in y)."""
    pts = []
    for _ in range(40 * n):
        p = np.array([rng.uniform(0.5, 0.5 + width), rng.uniform(0.0, H)])
        if all(np.hypot(*min_image(p - q, H)) > 0.4 for q in pts):
            pts.append(p)
        if len(pts) == n:
            break
    return np.array(pts)


@st.composite
def hex_configs(draw):
    cols = draw(st.integers(3, 9))
    rows = draw(st.integers(4, 9))
    area = draw(st.floats(4.0, 12.0))
    jitter = draw(st.sampled_from([0.0, 0.02, 0.1, 0.25]))
    x_start = draw(st.floats(0.5, 5.0))
    seed = draw(st.integers(0, 2**32 - 1))
    pts, H = hexagonal_sheet(cols, rows, area, x_start, jitter, np.random.default_rng(seed))
    return pts, H


@st.composite
def square_configs(draw):
    """Square lattices: every Delaunay quad is cocircular (zero-length Voronoi edges)."""
    cols = draw(st.integers(2, 7))
    rows = draw(st.integers(4, 9))
    s = draw(st.floats(1.5, 3.0))
    x_start = draw(st.floats(0.5, 3.0))
    y_off = draw(st.sampled_from([0.0, 0.5]))  # rows exactly on the seam, or straddling it
    c, r = np.meshgrid(np.arange(cols), np.arange(rows), indexing="ij")
    pts = np.column_stack([x_start + s * c.ravel(), s * (r.ravel() + y_off)])
    return pts, rows * s


@st.composite
def random_configs(draw):
    """Uniform points with a minimum separation (dart throwing) in a box, at the densities of
    a sheet (0.12-0.6 cells/µm²; the initial sheet has 0.14). Sparser sets: see
    test_sparse_cells_are_closed_by_ghosts and test_sparse_configurations_are_closed."""
    n = draw(st.integers(2, 40))
    H = draw(st.floats(8.0, 25.0))
    density = draw(st.floats(0.12, 0.6))
    width = n / (H * density)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return spread_points(rng, n, width, H), H


@st.composite
def seam_configs(draw):
    """A cell exactly on the seam (y = 0) and another a hair below it (y -> L_y)."""
    pts, H = draw(random_configs())
    assume(len(pts) >= 3)
    pts = pts.copy()
    pts[0, 1] = 0.0
    pts[1, 1] = np.nextafter(H, 0.0)
    d = min_image(pts[:, None, :] - pts[None, :, :], H)
    r = np.hypot(d[..., 0], d[..., 1])
    np.fill_diagonal(r, np.inf)
    assume(r.min() > 0.2)  # (near-)coincident cells are not a configuration of the model
    return pts, H


def not_collinear(cfg):
    pts, H = cfg
    # collinear sets crash the triangulation: see test_collinear_tissue_does_not_crash
    return np.ptp(pts[:, 0]) > 1e-6


configs = st.one_of(hex_configs(), square_configs(), random_configs(),
                    seam_configs()).filter(not_collinear)


# -- helpers -------------------------------------------------------------------------------
def shoelace(v):
    x, y = v[:, 0], v[:, 1]
    return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)


def dedupe(v, tol=1e-9):
    """Drop vertices within tol of the previous one (cyclically)."""
    keep = np.hypot(*(v - np.roll(v, 1, axis=0)).T) > tol
    return v[keep] if keep.any() else v[:1]


def qhull_areas(geo):
    """Areas of the real cells in scipy's Voronoi diagram of the same tessellation points."""
    pts = np.concatenate([geo.positions, geo.ghosts.points])
    ext, _ = geo.boundary.periodic_images(pts)
    vor = Voronoi(ext)
    out = np.full(geo.n, np.nan)
    for i in range(geo.n):
        region = vor.regions[vor.point_region[i]]
        assert region and -1 not in region, f"cell {i} is not closed"
        out[i] = ConvexHull(vor.vertices[region]).volume
    return out


def far_from_ghosts(geo, H):
    """Cells whose polygon no ghost can cut: every ghost is further than twice the furthest
    vertex, so each vertex is closer to its own particle than to any ghost."""
    g = geo.ghosts.points
    if len(g) == 0:
        return np.ones(geo.n, bool)
    d = min_image(geo.positions[:, None, :] - g[None, :, :], H)
    dmin = np.hypot(d[..., 0], d[..., 1]).min(axis=1)
    return dmin > 2.0 * geo.vertices.distance * (1 + 1e-6) + 1e-6


# -- tiling --------------------------------------------------------------------------------
@PROPERTY
@given(configs)
def test_cells_tile_without_overlap_and_match_qhull(cfg):
    pts, H = cfg
    geo = Geometry(pts, Boundary(height=H))
    areas = geo.areas
    assert areas.shape == (len(pts),)
    assert np.all(np.isfinite(areas)) and np.all(areas > 0)

    # vertices repeated by cocircular points (coincident up to round-off) are dropped first:
    # their order is arbitrary and can make a zero-area spike (see the report)
    rings = [dedupe(geo.polygons[k]) for k in range(geo.n)]
    polys = [shapely.Polygon(w) for w in rings]
    assert all(p.is_valid for p in polys)
    total = areas.sum()
    # no overlaps in the plane (snap-rounded overlay: robust for the shared edges, which two
    # cells compute from the same circumcentres only up to round-off)
    assert shapely.union_all(polys, grid_size=1e-9).area == pytest.approx(total, rel=1e-7)
    # ... and none once folded into the periodic strip (periodic images are consistent)
    strip = shapely.box(-1e4, 0.0, 1e4, H)
    folded = [shapely.intersection(shapely.affinity.translate(p, 0.0, s), strip)
              for p in polys for s in (-H, 0.0, H)]
    assert shapely.union_all(folded, grid_size=1e-9).area == pytest.approx(total, rel=1e-7)

    for k, p in enumerate(polys):
        v = geo.polygons[k]
        assert shoelace(v) == pytest.approx(areas[k], rel=1e-9)  # counter-clockwise, same area
        # convex and counter-clockwise: every turn is a left turn
        w = rings[k]
        e = np.roll(w, -1, axis=0) - w
        turn = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
        assert len(w) >= 3 and np.all(turn > -1e-9), f"cell {k} is not a convex ccw polygon"
        assert p.buffer(1e-9).contains(shapely.Point(pts[k]))
        c = p.centroid
        np.testing.assert_allclose(geo.centroids[k], (c.x, c.y), rtol=0, atol=1e-8)

    np.testing.assert_allclose(qhull_areas(geo), areas, rtol=1e-8, atol=1e-9)


@PROPERTY
@given(configs)
def test_neighbours_are_symmetric_minimum_image_pairs(cfg):
    pts, H = cfg
    geo = Geometry(pts, Boundary(height=H))
    nb = geo.neighbours
    # the separation is r_i - r_j up to a whole period in y: which image of j is the neighbour
    d = nb.separation - (pts[nb.i] - pts[nb.j])
    np.testing.assert_allclose(d[:, 0], 0.0, atol=1e-12)
    shift = np.round(d[:, 1] / H).astype(int)
    np.testing.assert_allclose(d[:, 1], shift * H, rtol=0, atol=1e-9)
    # in a narrow strip a pair can touch through two images: key contacts by the image too
    contacts = {(int(i), int(j), int(s)): k for k, (i, j, s) in enumerate(zip(nb.i, nb.j, shift))}
    assert len(contacts) == len(nb.i), "a contact is listed twice"
    for (i, j, s), k in contacts.items():
        assert not (i == j and s == 0), "a cell is its own neighbour"
        assert (j, i, -s) in contacts, f"{i} -> {j} (image {s}) without the reverse"
        back = contacts[(j, i, -s)]
        np.testing.assert_allclose(nb.separation[k], -nb.separation[back], atol=1e-12)
        assert nb.edge_length[k] == pytest.approx(nb.edge_length[back], rel=1e-9, abs=1e-12)
    assert np.all(nb.edge_length > 0)
    np.testing.assert_array_equal(geo.coordination, np.bincount(nb.i, minlength=geo.n))


@PROPERTY
@given(configs)
def test_coordination_of_cells_with_a_close_neighbour(cfg):
    """A cell's nearest point is always a Voronoi neighbour; ghosts are ~r_offset away from
    every cell, so a cell with another cell closer than that has coordination >= 1."""
    pts, H = cfg
    assume(len(pts) >= 3)
    b = Boundary(height=H)
    geo = Geometry(pts, b)
    d = min_image(pts[:, None, :] - pts[None, :, :], H)
    r = np.hypot(d[..., 0], d[..., 1])
    np.fill_diagonal(r, np.inf)
    close = r.min(axis=1) < 0.9 * b.r_offset
    assert np.all(geo.coordination[close] >= 1)


@PROPERTY
@given(hex_configs(), st.floats(0.0, 1.0))
def test_cells_away_from_ghosts_are_invariant_under_y_translation(cfg, frac):
    pts, H = cfg
    b = Boundary(height=H)
    dy = frac * H
    moved = pts.copy()
    moved[:, 1] = np.mod(moved[:, 1] + dy, H)
    moved[moved[:, 1] >= H, 1] = 0.0
    g0, g1 = Geometry(pts, b), Geometry(moved, b)
    inner = far_from_ghosts(g0, H) & far_from_ghosts(g1, H)
    np.testing.assert_allclose(g1.areas[inner], g0.areas[inner], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(g1.coordination[inner], g0.coordination[inner])


def test_far_from_ghosts_selects_the_interior_of_a_sheet():
    """The interior mask used above is not vacuous."""
    pts, H = lattice(8, 8, jitter=0.05, seed=1)
    inner = far_from_ghosts(Geometry(pts, Boundary(height=H)), H)
    assert inner.sum() >= 24


# Regression (found with this file on 422dfa4, fixed in d562b1c): ghosts used to be sampled at
# equal arclength from the arbitrary first vertex of each buffered ring, so boundary cells
# changed area by up to 3.5 % when the sheet was translated in y.
@pytest.mark.parametrize("dy", [0.3, 1.7, 5.0])
def test_all_areas_are_invariant_under_y_translation(dy):
    pts, H = lattice(8, 8, jitter=0.05, seed=0)
    b = Boundary(height=H)
    moved = pts.copy()
    moved[:, 1] = np.mod(moved[:, 1] + dy, H)
    np.testing.assert_allclose(Geometry(moved, b).areas, Geometry(pts, b).areas, rtol=0,
                               atol=1e-9)


# Regression (found on d562b1c, fixed in 4425bab): the grid angles at the ends of a corner arc
# were decided by open-interval tests on rounded angles; an edge straddling the mirror axis is
# exactly vertical, its arc ends exactly on grid angle 0, and round-off kept the ghost there on
# one side only (ghost sets off by up to 1 µm, boundary areas by 0.05 µm²).
@pytest.mark.parametrize("seed, jitter", [(6, 0.08), (19, 0.08), (20, 0.15)])
def test_mirror_symmetric_configuration_has_mirror_symmetric_geometry(seed, jitter):
    pts, H = mirror_symmetric_sheet(seed, jitter=jitter)
    geo = Geometry(pts, Boundary(height=H))
    perm = match_points(mirror(pts, H), pts, H, tol=1e-12)  # mirror(pts[i]) = pts[perm[i]]
    g = geo.ghosts.points
    match_points(mirror(g, H), g, H, tol=1e-9)  # the ghost set is its own mirror image
    np.testing.assert_allclose(geo.areas[perm], geo.areas, rtol=0, atol=1e-9)
    np.testing.assert_allclose(geo.front_ghosts[perm], geo.front_ghosts * [1.0, -1.0], atol=1e-9)


# -- exact lattices -------------------------------------------------------------------------
def test_perfect_hexagonal_lattice_interior():
    pts, H = lattice(8, 8, jitter=0.0)
    geo = Geometry(pts, Boundary(height=H))
    inner = far_from_ghosts(geo, H)
    assert inner.sum() >= 16
    np.testing.assert_allclose(geo.areas[inner], 7.1, rtol=1e-12)
    np.testing.assert_array_equal(geo.coordination[inner], 6)
    d = np.sqrt(2 * 7.1 / np.sqrt(3))
    np.testing.assert_allclose(geo.vertices.distance[inner], d / np.sqrt(3), rtol=1e-12)


def test_square_lattice_ignores_degenerate_contacts():
    s, cols, rows = 2.0, 7, 8
    c, r = np.meshgrid(np.arange(cols), np.arange(rows), indexing="ij")
    pts = np.column_stack([1.0 + s * c.ravel(), s * r.ravel()])
    geo = Geometry(pts, Boundary(height=rows * s))
    inner = far_from_ghosts(geo, rows * s)
    assert inner.sum() >= 8
    np.testing.assert_allclose(geo.areas[inner], s * s, rtol=1e-12)
    # the diagonal contacts of cocircular quads have zero length: not neighbours
    np.testing.assert_array_equal(geo.coordination[inner], 4)


# Regression (found on 422dfa4, fixed in d562b1c): collinear input made Triangle omit the
# 'triangles' key (KeyError) and Qhull raise QH6013; a scene with initial.columns = 1 and
# jitter = 0 crashed at the first step.
@pytest.mark.parametrize("backend", ["triangle", "qhull"])
@pytest.mark.parametrize("case", ["one_cell", "column"])
def test_collinear_tissue_does_not_crash(case, backend):
    H = 20.0
    if case == "one_cell":
        pts = np.array([[5.0, 3.0]])
    else:
        pts = np.column_stack([np.full(8, 3.0), np.arange(8) * 2.5])
    geo = Geometry(pts, Boundary(height=H, backend=backend))
    assert np.all(np.isfinite(geo.areas)) and np.all(geo.areas > 0)
    polys = [shapely.Polygon(geo.polygons[k]) for k in range(geo.n)]
    assert shapely.union_all(polys).area == pytest.approx(geo.areas.sum(), rel=1e-9)
    # every cell of an evenly spaced periodic column is equivalent
    np.testing.assert_allclose(geo.areas, geo.areas[0], rtol=1e-9)


def test_single_straight_column_scene_runs():
    sim = make_sim(DYNAMICS, columns=1, rows=8, jitter=0.0)
    sim.run(3)
    assert np.all(np.isfinite(sim.tissue.position))
    np.testing.assert_allclose(sim.geometry.areas, sim.geometry.areas[0], rtol=1e-9)


# Regression (found on 422dfa4 and d562b1c, fixed in 4425bab): _cuts_an_edge dropped every
# ghost inside the diametral circle of a boundary edge; edges longer than 2 r_offset (up to
# 2 alpha_radius = 24 µm, e.g. a sparse group joined to its own periodic images in a short
# strip) lost all their ghosts, real cells were left open on the hull of the tessellation and
# the areas came out silently wrong (-12.4 and -22.7 µm², overlapping polygons, no ghost at
# all for the two cells of "two_cells_short_strip").
SPARSE = {
    "two_cells": (np.array([[1.54644854, 4.47736715], [3.75690296, 1.37873913]]), 15.0),
    "three_cells": (np.array([[7.15368112, 0.0], [2.37407497, 15.0 - 1e-12],
                              [4.55380888, 6.34989673]]), 15.0),
    "two_cells_short_strip": (np.array([[5.1, 4.3], [7.3, 10.5]]), 13.4),
    "seven_cells": (np.array([[1.38, 16.11], [5.46, 18.08], [5.42, 11.31], [3.47, 14.80],
                              [4.28, 15.13], [4.31, 13.59], [5.91, 7.29]]), 18.38),
}


def assert_closed_tiling(pts, H):
    geo = Geometry(pts, Boundary(height=H))
    assert np.all(geo.areas > 0)
    np.testing.assert_allclose(qhull_areas(geo), geo.areas, rtol=1e-8)  # closed cells
    polys = [shapely.Polygon(dedupe(geo.polygons[k])) for k in range(geo.n)]
    assert shapely.union_all(polys, grid_size=1e-9).area == pytest.approx(geo.areas.sum(),
                                                                          rel=1e-7)


@pytest.mark.parametrize("case", sorted(SPARSE))
def test_sparse_cells_are_closed_by_ghosts(case):
    assert_closed_tiling(*SPARSE[case])


@st.composite
def sparse_configs(draw):
    """1-25 cells at 0.005-0.15 cells/µm², in strips as short as 6 µm (a group can then join
    its own periodic images in the alpha shape)."""
    n = draw(st.integers(1, 25))
    H = draw(st.floats(6.0, 40.0))
    density = draw(st.floats(0.005, 0.15))
    width = max(n / (H * density), 0.5)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return spread_points(rng, n, width, H), H


@PROPERTY
@given(sparse_configs())
def test_sparse_configurations_are_closed(cfg):
    assert_closed_tiling(*cfg)


# -- the wrap and short runs ------------------------------------------------------------------
@PROPERTY
@given(st.floats(1.0, 100.0),
       st.lists(st.one_of(st.floats(-1e6, 1e6), st.sampled_from([-0.0, -1e-300, -5e-324,
                                                                  1e-300])),
                min_size=1, max_size=20))
def test_wrap_maps_into_the_strip(H, ys):
    y = np.array(ys, dtype=float)
    ys_extra = np.concatenate([y, [H, -H, 2 * H, np.nextafter(H, 0), -np.nextafter(0, 1)]])
    pos = np.column_stack([np.zeros_like(ys_extra), ys_extra])
    Boundary(height=H).wrap(pos)
    w = pos[:, 1]
    assert np.all((w >= 0.0) & (w < H))
    k = (ys_extra - w) / H  # congruent mod H (up to round-off of the subtraction)
    assert np.all(np.abs(k - np.round(k)) * H <= 1e-9 * np.maximum(1.0, np.abs(ys_extra)))


@PROPERTY
@given(st.floats(1.0, 100.0),
       st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-1.0, 101.0),
                          st.sampled_from([0.0, -0.0, -5e-324, 5e-324, 100.0, 1.0])),
                min_size=1, max_size=30))
def test_wrap_is_numpys_remainder_to_the_bit(H, ys):
    """The compiled wrap of the strip gives numpy's ``np.mod`` (then exactly H to 0) bit for
    bit, for y inside the strip (left as it is), on its edges, outside it and non-finite."""
    special = [H, np.nextafter(H, 0), np.nextafter(0.0, 1.0), -H, 0.0, -0.0, -5e-324, np.inf,
               -np.inf, np.nan, 1e300, -1e300]  # every example, whatever hypothesis draws
    y = np.array(ys + special, dtype=float)
    pos = np.column_stack([np.zeros_like(y), y])
    Boundary(height=H).wrap(pos)
    with np.errstate(invalid="ignore"):  # np.mod of ±inf is NaN, with a warning
        want = np.mod(y, H)
    want[want >= H] = 0.0
    assert pos[:, 1].tobytes() == want.tobytes()


def easy_division_sim(seed):
    return make_sim(DYNAMICS + NOISE + DIVISION, columns=6, rows=6, seed=seed, dt=0.005, params={
        "division_timer": {"initial_max": 0.0, "mean_cycle": 0.1},
        "area_gate": {"R_d": 0.5}, "velocity_gate": {"v_max": 100.0},
        "shape_gate": {"R0": 0.0}})


@PROPERTY
@given(st.integers(0, 10_000))
def test_short_run_with_divisions_keeps_invariants(seed):
    sim = easy_division_sim(seed)
    H = sim.boundary.height
    t = sim.tissue
    seen = set(t.ids.tolist())
    n0 = len(t)
    for _ in range(15):
        sim.step()
        ids = t.ids
        assert len(np.unique(ids)) == len(ids), "ids must stay unique"
        assert ids.max() < t.next_id
        new = set(ids.tolist()) - seen
        assert min(new, default=t.next_id) >= min(seen) and new.isdisjoint(seen)
        assert set(t["parent"][t["parent"] >= 0].tolist()) <= seen | new
        seen |= new
        y = t.position[:, 1]
        assert np.all((y >= 0.0) & (y < H))
        assert np.all(np.isfinite(t.position))
    assert len(t) > 2 * n0, "divisions (beyond the first round) must actually happen"
    assert sorted(seen) == list(range(t.next_id)), "ids are dense and never reused"


# -- ghosts inserted into the cells' mesh against a triangulation from scratch ---------------
def _products(geo):
    nb = geo.neighbours
    # a pair can touch twice (across the seam and directly): order by separation too
    order = np.lexsort((np.round(nb.separation[:, 1], 6), np.round(nb.separation[:, 0], 6),
                        nb.j, nb.i))
    return (geo.areas, geo.centroids, geo.front_ghosts,
            np.column_stack([nb.i, nb.j])[order], nb.separation[order], nb.edge_length[order])


@PROPERTY
@given(configs)
def test_inserted_ghosts_give_the_tessellation_from_scratch(cfg):
    pts, H = cfg
    fast = Geometry(pts, Boundary(height=H, tessellation="insert"))
    slow = Geometry(pts, Boundary(height=H, tessellation="rebuild"))
    a, b = _products(fast), _products(slow)
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)  # areas
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-9)  # centroids
    np.testing.assert_allclose(a[2], b[2], rtol=0, atol=1e-9)  # front bias g_i
    # contacts of cocircular points (square lattice) may be listed on either diagonal with
    # a zero-length edge: compare the contacts that have a real edge
    real_a, real_b = a[5] > 1e-7, b[5] > 1e-7
    np.testing.assert_array_equal(a[3][real_a], b[3][real_b])
    np.testing.assert_allclose(a[4][real_a], b[4][real_b], atol=1e-9)


def test_insertion_is_used_on_a_real_sheet_and_matches_from_scratch():
    sim = make_sim(steps=30)
    sim.run(30)
    pts, b = sim.tissue.position, sim.boundary
    fast = Geometry(pts, b)
    slow = Geometry(pts, Boundary(height=b.height, tessellation="rebuild"))
    a, s = _products(fast), _products(slow)
    assert fast.inserted and not slow.inserted
    np.testing.assert_allclose(a[0], s[0], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(a[3], s[3])
