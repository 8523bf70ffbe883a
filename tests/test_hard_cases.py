"""Numerical hard cases: every one ends with a finite state whose invariants hold
(``cellsheet.testing.check_simulation`` after every step: finite, ids unique, y in the strip,
cells tile without overlap, are closed and match their half-plane definition, neighbours
symmetric), or stops with a clear ``NumericalInstabilityError`` that names the step, the cell
and the cause. Never a silent wrong answer.

All runs use the reference model (examples/hexanematic.toml, every rule on) on small tissues;
positions other than the hexagonal sheet go through the scene's ``initial.kind = "file"``
path (``cellsheet.testing.simulation``). docs/robustness.md lists every case."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely

import cellsheet
from cellsheet import Boundary, Geometry, NumericalInstabilityError, Rule, hookimpl
from cellsheet.initial import hexagonal_sheet
from cellsheet.testing import (check_closed, check_neighbours, check_simulation, check_tiling,
                               simulation)
from cellsheet_rules.division import Division

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "examples" / "hexanematic.toml"
SMALL = ["initial.columns=6", "initial.rows=6", "output.path=''"]
# every cell is ready to divide at once and most pass the gates
EASY_DIVISION = ["rules.division_timer.initial_max=0.0", "rules.division_timer.mean_cycle=0.2",
                 "rules.area_gate.R_d=1.0", "rules.shape_gate.R0=0.5",
                 "rules.velocity_gate.v_max=100.0"]
D = np.sqrt(2.0 * 7.1 / np.sqrt(3.0))  # spacing of the reference lattice


# Small islands: the reference's stiff repulsion (U0 = 383) and strong motility noise are held
# back by a sheet's neighbours, but push a free edge cell of a few-cell island at tens of
# µm/hr, past the guard's half-radius per step; the islands' geometry is what these tests are
# about, so they let run.adaptive halve those steps
FREED = ["run.adaptive=true"]


def scene(*overrides):
    return cellsheet.load_scene(REFERENCE, [*SMALL, *overrides])


def run_checked(sim, steps: int):
    """``steps`` steps with every invariant checked before the first and after each one."""
    check_simulation(sim)
    for _ in range(steps):
        sim.step()
        check_simulation(sim)
    return sim


def at(positions, height, *overrides, rules=()):
    return simulation(scene(*overrides), (np.asarray(positions, float), float(height)),
                      rules=rules)


def sheet(columns=6, rows=6, jitter=0.05, seed=0, x_start=2.0):
    return hexagonal_sheet(columns, rows, 7.1, x_start, jitter, np.random.default_rng(seed))


def square(columns=6, rows=6, s=np.sqrt(7.1), x_start=2.0, y_off=0.0):
    c, r = np.meshgrid(np.arange(columns), np.arange(rows), indexing="ij")
    return np.column_stack([x_start + s * c.ravel(), s * (r.ravel() + y_off)]), rows * s


# -- lattices: cocircular Delaunay circles ----------------------------------------------------
def test_exact_hexagonal_lattice():
    """jitter 0: every interior Delaunay circle holds 3 cells, but at the free boundary and on
    the seam (a row sits exactly on y = 0) ghosts and images make circles through 4+ points."""
    sim = cellsheet.Simulation(scene("initial.jitter=0.0"))
    assert np.any(sim.tissue.position[:, 1] == 0.0)
    run_checked(sim, 20)


@pytest.mark.parametrize("y_off", [0.0, 0.5])
def test_square_lattice(y_off):
    """Four-fold Voronoi vertices everywhere: the zero-length diagonal contacts are not
    neighbours and no polygon repeats a vertex."""
    pts, H = square(y_off=y_off)
    sim = at(pts, H)
    geo = sim.geometry
    interior = (pts[:, 0] > 4.0) & (pts[:, 0] < pts[:, 0].max() - 3.0)
    assert interior.sum() >= 12
    np.testing.assert_array_equal(geo.coordination[interior], 4)
    np.testing.assert_allclose(geo.areas[interior], 7.1, rtol=1e-12)
    run_checked(sim, 15)


# Regression (found with cellsheet.testing on 624334c, fixed in 45e350c): repeated Voronoi
# vertices were dropped only when the repeat did not involve a cell's first vertex; square
# lattices kept 2-8 polygons with a repeated vertex, some of them self-intersecting spikes.
@pytest.mark.parametrize("columns, rows, s, y_off", [(4, 6, 2.0, 0.0), (5, 6, 2.5, 0.5),
                                                     (6, 6, np.sqrt(7.1), 0.5)],
                         ids=["on_the_seam", "straddling", "sheet_density"])
def test_square_lattice_polygons_repeat_no_vertex(columns, rows, s, y_off):
    pts, H = square(columns, rows, s, 1.0, y_off)
    polys = Geometry(pts, Boundary(height=H)).polygons
    for k in range(len(pts)):
        v = polys[k]
        gap = np.hypot(*(v - np.roll(v, -1, axis=0)).T)
        assert gap.min() > 1e-9, f"cell {k} repeats a vertex"
        assert shapely.Polygon(v).is_valid


@pytest.mark.parametrize("shape", ["column", "row"])
def test_collinear_cells(shape):
    """All cells on one line (no Delaunay triangle among the cells: each is closed by ghosts
    alone at first)."""
    if shape == "column":
        pts, H = np.column_stack([np.full(8, 3.0), D * np.arange(8)]), 8 * D
    else:
        pts, H = np.column_stack([2.0 + D * np.arange(6), np.full(6, 5.0)]), 15.0
    run_checked(at(pts, H), 20)


# -- coincident and nearly coincident cells ---------------------------------------------------
@pytest.mark.parametrize("triangulator", ["triangle", "qhull"])
def test_duplicate_points_stop_with_a_clear_error(triangulator):
    pts, H = sheet()
    pts = np.vstack([pts, pts[14]])  # cell 36 is cell 14 again
    sim = at(pts, H, f"boundary.triangulator='{triangulator}'")
    with pytest.raises(NumericalInstabilityError,
                       match=r"step 0, cell (14|36): cell has no Voronoi region: it coincides "
                             r"with cell (14|36) \(distance 0 µm\)") as err:
        sim.step()
    assert err.value.step == 0 and err.value.cell in (14, 36)


def near_coincident(seed, distance=1e-12):
    pts, H = sheet(5, 5, jitter=0.1, seed=seed)
    rng = np.random.default_rng(seed)
    k = int(rng.integers(len(pts)))
    angle = rng.uniform(0, 2 * np.pi)
    q = pts[k] + distance * np.array([np.cos(angle), np.sin(angle)])
    q[1] = min(max(q[1], 0.0), np.nextafter(H, 0.0))
    return np.vstack([pts, q]), H


# Regression (found with cellsheet.testing on 624334c, fixed here): circumcentres were computed
# relative to a triangle's first corner; for a sliver whose other two corners are 1e-12 µm
# apart the cross product lost ~4 digits, Voronoi vertices moved by ~1e-4 µm, and polygon and
# area disagreed by up to 6e-4 µm² in 27 of 40 of these configurations.
@pytest.mark.parametrize("seed", range(12))
def test_near_coincident_geometry_is_consistent(seed):
    pts, H = near_coincident(seed)
    geo = Geometry(pts, Boundary(height=H))
    check_tiling(geo)
    check_closed(geo)
    check_neighbours(geo.neighbours, positions=pts, height=H)


def test_near_coincident_cells_stay_finite():
    pts, H = near_coincident(3)
    sim = run_checked(at(pts, H), 20)
    assert len(sim.tissue) >= len(pts)


# -- the periodic seam ------------------------------------------------------------------------
def test_cells_on_and_across_the_seam():
    pts, H = sheet(jitter=0.05, seed=2)
    low = np.argsort(pts[:, 1])[:3]
    pts[low[0], 1] = 0.0  # exactly on the seam
    pts[low[1], 1] = np.nextafter(H, 0.0)  # the largest y in the strip
    pts[low[2], 1] = H - 0.2  # a neighbour across the seam of the first
    sim = at(pts, H)
    row = sim.tissue.rows_of(low[:2])
    sim.tissue.velocity[row] = [[0.0, -40.0], [0.0, 40.0]]  # both cross the seam next step
    run_checked(sim, 1)
    y = sim.tissue.position[row, 1]
    assert y[0] > H - 1.0 and y[1] < 1.0, "the two cells wrapped across the seam"
    run_checked(sim, 15)


# -- division next to a neighbour -------------------------------------------------------------
class NextToNeighbour(Division):
    """The placement puts each daughter ``gap`` µm from the mother's nearest other cell."""

    name = "division"

    def __init__(self, params=None, gap=1e-9):
        super().__init__(params)
        self.gap = gap

    @hookimpl
    def cellsheet_division_place(self, sim, tissue, geometry, mothers):
        pos = tissue.position
        out = np.empty((len(mothers), 2))
        for k, m in enumerate(mothers):
            d = pos - pos[m]
            d[:, 1] -= sim.boundary.height * np.round(d[:, 1] / sim.boundary.height)
            r = np.hypot(d[:, 0], d[:, 1])
            r[m] = np.inf
            j = int(np.argmin(r))
            out[k] = pos[j] - self.gap * d[j] / r[j]  # on the segment, gap from j
        return out


