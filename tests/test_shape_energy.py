"""The shape energy (plugins/cellsheet_rules/shape.py) and the periodic box it is checked in.

The force must be minus the gradient of E = Σ_c K_A (A_c − A0)² + K_P (P_c − P0)²: compared
with central differences of E, computed by the real geometry (ghosts, seam images, box
images rebuilt for every perturbed configuration), on random, lattice and seam
configurations of the strip and the box, and on nearly degenerate ones (a square lattice, four
points on every circle, broken by a perturbation of 1e-5 to 1e-2 spacings: Voronoi edges
that short). The box's tessellation is checked against an independent Voronoi diagram of the
tiled plane (scipy/Qhull).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, Voronoi

from cellsheet import Boundary, Geometry, Simulation
from cellsheet.boundary import PeriodicBox
from cellsheet.errors import CellsheetError
from cellsheet.guard import check_step
from cellsheet.initial import hexagonal_sheet, hexagonal_width
from cellsheet.testing.strategies import hexagonal_patches, on_the_seam, random_sheets
from cellsheet_rules.shape import ShapeEnergy

from conftest import PROPERTY, make_scene

AREA = 7.1


def rule(KA=1.0, A0=AREA, KP=7.1, p0=3.8):
    return ShapeEnergy(ShapeEnergy.Params(KA=KA, A0=A0, KP=KP, p0=p0))


def wrapped(pts, boundary):
    out = np.array(pts, dtype=np.float64)
    if isinstance(boundary, PeriodicBox):
        boundary.wrap(out)
    else:
        out[:, 1] = np.mod(out[:, 1], boundary.height)
        out[out[:, 1] >= boundary.height, 1] = 0.0
    return out


def check_gradient(pts, boundary, shape, h, rng, cells=3, directions=2, rtol=1e-4):
    """The force against central differences of E: along ``directions`` random directions of
    all cells at once and along x and y of ``cells`` random cells."""
    geo = Geometry(pts, boundary)
    force = shape.force(geo)

    def E(p):
        return shape.energy(Geometry(wrapped(p, boundary), boundary))

    scale = np.abs(force).max() + shape.params.KP + shape.params.KA * AREA
    moves = [rng.normal(size=pts.shape) for _ in range(directions)]
    moves = [u / np.linalg.norm(u) for u in moves]
    for i in rng.choice(len(pts), size=min(cells, len(pts)), replace=False):
        for a in (0, 1):
            u = np.zeros_like(pts)
            u[i, a] = 1.0
            moves.append(u)
    for u in moves:
        numeric = -(E(pts + h * u) - E(pts - h * u)) / (2.0 * h)
        analytic = float(np.sum(force * u))
        assert abs(numeric - analytic) <= rtol * scale, (numeric, analytic, scale)
    return geo, force


# -- configurations of the box ----------------------------------------------------------------
@st.composite
def box_random(draw):
    """Uniform points in a box at sheet density, at least 0.5 µm apart (minimum image)."""
    n = draw(st.integers(12, 40))
    W = draw(st.floats(12.0, 20.0))
    H = n * AREA / W
    assume(H >= 10.0)
    box = PeriodicBox(height=H, width=W)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pts = []
    for _ in range(80 * n):
        p = rng.uniform(0.0, 1.0, 2) * [W, H]
        if all(np.hypot(*box.minimum_image((p - q)[None])[0]) > 0.5 for q in pts):
            pts.append(p)
        if len(pts) == n:
            break
    assume(len(pts) >= 10)
    return np.array(pts), box


@st.composite
def box_hexagonal(draw):
    """A jittered hexagonal lattice that closes on itself in the box (even columns)."""
    cols = 2 * draw(st.integers(3, 5))
    rows = draw(st.integers(4, 8))
    jitter = draw(st.floats(0.0, 0.3))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    pts, H = hexagonal_sheet(cols, rows, AREA, 0.3, jitter, rng)
    box = PeriodicBox(height=H, width=hexagonal_width(cols, AREA))
    return wrapped(pts, box), box


@st.composite
def box_near_square(draw):
    """A square lattice broken by a tiny perturbation: four nearly cocircular points around
    every Voronoi vertex, Voronoi edges of ~delta spacings. Returns (points, box, delta)."""
    cols = draw(st.integers(4, 7))
    rows = draw(st.integers(4, 7))
    s = float(np.sqrt(AREA))
    delta = 10.0 ** draw(st.floats(-5.0, -2.0))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    c, r = np.meshgrid(np.arange(cols), np.arange(rows), indexing="ij")
    pts = np.column_stack([s * (c.ravel() + 0.5), s * (r.ravel() + 0.5)])
    pts += delta * s * rng.uniform(-1.0, 1.0, pts.shape)
    box = PeriodicBox(height=rows * s, width=cols * s)
    return wrapped(pts, box), box, delta * s


@st.composite
def strip_near_square(draw):
    """The same broken square lattice in the strip: rows across the seam, ghosts around."""
    cols = draw(st.integers(4, 7))
    rows = draw(st.integers(4, 7))
    s = float(np.sqrt(AREA))
    delta = 10.0 ** draw(st.floats(-5.0, -2.0))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    c, r = np.meshgrid(np.arange(cols), np.arange(rows), indexing="ij")
    pts = np.column_stack([2.0 + s * c.ravel(), s * r.ravel()])  # a row on y = 0
    pts += delta * s * rng.uniform(-1.0, 1.0, pts.shape)
    boundary = Boundary(height=rows * s)
    return wrapped(pts, boundary), boundary, delta * s


@st.composite
def strip_configs(draw):
    """Strip sheets with cells whose polygons are made of cells alone: hexagonal patches (a
    row on the seam y = 0), random sheets and sheets with a cell on the seam and its
    neighbour just below y = height."""
    pts, height = draw(st.one_of(hexagonal_patches(max_columns=8, max_rows=7),
                                 random_sheets(min_cells=20, max_cells=50),
                                 on_the_seam(max_cells=50)))
    return np.asarray(pts, dtype=np.float64), Boundary(height=height)


shapes = st.builds(rule, KA=st.floats(0.2, 3.0), A0=st.floats(4.0, 10.0),
                   KP=st.floats(0.5, 10.0), p0=st.floats(3.4, 4.4))


# -- the force is −∇E ------------------------------------------------------------------------
@PROPERTY
@given(st.one_of(box_random(), box_hexagonal()), shapes, st.integers(0, 2**32 - 1))
def test_force_is_minus_gradient_in_the_box(config, shape, seed):
    pts, box = config
    geo, force = check_gradient(pts, box, shape, 1e-6, np.random.default_rng(seed))
    assert shape.counted(geo).all()  # no ghosts: every cell counts
    # E does not change when every cell moves together
    assert np.abs(force.sum(axis=0)).max() <= 1e-8 * (np.abs(force).sum() + 1.0)


@PROPERTY
@given(strip_configs(), shapes, st.integers(0, 2**32 - 1))
def test_force_is_minus_gradient_in_the_strip(config, shape, seed):
    pts, boundary = config
    geo = Geometry(pts, boundary)
    counted = shape.counted(geo)
    assume(counted.any())
    assert not (counted & geo.ghost_contact).any()  # a ghost-bordered cell never counts
    check_gradient(pts, boundary, shape, 1e-6, np.random.default_rng(seed))


@PROPERTY
@given(st.one_of(box_near_square(), strip_near_square()), shapes, st.integers(0, 2**32 - 1))
def test_force_is_minus_gradient_near_degenerate_vertices(config, shape, seed):
    pts, box, delta = config
    # differences much finer than the shortest Voronoi edge (~delta): E is smooth there
    check_gradient(pts, box, shape, 1e-3 * delta, np.random.default_rng(seed), rtol=1e-3)


def test_gradient_check_can_fail():
    """The same comparison rejects a force that is off by a little (a wrong P0 in it)."""
    rng = np.random.default_rng(3)
    pts, H = hexagonal_sheet(6, 6, AREA, 0.3, 0.2, rng)
    box = PeriodicBox(height=H, width=hexagonal_width(6, AREA))
    pts = wrapped(pts, box)
    good = rule(p0=3.9)
    wrong = rule(p0=3.9)
    wrong.force = lambda geo: rule(p0=3.95).force(geo)
    wrong.energy = good.energy
    check_gradient(pts, box, good, 1e-6, np.random.default_rng(0))
    with pytest.raises(AssertionError):
        check_gradient(pts, box, wrong, 1e-6, np.random.default_rng(0))


def test_regular_hexagons_at_their_own_shape_feel_no_force():
    """A perfect hexagonal lattice of cells of area A0 and perimeter P0 = p0 √A0 (p0 of the
    regular hexagon, √(8√3) ≈ 3.722) is a minimum: E = 0, no force; away from it, E > 0."""
    pts, H = hexagonal_sheet(6, 6, AREA, 0.3, 0.0, np.random.default_rng(0))
    box = PeriodicBox(height=H, width=hexagonal_width(6, AREA))
    geo = Geometry(wrapped(pts, box), box)
    hexagon = rule(p0=float(np.sqrt(8.0 * np.sqrt(3.0))))
    assert hexagon.energy(geo) == pytest.approx(0.0, abs=1e-18)
    assert np.abs(hexagon.force(geo)).max() < 1e-9
    assert rule(p0=3.9).energy(geo) > 0.0


# -- the periodic box -------------------------------------------------------------------------
def tiled_voronoi_areas(pts, box):
    """Areas of the cells' polygons in a Voronoi diagram of the 5 x 5 tiled plane (Qhull)."""
    shifts = [(i * box.width, j * box.height) for i in range(-2, 3) for j in range(-2, 3)]
    tiled = np.concatenate([pts + s for s in shifts])
    vor = Voronoi(tiled)
    centre = shifts.index((0.0, 0.0)) * len(pts)
    out = []
    for k in range(len(pts)):
        region = vor.regions[vor.point_region[centre + k]]
        out.append(ConvexHull(vor.vertices[region]).volume)
    return np.array(out)


