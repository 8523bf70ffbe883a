"""Reproducibility (one SeedSequence per run) and the symmetries of a noise-free run.

The hexagonal sheet of cellsheet.initial has rows along y: column c sits at
y = (r + c/2 mod 1) d, with L_y = rows * d. The mirror y -> L_y - y (mod L_y) maps row r of an
even column to row rows - r and of an odd column to row rows - 1 - r, so with jitter = 0 the
lattice is its own mirror image (and also invariant under y -> y + d). Every term of the
model without noise is equivariant under both, so with zero initial velocity and motility
the state must stay symmetric, up to round-off, for as long as the run lasts.
"""

from __future__ import annotations

import numpy as np
import pytest

from cellsheet import Boundary, Geometry

from conftest import (DIVISION, DYNAMICS, FULL, NOISE, lattice, make_sim, match_points, min_image,
                      mirror, mirror_symmetric_sheet)

SEEDED = dict(columns=6, rows=6, params={
    "division_timer": {"initial_max": 0.0, "mean_cycle": 0.3}, "area_gate": {"R_d": 0.5}})


def snapshot_after(steps, rules=FULL, **kw):
    sim = make_sim(rules, **{**SEEDED, **kw})
    sim.run(steps)
    return sim, sim.tissue.snapshot()


def assert_same_state(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)  # bit-identical (NaN == NaN)


# -- seeds ----------------------------------------------------------------------------------
def test_same_seed_gives_identical_arrays():
    sa, a = snapshot_after(25, seed=7)
    sb, b = snapshot_after(25, seed=7)
    assert len(a["id"]) > 36, "the run must include divisions (they draw from the stream)"
    assert_same_state(a, b)
    assert sa.rng.bit_generator.state == sb.rng.bit_generator.state


def test_different_seeds_differ():
    _, a = snapshot_after(10, seed=7)
    _, b = snapshot_after(10, seed=8)
    n = min(len(a["id"]), len(b["id"]))
    assert np.abs(a["position"][:n] - b["position"][:n]).max() > 1e-3
    assert np.abs(a["eta"][:n] - b["eta"][:n]).max() > 1e-3


def test_seed_argument_overrides_the_scene_seed():
    _, a = snapshot_after(10, seed=7)
    sim = make_sim(FULL, **{**SEEDED, "seed": 123}, sim_seed=7)
    sim.run(10)
    assert_same_state(a, sim.tissue.snapshot())


def test_initial_condition_does_not_depend_on_the_rules():
    """The first child of the SeedSequence draws the jittered sheet, the second the dynamics."""
    a = make_sim(FULL, columns=6, rows=6, seed=4)
    b = make_sim(["euler_maruyama"], columns=6, rows=6, seed=4)
    c = make_sim(["euler_maruyama"], columns=6, rows=6, seed=5)
    np.testing.assert_array_equal(a.tissue.position, b.tissue.position)
    assert not np.allclose(a.tissue.position, c.tissue.position)


def test_resume_from_a_state_dict_is_bit_identical():
    _, whole = snapshot_after(20, seed=3)
    first = make_sim(FULL, **{**SEEDED, "seed": 3})
    first.run(8)
    state = first.state_dict()
    second = make_sim(FULL, **{**SEEDED, "seed": 3})
    second.load_state(state)
    second.run(12)
    assert second.step_index == 20
    assert_same_state(whole, second.tissue.snapshot())


# -- symmetries without noise -----------------------------------------------------------------
def test_the_perfect_lattice_is_its_own_mirror_image_and_row_shift():
    pts, H = lattice(8, 8, jitter=0.0)
    match_points(mirror(pts, H), pts, H, tol=1e-12)
    d = H / 8
    shifted = pts.copy()
    shifted[:, 1] = np.mod(shifted[:, 1] + d, H)
    match_points(shifted, pts, H, tol=1e-12)


