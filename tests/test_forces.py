"""The velocity equation dv/dt = -α₁v + κm + Σ_j F(r_ij, A_i) (+ wall, see test_wall.py).

The pair force is checked against the *analytic potential*
U(r, A) = U0 exp(-(r/a)²) + U1 H(r-a-r_a)(r-a-r_a)², a = √(A/π), differentiated numerically,
so neither the closed form in pair_force nor its use in PairPotential is trusted.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cellsheet import Boundary, Geometry
from cellsheet_rules.forces import (PairPotential, Propulsion, VelocityDamping, pair_force,
                                   pair_force_numpy)
from cellsheet_rules.kernels import pair_force_sum

from conftest import PROPERTY, lattice, make_sim, min_image, tissue_at

# Deliberately not the defaults (and not 1 or 0.5), so a hard-coded constant shows up.
U0, U1, R_A = 37.0, 3.3, 0.9


def potential(r, area, U0=U0, U1=U1, r_a=R_A):
    a = np.sqrt(area / np.pi)
    s = r - a - r_a
    return U0 * np.exp(-((r / a) ** 2)) + U1 * np.where(s > 0, s, 0.0) ** 2


def minus_dU_dr(r, area, h=1e-5, **kw):
    return -(potential(r + h, area, **kw) - potential(r - h, area, **kw)) / (2 * h)


def pair_params(**kw):
    p = {"U0": U0, "U1": U1, "r_a": R_A}
    p.update(kw)
    return PairPotential.Params(**p)


# -- the radial force ---------------------------------------------------------------------
@pytest.mark.parametrize("area", [2.0, 7.1, 15.0])
@pytest.mark.parametrize("branch", ["repulsive_only", "with_attraction"])
def test_pair_force_is_minus_gradient_of_U(area, branch):
    a = np.sqrt(area / np.pi)
    kink = a + R_A
    if branch == "repulsive_only":  # r < a + r_a: only the Gaussian acts
        r = np.linspace(0.05 * a, kink - 1e-3, 60)
    else:  # r > a + r_a: Gaussian plus harmonic attraction
        r = np.linspace(kink + 1e-3, kink + 4.0, 60)
    got = pair_force(r, np.full_like(r, a), U0, U1, R_A)
    want = minus_dU_dr(r, area)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-8)


def test_pair_force_branches_and_sign_convention():
    area = 7.1
    a = np.sqrt(area / np.pi)
    inside = np.linspace(0.1, a + R_A - 1e-6, 20)
    # below a + r_a the attraction constant has no effect at all
    np.testing.assert_array_equal(pair_force(inside, a, U0, U1, R_A),
                                  pair_force(inside, a, U0, 1000.0, R_A))
    # positive = repulsion for overlapping cells
    assert np.all(pair_force(np.array([0.3 * a, a]), a, U0, U1, R_A) > 0)
    # far beyond a + r_a the harmonic pull wins: negative = attraction
    far = a + R_A + 3.0
    assert pair_force(np.array([far]), a, U0, U1, R_A)[0] < 0
    # exactly 2 U1 (r - a - r_a) of pull on top of the Gaussian push
    r = np.array([a + R_A + 0.7])
    np.testing.assert_allclose(pair_force(r, a, U0, U1, R_A) - pair_force(r, a, U0, 0.0, R_A),
                               -2 * U1 * 0.7, rtol=1e-12)
    # the force is continuous at the onset of attraction (the kink of U)
    k = a + R_A
    lo, hi = pair_force(np.array([k - 1e-9, k + 1e-9]), a, U0, U1, R_A)
    assert abs(lo - hi) < 1e-6


# -- PairPotential on real geometries -----------------------------------------------------
def two_cells(p, q, height=40.0):
    """Two cells alone in a strip tall enough that neither meets the other's periodic image."""
    pts = np.array([p, q], dtype=float)
    b = Boundary(height=height, alpha_radius=6.0, r_offset=4.0, ghost_spacing=2.0)
    return tissue_at(pts), Geometry(pts, b)