def division_sim(placement, *extra):
    sim = cellsheet.Simulation(scene(*EASY_DIVISION, "rules.division.enabled=false", *extra),
                               rules=[placement])
    return sim


def test_builtin_daughter_keeps_half_the_vertex_distance_to_neighbours():
    """The daughter sits half-way to the mother's furthest Voronoi vertex, which is that far
    from two neighbours too: it can never land closer than half that distance to one."""
    seen = []

    class Watch(Rule):
        name = "watch"

        @hookimpl
        def cellsheet_divided(self, sim, tissue, daughters):
            pos = tissue.position
            for d in daughters:
                sep = pos - pos[d]
                sep[:, 1] -= sim.boundary.height * np.round(sep[:, 1] / sim.boundary.height)
                r = np.hypot(sep[:, 0], sep[:, 1])
                r[d] = np.inf
                seen.append(r.min())

    sim = cellsheet.Simulation(scene(*EASY_DIVISION), observers=[Watch()])
    run_checked(sim, 6)
    assert len(seen) > 10
    assert min(seen) > 0.3


def test_daughter_placed_near_a_neighbour_stays_finite():
    """0.2 µm from a neighbour the stiff repulsion throws the pair apart faster than the guard
    allows for such small cells; with adaptive halving the run goes on, finite and sound."""
    sim = division_sim(NextToNeighbour(gap=0.2), "run.adaptive=true")
    n0 = len(sim.tissue)
    run_checked(sim, 10)
    assert len(sim.tissue) > n0