@PROPERTY
@given(st.one_of(box_random(), box_hexagonal()))
def test_box_tessellation_is_the_periodic_voronoi_diagram(config):
    pts, box = config
    geo = Geometry(pts, box)
    np.testing.assert_allclose(geo.areas, tiled_voronoi_areas(pts, box), rtol=1e-9,
                               atol=1e-9)
    assert geo.areas.sum() == pytest.approx(box.width * box.height, rel=1e-12)
    nb = geo.neighbours
    pairs = set(zip(nb.i.tolist(), nb.j.tolist()))
    assert all((j, i) in pairs for i, j in pairs)
    # each separation is to the image of j that i touches: r_i - r_j up to whole periods
    period = np.array([box.width, box.height])
    turns = (nb.separation - (pts[nb.i] - pts[nb.j])) / period
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)
    np.testing.assert_allclose(nb.separation[np.argsort(nb.i * len(pts) + nb.j)].sum(),
                               0.0, atol=1e-8)
    # the perimeter is the polygon's
    for k in range(0, len(pts), 7):
        poly = geo.polygons[k]
        assert geo.perimeters[k] == pytest.approx(
            np.hypot(*(np.roll(poly, -1, axis=0) - poly).T).sum(), rel=1e-9)
    assert not geo.ghost_contact.any() and not geo.front_ghosts.any()


