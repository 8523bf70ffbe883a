"""The baseline of benchmarks/ is honest: on the same configuration and the same ghosts it
gives cellsheet's areas, neighbours, centroids, furthest vertices, front-ghost bias and
drifts; with its own (shapely) ghosts every cell is closed and the bulk is the same."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import cellsheet

ROOT = Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


baseline = _load("baseline_scipy_shapely")


def reference(columns=8, rows=8, steps=5):
    scene = cellsheet.load_scene(ROOT / "examples" / "hexanematic.toml",
                                 [f"initial.columns={columns}", f"initial.rows={rows}",
                                  "output.path=''", "initial.jitter=0.15"])
    sim = cellsheet.Simulation(scene)
    sim.run(steps)
    return sim


def summed(sim, hook, geo):
    out = getattr(sim.pm.hook, hook)(sim=sim, tissue=sim.tissue, geometry=geo)
    return sum(o for o in out if o is not None)


def edges(i, j, sep):
    order = np.lexsort((sep[:, 1], sep[:, 0], j, i))
    return i[order], j[order], sep[order]


@pytest.mark.parametrize("steps", [0, 5])
def test_same_ghosts_same_tessellation_and_drifts(steps):
    sim = reference(steps=steps)
    geo = sim.geometry
    g = geo.ghosts
    x = sim.tissue.position
    tess = baseline.tessellate(x, sim.boundary.height, g.points, g.front, sim.boundary.margin)
    np.testing.assert_allclose(tess.areas, geo.areas, rtol=0, atol=1e-8)
    np.testing.assert_allclose(tess.centroids, geo.centroids, rtol=0, atol=1e-8)
    np.testing.assert_allclose(tess.far_distance, geo.vertices.distance, rtol=0, atol=1e-8)
    np.testing.assert_allclose(tess.front, geo.front_ghosts, rtol=0, atol=1e-8)
    nb = geo.neighbours
    mine, theirs = edges(tess.i, tess.j, tess.separation), edges(nb.i, nb.j, nb.separation)
    np.testing.assert_array_equal(mine[0], theirs[0])
    np.testing.assert_array_equal(mine[1], theirs[1])
    np.testing.assert_allclose(mine[2], theirs[2], rtol=0, atol=1e-10)

    base = baseline.BaselineSim.from_simulation(sim)
    dv, dm = base.drifts(tess)
    np.testing.assert_allclose(dv, summed(sim, "cellsheet_velocity_drift", geo), rtol=1e-9,
                               atol=1e-8)
    np.testing.assert_allclose(dm, summed(sim, "cellsheet_motility_drift", geo), rtol=1e-9,
                               atol=1e-8)
    assert np.abs(dv).max() > 1.0 and np.abs(dm).max() > 0.1  # the drifts are not trivial


def test_own_ghosts_close_every_cell_and_keep_the_bulk():
    sim = reference(columns=16, rows=8, steps=3)
    base = baseline.BaselineSim.from_simulation(sim)
    tess = base.tessellation()  # raises on an open cell
    x = sim.tissue.position[:, 0]
    bulk = (x > x.min() + 12.0) & (x < x.max() - 12.0)
    assert bulk.sum() >= 30
    np.testing.assert_allclose(tess.areas[bulk], sim.geometry.areas[bulk], rtol=0, atol=1e-8)
    # boundary cells are closed by ghosts on the same offset curve: similar, not equal, areas
    assert abs(tess.areas.sum() / sim.geometry.areas.sum() - 1.0) < 0.05


def test_baseline_steps_like_cellsheet_in_the_bulk():
    """One step from the same state and random stream: the bulk, which sees no ghost, moves
    to the same positions and velocities."""
    sim = reference(columns=20, rows=8, steps=3)
    base = baseline.BaselineSim.from_simulation(sim, rng=np.random.default_rng(0))
    base.rng.bit_generator.state = sim.rng.bit_generator.state
    x0 = sim.tissue.position[:, 0].copy()
    sim.step()
    base.step()
    n = min(len(base.x), len(sim.tissue))
    bulk = np.flatnonzero((x0 > x0.min() + 16.0) & (x0 < x0.max() - 16.0))
    bulk = bulk[bulk < n]
    assert len(bulk) >= 20
    np.testing.assert_allclose(base.x[bulk], sim.tissue.position[bulk], rtol=0, atol=1e-10)
    np.testing.assert_allclose(base.v[bulk], sim.tissue.velocity[bulk], rtol=0, atol=1e-8)