def test_daughter_placed_next_to_a_neighbour_trips_the_guard_clearly():
    """1e-9 µm from a neighbour the two share its Voronoi cell and one of them gets a sliver
    of it (radius ~0.004 µm): the displacement guard, which compares every jump with the
    radius of the smallest cell each cell touches, stops the run at the next step, naming the cell that
    moved."""
    sim = division_sim(NextToNeighbour(gap=1e-9))
    n0 = len(sim.tissue)
    check_simulation(sim)
    with pytest.raises(NumericalInstabilityError,
                       match=r"at step \d+, cell \d+: moved [\d.e-]+ µm in a step of 0\.01 hr, "
                             r"more than [\d.e-]+ µm \(run\.max_step_fraction") as err:
        for _ in range(10):
            sim.step()
            check_simulation(sim)  # every state before the error is sound
    assert len(sim.tissue) > n0
    assert err.value.step == sim.step_index + 1 and err.value.cell is not None


def test_daughter_placed_on_a_neighbour_is_a_clear_error():
    sim = division_sim(NextToNeighbour(gap=0.0))
    n0 = len(sim.tissue)
    with pytest.raises(NumericalInstabilityError,
                       match=r"step 1, cell \d+: cell has no Voronoi region: it coincides with "
                             r"cell \d+ \(distance 0 µm\)") as err:
        sim.run(3)
    assert err.value.step == 1 and err.value.cell is not None
    assert len(sim.tissue) > n0  # the division happened at step 1; its geometry failed


# -- islands and holes: cells must stay closed ------------------------------------------------
def alpha_shape(boundary, points):
    """The alpha shape as a shapely geometry, from ``Boundary.alpha_edges``: the polygons its
    oriented boundary edges enclose (holes kept as holes) and its lone points. A tissue
    face's counter-clockwise exterior runs along the edges in their own orientation (tissue
    on the left); a hole's runs against it."""
    segments, lonely = boundary.alpha_edges(points)
    parts = []
    if len(segments):
        faces = shapely.get_parts(shapely.polygonize(shapely.linestrings(segments)))
        directed = {(tuple(a), tuple(b)) for a, b in segments.tolist()}
        for face in shapely.orient_polygons(faces, exterior_cw=False):
            c = np.asarray(face.exterior.coords)
            if (tuple(c[0]), tuple(c[1])) in directed:
                parts.append(face)
    if len(lonely):
        parts.append(shapely.multipoints(lonely))
    if not parts:
        return shapely.GeometryCollection()
    return shapely.union_all(parts) if len(parts) > 1 else parts[0]


