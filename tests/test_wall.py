"""The wall at x = x_min: U = k (x₀ - x)² for x ≤ x₀ (x from the wall), so F = 2k(x₀ - x) along
+x there and 0 beyond; motility damping m_x ← m_x (1 - e^{-|x|}) for x ≤ x₀ only."""

from __future__ import annotations

import numpy as np
import pytest

from cellsheet_rules.forces import Wall

from conftest import fake_sim, make_sim, tissue_at

K, X0 = 37.0, 2.5
X_MIN = 1.75  # the wall is not at the origin: x must be measured from it


def wall(**kw):
    p = {"k": K, "x0": X0}
    p.update(kw)
    return Wall(Wall.Params(**p))


def U(x):
    return K * np.where(x <= X0, X0 - x, 0.0) ** 2


def test_wall_force_is_minus_gradient_of_harmonic_wall():
    x = np.concatenate([np.linspace(-1.0, X0 - 1e-3, 25), np.linspace(X0 + 1e-3, 9.0, 25)])
    t = tissue_at(np.column_stack([X_MIN + x, np.linspace(0.0, 19.0, len(x))]))
    F = wall().cellsheet_velocity_drift(fake_sim(x_min=X_MIN), t)
    h = 1e-6
    np.testing.assert_allclose(F[:, 0], -(U(x + h) - U(x - h)) / (2 * h), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(F[:, 0], np.where(x <= X0, 2 * K * (X0 - x), 0.0), rtol=1e-12)
    np.testing.assert_array_equal(F[:, 1], 0.0)
    assert np.all(F[x < X0, 0] > 0), "the wall pushes cells away from it (+x)"
    np.testing.assert_array_equal(F[x > X0, 0], 0.0)


def test_wall_force_at_and_around_x0():
    x = np.array([X0 - 1e-9, X0, X0 + 1e-9])
    t = tissue_at(np.column_stack([X_MIN + x, [1.0, 2.0, 3.0]]))
    F = wall().cellsheet_velocity_drift(fake_sim(x_min=X_MIN), t)
    np.testing.assert_allclose(F[:, 0], [2 * K * 1e-9, 0.0, 0.0], atol=1e-12)  # continuous


def test_motility_damping_only_near_the_wall():
    x = np.array([-0.6, 0.0, 0.3, 1.0, X0, X0 + 1e-6, 3.0, 7.0])
    m = np.column_stack([np.linspace(-2.0, 3.0, len(x)), np.linspace(1.0, -1.0, len(x))])
    t = tissue_at(np.column_stack([X_MIN + x, np.arange(len(x), dtype=float)]), motility=m)
    wall().cellsheet_constrain(fake_sim(x_min=X_MIN), t, 0.01)
    near = x <= X0
    want_x = np.where(near, m[:, 0] * (1 - np.exp(-np.abs(x))), m[:, 0])
    np.testing.assert_allclose(t.motility[:, 0], want_x, rtol=1e-14)
    np.testing.assert_array_equal(t.motility[:, 1], m[:, 1])  # m_y is never damped
    np.testing.assert_array_equal(t.motility[~near, 0], m[~near, 0])
    assert t.motility[1, 0] == 0.0  # at the wall itself the x motility is killed


def test_motility_damping_on_other_steps_is_the_same_rate():
    """On a step of k · run.dt the factor is the paper's per-step factor to the power k, so
    two half steps damp as much as one whole step."""
    x = np.array([0.2, 1.0, 1.7])
    m = np.column_stack([[1.0, -2.0, 0.5], [1.0, 1.0, 1.0]])
    whole = tissue_at(np.column_stack([X_MIN + x, [1.0, 2.0, 3.0]]), motility=m)
    halves = tissue_at(np.column_stack([X_MIN + x, [1.0, 2.0, 3.0]]), motility=m)
    wall().cellsheet_constrain(fake_sim(x_min=X_MIN, dt=0.01), whole, 0.01)
    for _ in range(2):
        wall().cellsheet_constrain(fake_sim(x_min=X_MIN, dt=0.01), halves, 0.005)
    np.testing.assert_allclose(halves.motility, whole.motility, rtol=1e-13)
    assert not np.allclose(whole.motility[:, 0], m[:, 0])  # it did damp


def test_motility_damping_can_be_switched_off():
    m = np.array([[1.0, 2.0], [3.0, 4.0]])
    t = tissue_at([[X_MIN + 0.5, 1.0], [X_MIN + 1.0, 2.0]], motility=m)
    wall(damp_motility=False).cellsheet_constrain(fake_sim(x_min=X_MIN), t, 0.01)
    np.testing.assert_array_equal(t.motility, m)


def test_wall_in_a_simulation_step():
    """Force read at the start of the step; damping applied to the new state (constrain)."""
    sim = make_sim(["euler_maruyama", "wall"], params={"wall": {"k": K, "x0": X0}},
                   columns=4, rows=4, jitter=0.0, domain={"x_min": X_MIN},
                   initial={"x_start": 0.8})
    t = sim.tissue
    rng = np.random.default_rng(2)
    t.velocity[:] = rng.normal(0.0, 1.0, t.velocity.shape)
    t.motility[:] = rng.normal(0.0, 1.0, t.motility.shape)
    x0, v0, m0 = t.position.copy(), t.velocity.copy(), t.motility.copy()
    rel0 = x0[:, 0] - X_MIN
    assert (rel0 <= X0).any() and (rel0 > X0).any()
    sim.step()
    dt = sim.dt
    np.testing.assert_allclose(t.position[:, 0], x0[:, 0] + v0[:, 0] * dt, rtol=1e-14)
    F = np.where(rel0 <= X0, 2 * K * (X0 - rel0), 0.0)
    np.testing.assert_allclose(t.velocity[:, 0], v0[:, 0] + dt * F, rtol=1e-13)
    np.testing.assert_allclose(t.velocity[:, 1], v0[:, 1], rtol=1e-14)
    rel1 = t.position[:, 0] - X_MIN
    want = np.where(rel1 <= X0, m0[:, 0] * (1 - np.exp(-np.abs(rel1))), m0[:, 0])
    np.testing.assert_allclose(t.motility[:, 0], want, rtol=1e-13)
    np.testing.assert_array_equal(t.motility[:, 1], m0[:, 1])


@pytest.mark.parametrize("with_wall", [True, False])
def test_wall_keeps_a_pushed_sheet_in_front_of_it(with_wall):
    """Integration: a sheet driven into the wall is stopped near it; without the wall rule the
    same sheet crosses x_min (the control that shows the check can fail)."""
    rules = ["euler_maruyama", "velocity_damping", "pair_potential"] + (["wall"] if with_wall
                                                                        else [])
    sim = make_sim(rules, params={"wall": {"k": 100.0, "x0": 2.0}} if with_wall else None,
                   columns=4, rows=6)
    sim.tissue.velocity[:] = (-8.0, 0.0)
    sim.run(150)
    assert np.all(np.isfinite(sim.tissue.position))
    if with_wall:
        assert sim.tissue.position[:, 0].min() > 0.0
    else:
        assert sim.tissue.position[:, 0].min() < -2.0
