"""The island and the wound (cellsheet/colonies.py): free boundaries with any number of loops,
no wall; their tessellation against a from-scratch Voronoi diagram and the independent
half-plane construction, under translations and mirror images, as a hole closes and as two
fronts meet; short runs of both kinds checked by the invariants of ``cellsheet.testing``."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, Voronoi

from cellsheet.colonies import Island, Wound

from conftest import PROPERTY
from cellsheet.errors import InitialConditionError, SceneError
from cellsheet.geometry import Geometry
from cellsheet.geometry.tracking import MeshTracker
from cellsheet.initial import hexagonal_disc, hexagonal_sheet, hexagonal_width
from cellsheet.scene import load_scene
from cellsheet.scheduler import Simulation
from cellsheet.testing import (check_closed, check_neighbours, check_simulation,
                               check_tiling)

AREA = 6.9
D = np.sqrt(2.0 * AREA / np.sqrt(3.0))  # lattice spacing


def island_points(radius=20.0, seed=1, jitter=0.05):
    return hexagonal_disc(radius, AREA, jitter, np.random.default_rng(seed))


def box_sheet(columns=24, rows=20, seed=1, jitter=0.05):
    pts, height = hexagonal_sheet(columns, rows, AREA, 0.25 * D, jitter,
                                  np.random.default_rng(seed))
    width = hexagonal_width(columns, AREA)
    pts[:, 0] = np.mod(pts[:, 0], width)
    return pts, width, height


def geometry(points, boundary, tracked=False):
    tracker = MeshTracker(boundary) if tracked else None
    return Geometry(points, boundary, tracker=tracker)


def pairs(nb):
    keep = nb.i < nb.j
    return set(zip(nb.i[keep].tolist(), nb.j[keep].tolist()))


# -- the island ---------------------------------------------------------------------------------
@pytest.mark.parametrize("tessellation", ["track", "insert", "rebuild"])
def test_island_tessellation_is_the_voronoi_diagram_of_cells_and_ghosts(tessellation):
    pts = island_points()
    b = Island(r_offset=7.2, tessellation=tessellation)
    geo = geometry(pts, b, tracked=True)
    ghosts = geo.ghosts.points
    assert len(ghosts) > 0 and geo.ghosts.front.all()
    vor = Voronoi(np.concatenate([pts, ghosts]))
    n = len(pts)
    areas = np.empty(n)
    for k in range(n):
        region = vor.regions[vor.point_region[k]]
        assert -1 not in region, f"cell {k} open in the reference diagram"
        areas[k] = ConvexHull(vor.vertices[region]).volume
    np.testing.assert_allclose(geo.areas, areas, rtol=1e-9)
    ref = set()
    for (p, q), verts in zip(vor.ridge_points, vor.ridge_vertices):
        if p < n and q < n and -1 not in verts:
            a, c = vor.vertices[verts]
            if np.hypot(*(a - c)) > 1e-9:
                ref.add((min(p, q), max(p, q)))
    assert pairs(geo.neighbours) == ref
    assert np.isfinite(geo.areas).all() and (geo.areas > 0).all()
    check_tiling(geo)
    check_neighbours(geo.neighbours, positions=pts)


def test_island_has_no_periodicity():
    b = Island()
    pts = island_points(10.0)
    before = pts.copy()
    b.wrap(pts)
    np.testing.assert_array_equal(pts, before)
    d = np.array([[1e4, -3e5], [-2.0, 7.5]])
    np.testing.assert_array_equal(b.minimum_image(d.copy()), d)
    ext, src = b.periodic_images(pts)
    np.testing.assert_array_equal(ext, pts)
    np.testing.assert_array_equal(src, np.arange(len(pts)))


def test_island_rim_ghosts_bias_cells_outward():
    pts = island_points(15.0)
    geo = geometry(pts, Island(r_offset=7.2))
    g = geo.front_ghosts
    touched = np.hypot(*g.T) > 0
    assert touched.sum() >= 20  # the rim
    radial = np.einsum("ij,ij->i", g[touched], pts[touched]) / np.hypot(*pts[touched].T)
    assert (radial > 0.5).all(), radial.min()
    # the interior is untouched
    assert not touched[np.hypot(*pts.T) < 8.0].any()


@pytest.mark.parametrize("move", ["translate", "mirror", "rotate"])
def test_island_moves_with_the_colony(move):
    pts = island_points(14.0, seed=3)
    b = Island(r_offset=7.2)
    if move == "translate":
        q = pts + np.array([31.25, -17.5])
        back = lambda v: v  # noqa: E731
    elif move == "mirror":
        q = pts * np.array([-1.0, 1.0])
        back = lambda v: v * np.array([-1.0, 1.0])  # noqa: E731
    else:  # a quarter turn is exact in floating point
        q = np.column_stack([-pts[:, 1], pts[:, 0]])
        back = lambda v: np.column_stack([v[:, 1], -v[:, 0]])  # noqa: E731
    g0, g1 = geometry(pts, b), geometry(q, b)
    np.testing.assert_allclose(g1.areas, g0.areas, rtol=1e-9)
    np.testing.assert_allclose(back(g1.front_ghosts), g0.front_ghosts, atol=1e-9)
    assert len(g1.ghosts.points) == len(g0.ghosts.points)
    np.testing.assert_array_equal(g1.coordination, g0.coordination)


def test_island_with_a_hole_has_two_loops_and_both_bias_outward_of_the_tissue():
    pts = island_points(30.0)
    r = np.hypot(*pts.T)
    pts = pts[r > 14.0]  # an annulus: the rim and a hole
    b = Island(r_offset=7.2)
    geo = geometry(pts, b)
    gh = np.hypot(*geo.ghosts.points.T)
    assert (gh < 14.0).sum() > 10 and (gh > 30.0).sum() > 10  # ghosts on both loops
    edges = b.free_edges(pts)
    mid = np.hypot(*edges.mean(axis=1).T)
    assert (mid < 16.0).any() and (mid > 28.0).any()
    # the loops are oriented with the tissue on the left: the rim counter-clockwise, the hole
    # clockwise (signed area of each set of edges about the origin)
    cross = edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0]
    assert cross[mid > 28.0].sum() > 0 > cross[mid < 16.0].sum()
    g = geo.front_ghosts
    r = np.hypot(*pts.T)
    radial = np.einsum("ij,ij->i", g, pts) / r
    inner = (r < 17.0) & (np.hypot(*g.T) > 0)
    outer = (r > 27.0) & (np.hypot(*g.T) > 0)
    assert inner.sum() > 5 and outer.sum() > 5
    assert (radial[inner] < -0.5).all() and (radial[outer] > 0.5).all()
    check_tiling(geo)
    check_closed(geo)


def test_island_hole_that_closes_leaves_no_ghosts_inside():
    pts = island_points(30.0, jitter=0.0)
    b = Island(r_offset=7.2)
    inner_ghosts = []
    for hole in (14.0, 8.0, 4.0):  # the hole shrinks
        q = pts[np.hypot(*pts.T) > hole]
        geo = geometry(q, b)
        inner_ghosts.append(int((np.hypot(*geo.ghosts.points.T) < hole).sum()))
        assert np.isfinite(geo.areas).all() and (geo.areas > 0).all()
        check_tiling(geo)
    assert inner_ghosts[0] > 0 and inner_ghosts[-1] == 0, inner_ghosts


# -- the wound ----------------------------------------------------------------------------------
def disc_wound(gap_radius, columns=20, rows=16):
    pts, width, height = box_sheet(columns, rows)
    c = np.array([0.5 * width, 0.5 * height])
    return pts[np.hypot(*(pts - c).T) >= gap_radius], width, height, c


def test_wound_hole_that_closes():
    """A disc gap shrunk until the alpha shape has no inner loop: its ghosts vanish, the
    tessellation stays closed and every area finite and positive."""
    seen, edges = [], []
    for radius in (14.0, 6.0, 3.0):
        pts, width, height, c = disc_wound(radius)
        b = Wound(height=height, width=width, r_offset=7.2)
        geo = geometry(pts, b)
        g = geo.ghosts.points
        seen.append(len(g))
        edges.append(len(b.free_edges(pts)))
        if len(g):
            assert (np.hypot(*(g - c).T) < radius).all()  # every ghost is in the gap
            assert geo.ghosts.front.all()
        assert np.isfinite(geo.areas).all() and (geo.areas > 0).all()
        if radius in (14.0, 3.0):
            check_tiling(geo)
            check_closed(geo)
            check_neighbours(geo.neighbours, positions=pts, height=height, width=width)
    assert seen[0] > 0 and seen[-1] == 0, seen
    assert edges[0] > 0 and edges[-1] == 0, edges  # no inner loop left, no free edge


def stripe_wound(gap, columns=28, rows=12):
    """A stripe wound whose two fronts are ``gap`` apart: the two halves of a box sheet
    slid towards each other (the sheet is compressed near the middle line, not cut)."""
    pts, width, height = box_sheet(columns, rows)
    c = 0.5 * width
    full = 40.0
    x = pts[:, 0]
    keep = np.abs(x - c) >= 0.5 * full
    p = pts[keep].copy()
    shift = 0.5 * (full - gap)
    left = p[:, 0] < c
    p[left, 0] += shift * np.clip((p[left, 0] - (c - 0.5 * full - 20.0)) / 20.0, 0, 1)
    right = ~left
    p[right, 0] -= shift * np.clip(((c + 0.5 * full + 20.0) - p[right, 0]) / 20.0, 0, 1)
    return p, width, height, c


def test_two_fronts_that_meet():
    counts = []
    for gap in (30.0, 16.0, 4.0):
        pts, width, height, c = stripe_wound(gap)
        b = Wound(height=height, width=width, r_offset=7.2)
        geo = geometry(pts, b)
        g = geo.ghosts.points
        counts.append(len(g))
        bias = geo.front_ghosts
        if gap >= 30.0:
            # two fronts: ghosts on both sides of the middle line, in the gap
            assert ((g[:, 0] < c) & (g[:, 0] > c - 0.5 * gap)).sum() > 10
            assert ((g[:, 0] > c) & (g[:, 0] < c + 0.5 * gap)).sum() > 10
            left = (pts[:, 0] < c) & (np.hypot(*bias.T) > 0)
            right = (pts[:, 0] > c) & (np.hypot(*bias.T) > 0)
            assert left.sum() > 5 and right.sum() > 5
            assert (bias[left, 0] > 0.5).all() and (bias[right, 0] < -0.5).all()
            edges = b.free_edges(pts)
            mid = edges.mean(axis=1)
            assert (mid[:, 0] < c).any() and (mid[:, 0] > c).any()
        assert np.isfinite(geo.areas).all() and (geo.areas > 0).all()
        if gap in (30.0, 4.0):
            check_tiling(geo)
            check_closed(geo)
    assert counts[0] > counts[1] >= counts[2] == 0, counts


@pytest.mark.parametrize("move", ["translate", "mirror"])
def test_wound_moves_with_the_sheet(move):
    pts, width, height, c = stripe_wound(30.0)
    b = Wound(height=height, width=width, r_offset=7.2)
    if move == "translate":  # along x and y by a shift, wrapped into the box
        q = pts + np.array([0.3125 * width, 0.25 * height])
        b.wrap(q)
        back = lambda v: v  # noqa: E731
    else:  # x -> width - x
        q = pts * np.array([-1.0, 1.0]) + np.array([width, 0.0])
        b.wrap(q)
        back = lambda v: v * np.array([-1.0, 1.0])  # noqa: E731
    g0, g1 = geometry(pts, b), geometry(q, b)
    np.testing.assert_allclose(g1.areas, g0.areas, rtol=1e-8)
    np.testing.assert_allclose(back(g1.front_ghosts), g0.front_ghosts, atol=1e-7)
    np.testing.assert_array_equal(g1.coordination, g0.coordination)


def test_wound_insert_and_rebuild_agree():
    pts, width, height, _ = disc_wound(12.0)
    a = geometry(pts, Wound(height=height, width=width, r_offset=7.2, tessellation="insert"))
    r = geometry(pts, Wound(height=height, width=width, r_offset=7.2, tessellation="rebuild"))
    np.testing.assert_allclose(a.areas, r.areas, rtol=1e-12)
    assert a.inserted and not r.inserted
    assert pairs(a.neighbours) == pairs(r.neighbours)
    # the scene's default "track" means "insert" for a wound
    assert Wound(height=height, width=width, tessellation="track").tessellation == "insert"


# -- scenes -------------------------------------------------------------------------------------
ISLAND = ["boundary.kind=island", "initial.radius=14", "rules.wall.enabled=false",
          "run.stability_check=off", "output.figure=false"]
WOUND = ["boundary.kind=wound", "initial.columns=28", "initial.rows=12",
         "initial.gap_width=30", "rules.wall.enabled=false", "run.stability_check=off",
         "output.figure=false", "run.adaptive=true"]


@pytest.mark.parametrize("over", [ISLAND, WOUND], ids=["island", "wound"])
def test_short_runs_keep_the_invariants(over):
    sim = Simulation(load_scene("cellsheet:hexanematic", over))
    n0 = len(sim.tissue)
    check_simulation(sim)
    sim.run(30)
    check_simulation(sim)
    assert len(sim.tissue) >= n0
    assert sim.geometry.ghosts.front.all() and len(sim.geometry.ghosts.points) > 0


def test_island_kept_mesh_runs_as_the_fresh_one():
    runs = []
    for tess in ("track", "insert"):
        sim = Simulation(load_scene("cellsheet:hexanematic",
                                    ISLAND + [f"boundary.tessellation={tess}"]))
        sim.run(25)
        runs.append(sim.tissue.position.copy())
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-9)


def test_island_initial_sheet_is_a_disc():
    scene = load_scene("cellsheet:hexanematic", ISLAND)
    sim = Simulation(scene)
    r = np.hypot(*sim.tissue.position.T)
    assert r.max() <= 14.0 + 4 * 0.05 * D * 1.5
    expect = np.pi * 14.0 ** 2 / 6.9
    assert abs(len(r) - expect) < 0.15 * expect
    assert sim.boundary.kind == "island" and np.isinf(sim.boundary.height)


@pytest.mark.parametrize("over, key", [
    (["boundary.kind=island", "initial.radius=10"], "rules.wall"),
    (["boundary.kind=wound", "initial.gap_width=10", "initial.columns=20"], "rules.wall"),
    (["boundary.kind=island", "rules.wall.enabled=false"], "initial.radius"),
    (["boundary.kind=wound", "rules.wall.enabled=false", "initial.columns=20"],
     "initial.gap_radius"),
    (["boundary.kind=wound", "rules.wall.enabled=false", "initial.columns=20",
      "initial.gap_width=5", "initial.gap_radius=5"], "initial.gap_width"),
    (["boundary.kind=wound", "rules.wall.enabled=false", "initial.columns=20",
      "initial.gap_width=500"], "initial.gap_width"),
])
def test_bad_colony_scenes_name_the_key(over, key):
    scene = load_scene("cellsheet:hexanematic", over + ["run.stability_check=off"])
    with pytest.raises(SceneError) as exc:
        Simulation(scene)
    assert exc.value.key == key
    if key.startswith("initial."):
        assert isinstance(exc.value, InitialConditionError)


def test_island_output_is_read_back(tmp_path):
    from cellsheet.analysis import load_snapshot, run_boundary
    from cellsheet.io.hdf5 import RunFile
    from cellsheet.runner import prepare_run

    scene = load_scene("cellsheet:hexanematic", ISLAND + ["run.steps=4", "output.every=2"])
    prepare_run(scene, output=tmp_path / "island.h5", overwrite=True).execute(figure=False)
    with RunFile(tmp_path / "island.h5") as f:
        b = run_boundary(f)
        assert isinstance(b, Island) and b.r_offset == 7.2
        snap = load_snapshot(f, -1)
        assert snap.step == 4
        np.testing.assert_allclose(snap.geometry.areas, snap.area, rtol=1e-12)


@pytest.mark.slow  # three runs through the command line (opt-in: -m slow)
def test_island_resumes_bit_identically(tmp_path, monkeypatch):
    from cellsheet.cli import main
    from cellsheet.io import open_run

    monkeypatch.chdir(tmp_path)
    common = ["--set", "initial.radius=9", "--set", "output.checkpoint_every=5",
              "--set", "run.stability_check=off", "--set", "rules.wall.enabled=false",
              "--set", "boundary.kind=island", "--no-figure", "-q"]
    assert main(["run", "cellsheet:hexanematic", *common, "--steps", "5", "-o", "a.h5"]) == 0
    assert main(["run", "--resume", "a.h5", "--steps", "10", "-q"]) == 0
    assert main(["run", "cellsheet:hexanematic", *common, "--steps", "10", "-o", "b.h5"]) == 0
    with open_run("a.h5") as a, open_run("b.h5") as b:
        fa, fb = a.frame(len(a) - 1), b.frame(len(b) - 1)
        assert fa.step == fb.step == 10
        np.testing.assert_array_equal(fa.position, fb.position)
        assert np.min(fa.position[:, 1]) < 0  # the colony lies about the origin


def test_an_island_movie_frames_the_colony(tmp_path):
    """The island's height is infinite: the movie takes its axes from the colony (no NaN or
    infinite limits, no wall line) and draws every cell once."""
    from cellsheet.movie import write_movie
    from cellsheet.runner import prepare_run

    scene = load_scene("cellsheet:hexanematic", ISLAND + ["run.steps=4", "output.every=2"])
    prepare_run(scene, output=tmp_path / "island.h5", overwrite=True).execute(figure=False)
    movie = write_movie(tmp_path / "island.h5", tmp_path / "island.gif", fps=2)
    assert movie.kind == "gif" and movie.frames == 3 and (tmp_path / "island.gif").stat().st_size


def test_a_cell_across_a_side_of_the_box_is_drawn_at_both_sides():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cellsheet.plotting import add_tessellation

    inside = np.array([[2.0, 1.0], [4.0, 1.0], [4.0, 3.0], [2.0, 3.0]])
    across = np.array([[9.0, 1.0], [11.0, 1.0], [11.0, 3.0], [9.0, 3.0]])  # box [0, 10)
    fig, ax = plt.subplots()
    pc = add_tessellation(ax, [inside, across], [1.0, 2.0], height=20.0, x_period=(0.0, 10.0))
    paths = [p.vertices[:4] for p in pc.get_paths()]
    assert len(paths) == 3 and list(pc.get_array()) == [1.0, 2.0, 2.0]
    np.testing.assert_allclose(paths[2], across - (10.0, 0.0))
    pc2 = add_tessellation(ax, [inside, across], height=20.0, colors=["r", "b"],
                           x_period=(0.0, 10.0))
    assert len(pc2.get_paths()) == 3 and len(pc2.get_facecolors()) == 3
    assert len(add_tessellation(ax, [inside, across], [1.0, 2.0], height=20.0).get_paths()) == 2
    plt.close(fig)


def test_a_wound_movie_shows_the_box_periodic_in_x(tmp_path, monkeypatch):
    """The wound's movie frames its box [x_min, x_min + width) and draws the cells across its
    sides at both sides (before, the sides were ragged)."""
    import cellsheet.plotting as plotting
    from cellsheet.movie import write_movie
    from cellsheet.runner import prepare_run

    scene = load_scene("cellsheet:hexanematic", WOUND + ["run.steps=2", "output.every=2"])
    prepare_run(scene, output=tmp_path / "w.h5", overwrite=True).execute(figure=False)
    seen = []
    real = plotting.add_tessellation

    def spy(ax, *a, **kw):
        seen.append((kw.get("x_period"), ax.get_xlim()))
        return real(ax, *a, **kw)

    monkeypatch.setattr(plotting, "add_tessellation", spy)
    movie = write_movie(tmp_path / "w.h5", tmp_path / "w.gif", fps=2)
    assert movie.frames == 2 and len(seen) == 2
    from cellsheet.io import open_run

    with open_run(tmp_path / "w.h5") as run:
        x0, width = float(run.h5.attrs["x_min"]), float(run.h5.attrs["width"])
    for x_period, xlim in seen:
        assert x_period == (x0, width)
        np.testing.assert_allclose(xlim, (x0, x0 + width))


def _numpy_box_images(pts, x_min, width, height, m):
    """The box's images as the numpy code before ``box_images`` computed them."""
    out, src = [pts], [np.arange(len(pts))]
    lo = np.array([x_min - m, -m])
    hi = np.array([x_min + width + m, height + m])
    for sx in (-1, 0, 1):
        for sy in (-1, 0, 1):
            if sx == 0 and sy == 0:
                continue
            img = pts + np.array([sx * width, sy * height])
            keep = np.flatnonzero(((img >= lo) & (img < hi)).all(axis=1))
            out.append(img[keep])
            src.append(keep)
    return np.concatenate(out), np.concatenate(src)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 60), seed=st.integers(0, 2**31 - 1),
       margin=st.sampled_from([0.0, 3.0, 10.0, 25.0]), rounded=st.booleans())