def components(sim):
    shape = alpha_shape(sim.boundary, sim.tissue.position)
    return [g for g in shapely.get_parts(shape) if g.geom_type == "Polygon"]


class Tear(Rule):
    """Pulls the cells that start right of ``x_split`` (and their daughters) along +x."""

    name = "tear"
    columns = {"pulled": ((), np.bool_, False)}

    def __init__(self, x_split, F=50.0):
        super().__init__()
        self.x_split, self.F = x_split, F

    @hookimpl
    def cellsheet_setup(self, tissue):
        tissue["pulled"] = tissue.position[:, 0] > self.x_split

    @hookimpl
    def cellsheet_velocity_drift(self, tissue):
        out = np.zeros((len(tissue), 2))
        out[tissue["pulled"], 0] = self.F
        return out


def test_tissue_that_splits_into_islands():
    """Half the sheet is pulled away (without the pair attraction, which would hold it) until
    the alpha shape falls apart into two islands, each closed by its own ghosts."""
    pts, H = sheet(8, 6)
    sim = at(pts, H, "rules.pair_potential.A_eq=0", "rules.pair_potential.U1=0.0",
             "rules.pair_potential.U0=30.0", *FREED,
             rules=[Tear(x_split=pts[:, 0].mean(), F=80.0)])  # ≈ 50 µm/hr at α₁ = 1.53
    assert len(components(sim)) == 1
    check_simulation(sim)
    for k in range(1, 201):
        sim.step()
        if k % 20 == 0:
            check_simulation(sim)
        if len(components(sim)) == 2:
            break
    assert len(components(sim)) == 2, "the sheet did tear into two islands"
    run_checked(sim, 5)


def test_separate_islands_from_the_start():
    a, H = sheet(3, 6)
    b = a + (30.0, 0.0)
    sim = at(np.vstack([a, b]), H, *FREED)
    assert len(components(sim)) == 2
    run_checked(sim, 15)


def test_hole_in_the_alpha_shape():
    """A 10 µm hole (wider than 2 alpha_radius = 8 µm here) in a sheet: the alpha shape has a
    hole, ghosts close the cells around it and their front bias points into it."""
    pts, H = sheet(14, 12, seed=4)
    centre = np.array([pts[:, 0].mean(), H / 2])
    rim = np.hypot(*(pts - centre).T)
    pts = pts[rim > 5.0]
    sim = at(pts, H, "boundary.alpha_radius=4.0", "boundary.r_offset=2.0",
             "boundary.ghost_spacing=1.0")
    (shape,) = components(sim)
    assert len(shape.interiors) == 1
    hole = shapely.Polygon(shape.interiors[0])
    assert hole.contains(shapely.Point(centre))
    geo = sim.geometry
    ghosts = geo.ghosts.points
    assert shapely.contains_xy(hole, ghosts[:, 0], ghosts[:, 1]).sum() >= 10
    near = np.flatnonzero(np.hypot(*(pts - centre).T) < 6.5)
    to_centre = centre - pts[near]
    assert np.all(np.einsum("ij,ij->i", geo.front_ghosts[near], to_centre) > 0)
    run_checked(sim, 5)


# -- few cells --------------------------------------------------------------------------------
@pytest.mark.parametrize("pts, H", [([[5.0, 7.0]], 15.0),
                                    ([[5.0, 7.0], [7.2, 8.1]], 15.0),
                                    ([[3.0, 1.0], [6.0, 12.5]], 13.4)],
                         ids=["one_cell", "two_cells", "two_cells_across_the_seam"])
def test_one_and_two_cells(pts, H):
    sim = run_checked(at(pts, H), 40)
    assert len(sim.tissue) >= len(pts)


# -- the wall ---------------------------------------------------------------------------------
def test_cell_pressed_into_the_wall():
    """A cell exactly on the wall (x = x_min), thrown into it at 20 µm/hr, with the rest of a
    sheet behind it: the wall force turns it round and the tessellation stays closed."""
    pts, H = sheet(4, 6)
    pts = np.vstack([pts, [0.0, 0.5 * D]])
    sim = at(pts, H)
    k = sim.tissue.rows_of(len(pts) - 1)[0]
    sim.tissue.velocity[k] = (-20.0, 0.0)
    xs, vx = [], []
    check_simulation(sim)
    for _ in range(60):
        sim.step()
        check_simulation(sim)
        cell = sim.tissue.cells[len(pts) - 1]
        xs.append(cell.position[0])
        vx.append(cell.velocity[0])
    assert min(xs) < 0.0, "the cell went behind the wall line"
    assert min(xs) > -2.0 and xs[-1] > 2.0, "the wall pushed it back out"
    assert max(vx) > 20.0, "the wall force turned it round"