def test_box_widens_its_image_band_for_long_cells():
    """Four cells in a long box, one of them alone over half of it: its polygon reaches
    beyond the first image band (twice its furthest vertex exceeds the band), and the
    tessellation is still the periodic one."""
    box = PeriodicBox(height=2.0, width=40.0)
    pts = np.array([[0.5, 0.5], [2.5, 1.5], [4.5, 0.7], [25.0, 1.0]])
    geo = Geometry(pts, box)
    first_band = box.MARGIN_SPACINGS * np.sqrt(box.width * box.height / len(pts))
    assert 2.0 * geo.vertices.distance.max() > first_band
    np.testing.assert_allclose(geo.areas, tiled_voronoi_areas(pts, box), rtol=1e-9)


def test_box_wraps_and_the_guard_sees_the_minimum_image():
    box = PeriodicBox(height=10.0, width=8.0, x_min=1.0)
    pts = np.array([[9.0, 10.0], [0.5, -0.25], [4.0, 3.0]])
    box.wrap(pts)
    assert ((pts[:, 0] >= 1.0) & (pts[:, 0] < 9.0)).all()
    assert ((pts[:, 1] >= 0.0) & (pts[:, 1] < 10.0)).all()
    np.testing.assert_allclose(pts, [[1.0, 0.0], [8.5, 9.75], [4.0, 3.0]])

    class T:  # the columns the guard reads
        position = np.array([[1.01, 5.0]])
        velocity = np.zeros((1, 2))
        motility = np.zeros((1, 2))
        ids = np.array([0])

    before = np.array([[8.99, 5.0]])  # 0.02 µm across the x seam
    check_step(T, before, 10.0, np.array([7.1]), 0.5, 1, 0.01, 8.0)
    with pytest.raises(CellsheetError):  # without the box's period it is a jump of 7.98 µm
        check_step(T, before, 10.0, np.array([7.1]), 0.5, 1, 0.01)