def test_box_images_are_the_numpy_images(n, seed, margin, rounded):
    """The compiled images of a periodic box (the wound's and the box's meshes) are the rows
    the numpy shifts and masks gave, in their order, to the last bit (points on the band's
    edges included)."""
    from cellsheet.geometry.seam_kernels import box_images

    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-3.0, 33.0, n), rng.uniform(-3.0, 23.0, n)])
    if rounded:
        pts = np.round(pts)
    x_min, width, height = 1.0, 30.0, 20.0
    e1, s1 = _numpy_box_images(pts, x_min, width, height, margin)
    e2, s2 = box_images(np.ascontiguousarray(pts), x_min, width, height, margin)
    assert np.array_equal(s1, s2) and e1.shape == e2.shape
    assert np.array_equal(e1.view(np.int64), e2.view(np.int64))  # bit for bit, signs of 0 too


@pytest.mark.parametrize("kind", ["island", "wound"])
def test_the_viewer_shows_an_island_or_a_wound(tmp_path, kind):
    """The viewer frames an island by its colony (its height is infinite: the axes were NaN)
    and a wound by its box, periodic in x: hovering over a cell names it, also at its image
    one box width away."""
    import matplotlib

    matplotlib.use("Agg")
    from cellsheet.analysis import open_frames
    from cellsheet.runner import prepare_run
    from cellsheet.viewer import RunViewer

    over = ISLAND if kind == "island" else WOUND
    scene = load_scene("cellsheet:hexanematic", over + ["run.steps=2", "output.every=2"])
    prepare_run(scene, output=tmp_path / "r.h5", overwrite=True).execute(figure=False)
    with open_frames(tmp_path / "r.h5") as run:
        v = RunViewer(run, figsize=(6.0, 3.5))
        v.fig.canvas.draw_idle = lambda *a, **k: None
        assert np.isfinite(v.ax.get_xlim()).all() and np.isfinite(v.ax.get_ylim()).all()
        f = run.frame(-1)
        for row in (0, len(f) // 2):
            x, y = f.centroids[row]
            assert v.hover(x, y).startswith(f"cell {int(f.ids[row])},")
            if kind == "wound":
                width = float(run.boundary.width)
                np.testing.assert_allclose(v.ax.get_xlim(), (run.x_min, run.x_min + width))
                assert v.cell_at(x + width, y) == row
        if kind == "island":  # outside every cell: beyond the colony, the wound's gap
            lo = f.position.min(axis=0)
            assert v.cell_at(lo[0] - 30.0, lo[1] - 30.0) is None
        else:
            assert v.cell_at(run.x_min + 0.5 * float(run.boundary.width), 1.0) is None


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 400))
def test_curve_order_depends_on_the_coordinates_alone(seed, n):
    """The colonies' ghost order is a permutation set by the coordinates alone (a shuffled
    input comes out the same), and it follows the curve: most steps are short."""
    from cellsheet.colonies import curve_order
    from cellsheet.geometry.colony_kernels import CURVE_CELL
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, n)
    g = np.column_stack([300 * np.cos(ang), 300 * np.sin(ang)]) + rng.normal(0, 1, (n, 2))
    out = curve_order(g)
    np.testing.assert_array_equal(out, curve_order(g[rng.permutation(n)]))
    assert sorted(map(tuple, out)) == sorted(map(tuple, g))
    if n >= 200:  # round a circle of 300 µm the curve jumps about 10 times (the strip's
        # bands of x, coordinate_order, about 60: twice a band)
        jumps = np.count_nonzero(np.hypot(*np.diff(out, axis=0).T) > 4 * CURVE_CELL)
        assert jumps <= 20