# -- stiff repulsion and the displacement guard -----------------------------------------------
STIFF = ["rules.pair_potential.U0=100000.0", "run.dt=0.01"]  # past semi_implicit_euler's limit


def test_stiff_repulsion_trips_the_guard_clearly():
    sim = cellsheet.Simulation(scene(*STIFF))
    with pytest.raises(NumericalInstabilityError,
                       match=r"numerical instability at step \d+, cell \d+: moved [\d.]+ µm in a "
                             r"step of 0\.01 hr, more than [\d.]+ µm \(run\.max_step_fraction "
                             r"x the radius of the smallest cell it touches\); reduce run\.dt "
                             r"or set run\.adaptive = true") as err:
        sim.run(200)
    assert err.value.step == sim.step_index + 1
    assert err.value.cell in set(sim.tissue.ids.tolist())
    assert np.isfinite(sim.tissue.position).all()


def test_stiff_repulsion_with_adaptive_halving_finishes():
    sim = cellsheet.Simulation(scene(*STIFF, "run.adaptive=true"))
    sim.run(200)
    assert sim.step_index == 200
    assert sim.substeps_taken > 0
    check_simulation(sim)


class Blowup(Rule):
    """An infinite velocity drift for the cell with id ``cell``."""

    name = "blowup"

    def __init__(self, cell):
        super().__init__()
        self.cell = cell

    @hookimpl
    def cellsheet_velocity_drift(self, tissue):
        out = np.zeros((len(tissue), 2))
        out[tissue.ids == self.cell, 0] = np.inf
        return out


def test_non_finite_state_stops_clearly():
    sim = cellsheet.Simulation(scene(), rules=[Blowup(cell=7)])
    with pytest.raises(NumericalInstabilityError,
                       # semi_implicit_euler moves x with the new v: x is the first to go
                       match=r"^numerical instability at step 1, cell 7: position became "
                             r"non-finite; rule 'blowup' \(class test_hard_cases\.Blowup\) "
                             r"returned \[inf, 0\.0\] for it from cellsheet_velocity_drift$"
                       ) as err:
        sim.step()
    assert (err.value.step, err.value.cell) == (1, 7)


def test_adaptive_halving_does_not_hide_a_non_finite_state():
    sim = cellsheet.Simulation(scene("run.adaptive=true", "run.max_halvings=3"),
                               rules=[Blowup(cell=7)])
    with pytest.raises(NumericalInstabilityError, match="step 1, cell 7: position became non-finite; run.adaptive halved"):
        sim.step()
    assert sim.substeps_taken == 3


# -- long -------------------------------------------------------------------------------------
@pytest.mark.slow
def test_hundred_thousand_steps_on_a_tiny_tissue():
    """10^5 steps (1000 hr) of 3 x 4 cells without division: the sheet spreads into sparse
    cells and lone points; invariants every 1000 steps."""

    class Every(Rule):
        name = "every_1000"
        every = 1000

        @hookimpl
        def cellsheet_observe(self, sim):
            check_simulation(sim)

    s = cellsheet.load_scene(REFERENCE, ["initial.columns=3", "initial.rows=4",
                                         "output.path=''", "rules.division.enabled=false",
                                         "rules.division_timer.enabled=false",
                                         "rules.area_gate.enabled=false",
                                         "rules.velocity_gate.enabled=false",
                                         "rules.shape_gate.enabled=false"])
    sim = cellsheet.Simulation(s, observers=[Every()])
    sim.run(100_000)
    assert sim.step_index == 100_000
    check_simulation(sim)


def test_robustness_doc_names_existing_tests():
    """Every `file::test` docs/robustness.md cites is a test function in that file."""
    import ast
    import re

    doc = (ROOT / "docs" / "robustness.md").read_text(encoding="utf-8")
    cited = set(re.findall(r"`(test_\w+\.py)::(test_\w+)(?:\[[^\]]*\])?`", doc))
    assert len(cited) > 60
    for fname, test in sorted(cited):
        tree = ast.parse((ROOT / "tests" / fname).read_text(encoding="utf-8"))
        names = {node.name for node in ast.walk(tree) if isinstance(node, ast.FunctionDef)}
        assert test in names, f"docs/robustness.md cites {fname}::{test}, which does not exist"