BOX_RULES = {"semi_implicit_euler": {}, "velocity_damping": {"alpha1": 10.0},
             "propulsion": {}, "motility_decay": {}, "ou_noise": {"sigma0": 3.0},
             "shape_energy": {"KA": 1.4, "KP": 10.0, "p0": 3.9}}


def box_scene(**kw):
    return make_scene(BOX_RULES, columns=6, rows=6, jitter=0.2, steps=50,
                      boundary={"kind": "periodic_box"}, **kw)


def test_box_run_keeps_cells_in_the_box_and_reproduces():
    sims = []
    for _ in range(2):
        sim = Simulation(box_scene())
        sim.run(60)
        sims.append(sim)
    b = sims[0].boundary
    pos = sims[0].tissue.position
    assert ((pos[:, 0] >= b.x_min) & (pos[:, 0] < b.x_min + b.width)).all()
    assert ((pos[:, 1] >= 0.0) & (pos[:, 1] < b.height)).all()
    assert sims[0].geometry.areas.sum() == pytest.approx(b.width * b.height, rel=1e-12)
    np.testing.assert_array_equal(pos, sims[1].tissue.position)


def test_shape_energy_is_ablated_by_configuration():
    on = Simulation(box_scene())
    off = Simulation(box_scene(params={"shape_energy": {"enabled": False}}))
    assert "shape_energy" in on.rules and "shape_energy" not in off.rules
    on.run(20)
    off.run(20)
    assert not np.array_equal(on.tissue.position, off.tissue.position)


def test_box_with_odd_columns_is_one_clear_error():
    with pytest.raises(CellsheetError, match="even number of columns") as err:
        Simulation(make_scene(BOX_RULES, columns=5, rows=6, boundary={"kind": "periodic_box"}))
    assert err.value.key == "initial.columns"


def test_rigidity_knee_fit_finds_the_hinge():
    """The knee that docs/shape_energy.md reports: the least-squares hinge recovers a known
    one, and the example scene of the study loads and runs."""
    import importlib.util
    from pathlib import Path

    import cellsheet

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("shape_rigidity",
                                                  root / "benchmarks" / "shape_rigidity.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    p0 = np.array([3.5, 3.6, 3.7, 3.75, 3.8, 3.85, 3.9, 4.0, 4.1])
    noise = 0.004 * np.sin(7.0 * p0)
    k, a, s = mod.knee(p0, np.maximum(p0, 3.78) + noise)
    assert abs(k - 3.78) < 0.02 and abs(a - 3.78) < 0.01 and abs(s - 1.0) < 0.05
    k, _, _ = mod.knee(p0, np.maximum(p0, 3.95) + noise)
    assert abs(k - 3.95) < 0.02
    r = mod.run_one(root / "examples" / "shape" / "periodic_box.toml", [], 100, 1)
    assert r["steps"] == 100 and r["cells"] == 100 and 3.5 < r["q"] < 5.0


def test_box_output_reads_back_as_a_box_and_draws_periodic(tmp_path):
    """The output file of a box run stores its width; the analysis rebuilds a PeriodicBox
    whose geometry of the last frame tiles the box; the figure is drawn without error."""
    from cellsheet import FrameWriter
    from cellsheet.analysis.snapshot import load_snapshot, run_boundary
    from cellsheet.io.hdf5 import open_run
    from cellsheet.plotting import simulation_png

    path = tmp_path / "box.h5"
    writer = FrameWriter(path, 10)
    with Simulation(box_scene(), observers=[writer]) as sim:
        sim.run(20)
        simulation_png(sim, tmp_path / "box.png")
        width, height = sim.boundary.width, sim.boundary.height
    run = open_run(path)
    b = run_boundary(run)
    assert isinstance(b, PeriodicBox) and (b.width, b.height) == (width, height)
    snap = load_snapshot(run, -1, b)
    assert snap.geometry.areas.sum() == pytest.approx(width * height, rel=1e-12)
    assert (tmp_path / "box.png").stat().st_size > 0