def test_interior_geometry_is_mirror_equivariant():
    """Voronoi areas and neighbour counts of cells no ghost can reach map onto their mirror
    cells (a random mirror-symmetric configuration: no lattice coincidences)."""
    sym, H = mirror_symmetric_sheet(9, jitter=0.1)
    np.random.default_rng(9).shuffle(sym)
    geo = Geometry(sym, Boundary(height=H))
    perm = match_points(mirror(sym, H), sym, H, tol=1e-12)  # mirror(sym[i]) = sym[perm[i]]
    g = geo.ghosts.points
    dmin = np.hypot(*min_image(sym[:, None] - g[None], H).transpose(2, 0, 1)).min(axis=1)
    inner = dmin > 2.0 * geo.vertices.distance + 1e-6
    inner &= inner[perm]
    assert inner.sum() >= 10
    np.testing.assert_allclose(geo.areas[perm][inner], geo.areas[inner], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(geo.coordination[perm][inner], geo.coordination[inner])


def noise_free_lattice_run(steps, **kw):
    sim = make_sim(DYNAMICS, **(kw or dict(columns=8, rows=8, jitter=0.0)))
    assert not set(NOISE + DIVISION) & set(sim.rules)
    start = sim.tissue.position.copy()
    sim.run(steps)
    return sim, start


def symmetry_error(sim, start, kind):
    """Largest violation of x_{perm[i]} = S(x_i) (and the same for v and m)."""
    H = sim.boundary.height
    t = sim.tissue
    if kind == "mirror":
        image = mirror(start, H)
        flip = np.array([1.0, -1.0])
    else:  # shift by one row
        image = start.copy()
        image[:, 1] = np.mod(image[:, 1] + H / 8, H)
        flip = np.array([1.0, 1.0])
    perm = match_points(image, start, H, tol=1e-12)  # no division: rows are stable here
    p = t.position
    sp = mirror(p, H) if kind == "mirror" else np.column_stack([p[:, 0], p[:, 1] + H / 8])
    err = [np.abs(min_image(p[perm] - sp, H)).max(),
           np.abs(t.velocity[perm] - flip * t.velocity).max(),
           np.abs(t.motility[perm] - flip * t.motility).max()]
    return max(err)


def test_noise_free_run_moves():
    """The run is not trivially static (so symmetry would mean something)."""
    sim, start = noise_free_lattice_run(40)
    assert np.abs(sim.tissue.position - start).max() > 0.05
    assert np.abs(sim.tissue.motility).max() > 0.05


# Regression (found on 422dfa4, fixed in d562b1c): the ghost set was not mirror/translation
# symmetric (sampling anchored at an arbitrary ring vertex, GEOS' orientation-dependent buffer
# simplification), so the boundary cells broke the symmetry: error 0.27 after 40 steps.
@pytest.mark.parametrize("kind", ["mirror", "row_shift"])
def test_noise_free_lattice_stays_symmetric(kind):
    sim, start = noise_free_lattice_run(40)
    assert symmetry_error(sim, start, kind) < 1e-9


# Regression (found on d562b1c, fixed in 4425bab): the corner-arc round-off (see
# test_mirror_symmetric_configuration_has_mirror_symmetric_geometry) broke the symmetry of
# these runs within 3 steps; velocities differed by 0.8 µm/hr after 20.
@pytest.mark.parametrize("seed", [3, 4])
def test_noise_free_mirror_symmetric_sheet_stays_symmetric(seed, tmp_path):
    """A random (jittered) sheet made mirror symmetric has no lattice coincidences; the
    noise-free dynamics must keep it symmetric."""
    pts, H = mirror_symmetric_sheet(seed)
    np.save(tmp_path / "sym.npy", pts)
    sim, start = noise_free_lattice_run(
        30, initial={"kind": "file", "file": str(tmp_path / "sym.npy")}, domain={"height": H})
    assert np.abs(sim.tissue.velocity).max() > 0.1
    assert symmetry_error(sim, start, "mirror") < 1e-9