@pytest.mark.parametrize("r", [0.8, 1.6])
def test_two_overlapping_cells_are_pushed_apart(r):
    t, geo = two_cells((10.0, 10.0), (10.0 + r, 10.0))
    rule = PairPotential(pair_params())
    F = rule.cellsheet_velocity_drift(t, geo)
    assert list(zip(geo.neighbours.i, geo.neighbours.j)) in ([(0, 1), (1, 0)], [(1, 0), (0, 1)])
    assert F[0, 0] < 0 < F[1, 0], "repulsion must push the cells apart along x"
    np.testing.assert_allclose(F[:, 1], 0.0, atol=1e-12)
    for i in range(2):  # each cell feels the potential of its own area
        np.testing.assert_allclose(abs(F[i, 0]), minus_dU_dr(r, geo.areas[i]), rtol=1e-6)


def test_two_distant_cells_attract():
    r = 5.0
    t, geo = two_cells((10.0, 10.0), (10.0 + r, 10.0))
    rule = PairPotential(pair_params(U0=0.5, U1=4.0))
    F = rule.cellsheet_velocity_drift(t, geo)
    a = np.sqrt(geo.areas / np.pi)
    assert np.all(r > a + R_A), "the set-up must be in the attractive branch"
    assert F[0, 0] > 0 > F[1, 0], "attraction must pull the cells together"
    for i in range(2):
        np.testing.assert_allclose(abs(F[i, 0]),
                                   -minus_dU_dr(r, geo.areas[i], U0=0.5, U1=4.0), rtol=1e-6)


def test_pair_force_across_the_seam_uses_the_minimum_image():
    H = 40.0
    # 1.04 apart through the seam (not collinear: see test_geometry_properties for that case)
    t, geo = two_cells((10.0, 0.4), (10.3, H - 0.6), height=H)
    F = PairPotential(pair_params()).cellsheet_velocity_drift(t, geo)
    sep = np.array([-0.3, 1.0])  # r_0 - r_1, minimum image
    r = np.hypot(*sep)
    row0 = int(np.flatnonzero(geo.neighbours.i == 0)[0])
    np.testing.assert_allclose(geo.neighbours.separation[row0], sep, rtol=1e-12)
    assert F[0, 1] > 0 > F[1, 1], "cells must be pushed apart through the seam, not across the strip"
    for i, s in ((0, sep), (1, -sep)):
        np.testing.assert_allclose(F[i], minus_dU_dr(r, geo.areas[i]) * s / r, rtol=1e-6)


def hand_sum(positions, geo, height, use_area_of="i", h=1e-6):
    """Σ_j -∇_{r_i} U(|r_i - r_j|, A) over geometry.neighbours by 2-D central differences."""
    nb = geo.neighbours
    area = geo.areas[nb.i] if use_area_of == "i" else geo.areas[nb.j]
    sep = min_image(positions[nb.i] - positions[nb.j], height)
    grad = np.zeros_like(sep)
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        up = potential(np.hypot(*(sep + e).T), area)
        dn = potential(np.hypot(*(sep - e).T), area)
        grad[:, k] = (up - dn) / (2 * h)
    out = np.zeros_like(positions)
    np.add.at(out, nb.i, -grad)
    return out


def test_pair_potential_equals_hand_sum_over_neighbours():
    pts, H = lattice(5, 6, jitter=0.12, seed=11)
    geo = Geometry(pts, Boundary(height=H))
    t = tissue_at(pts)
    got = PairPotential(pair_params()).cellsheet_velocity_drift(t, geo)
    want = hand_sum(pts, geo, H)
    scale = np.abs(want).max()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6 * scale)
    # the test discriminates: areas differ, and building U on A_j instead of A_i is visible
    assert np.ptp(geo.areas) > 0.5
    wrong = hand_sum(pts, geo, H, use_area_of="j")
    assert np.abs(wrong - got).max() > 1e-3 * scale


@PROPERTY
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40), e=st.integers(0, 300))
def test_compiled_pair_force_equals_numpy_to_the_last_bit(seed, n, e):
    # includes coincident cells (r = 0), zero and negative areas, and both force branches
    rng = np.random.default_rng(seed)
    i = np.sort(rng.integers(0, n, e))
    sep = rng.normal(0.0, 3.0, (e, 2))
    sep[rng.random(e) < 0.1] = 0.0
    areas = rng.uniform(-1.0, 20.0, n)
    areas[rng.random(n) < 0.1] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        want = pair_force_numpy(i, sep, areas, U0, U1, R_A, n)
        got = pair_force_sum(i, sep, areas, U0, U1, R_A, n)
    np.testing.assert_array_equal(got, want)


def test_one_euler_step_applies_the_pair_force_explicitly():
    sim = make_sim(["euler_maruyama", "pair_potential"], params={"pair_potential": {
        "U0": U0, "U1": U1, "r_a": R_A}}, columns=5, rows=6, jitter=0.1, seed=4)
    t = sim.tissue
    x0 = t.position.copy()
    geo0 = Geometry(x0, sim.boundary)
    expected_dv = hand_sum(x0, geo0, sim.boundary.height)
    sim.step()
    np.testing.assert_array_equal(t.position, x0)  # v(0) = 0: x moves with the old velocity
    np.testing.assert_allclose(t.velocity, sim.dt * expected_dv, rtol=0,
                               atol=1e-6 * sim.dt * np.abs(expected_dv).max())


def test_damping_and_propulsion_in_one_euler_step():
    alpha1, kappa = 0.7, 1.3
    sim = make_sim(["euler_maruyama", "velocity_damping", "propulsion"],
                   params={"velocity_damping": {"alpha1": alpha1}, "propulsion": {"kappa": kappa}},
                   columns=4, rows=4, dt=0.02)
    t = sim.tissue
    rng = np.random.default_rng(5)
    t.velocity[:] = rng.normal(size=t.velocity.shape)
    t.motility[:] = rng.normal(size=t.motility.shape)
    x0, v0, m0 = t.position.copy(), t.velocity.copy(), t.motility.copy()
    sim.step()
    dt = sim.dt
    x1 = x0 + v0 * dt
    x1[:, 1] = np.mod(x1[:, 1], sim.boundary.height)
    np.testing.assert_allclose(t.position, x1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(t.velocity, v0 + dt * (-alpha1 * v0 + kappa * m0), rtol=1e-12)
    np.testing.assert_array_equal(t.motility, m0)


def test_drift_terms_directly():
    t = tissue_at(np.zeros((3, 2)), velocity=[[1, 2], [-3, 0], [0.5, 0.5]],
                  motility=[[2, 0], [0, -1], [1, 1]])
    np.testing.assert_allclose(VelocityDamping(VelocityDamping.Params(alpha1=0.3))
                               .cellsheet_velocity_drift(t), -0.3 * t.velocity)
    np.testing.assert_allclose(Propulsion(Propulsion.Params(kappa=2.5))
                               .cellsheet_velocity_drift(t), 2.5 * t.motility)
    assert Propulsion(Propulsion.Params(kappa=0.0)).cellsheet_velocity_drift(t) is None


def test_equilibrium_area_sets_the_attraction():
    """A_eq: U1 is chosen so the nearest-neighbour force of a hexagonal lattice of that area
    vanishes (and only there: compressed pushes, stretched pulls); with U1 too, or an A_eq
    whose neighbours sit inside a + r_a, it is an error naming the key."""
    from cellsheet.errors import SceneError
    from cellsheet_rules.forces import LATTICE_RATIO, PairPotential

    rule = PairPotential(PairPotential.Params(U0=150.0, r_a=0.4, A_eq=9.0))
    d = lambda A: LATTICE_RATIO * np.sqrt(A / np.pi)
    assert rule.lattice_pair_force(d(9.0), 9.0) == pytest.approx(0.0, abs=1e-9)
    assert rule.lattice_pair_force(d(8.0), 8.0) > 0 > rule.lattice_pair_force(d(10.0), 10.0)
    # the same force as the paper's U1 form with that U1
    plain = PairPotential(PairPotential.Params(U0=150.0, r_a=0.4, U1=rule.U1))
    assert plain.lattice_pair_force(3.1, 11.0) == rule.lattice_pair_force(3.1, 11.0)
    with pytest.raises(SceneError, match="not both"):
        PairPotential(PairPotential.Params(U0=150.0, U1=3.0, A_eq=9.0))
    with pytest.raises(SceneError, match="lower r_a"):
        PairPotential(PairPotential.Params(U0=150.0, r_a=2.0, A_eq=9.0))
