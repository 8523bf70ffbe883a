"""Division: timer, area / velocity / shape gates, long-axis placement, what daughters inherit.

Set-ups use only the integrator and the division rules (no drift), so between the start of a
step and the division the state is known exactly: x' = x + v dt, v' = v, m' = m.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from cellsheet import Geometry, hookimpl
from cellsheet.hooks import available_rules
from cellsheet_rules.division import AreaGate, ShapeGate, VelocityGate

from conftest import make_sim, tissue_at

DIV = ["euler_maruyama", "division", "division_timer"]


def ready_sim(gates=(), params=None, **kw):
    """Every cell's timer has run out at the first step (initial_max = 0)."""
    p = {"division_timer": {"initial_max": 0.0, "mean_cycle": 4.0}}
    p.update(params or {})
    return make_sim(DIV + list(gates), params=p, columns=5, rows=6, jitter=0.1, **kw)


def mothers_of_new_cells(sim, n0):
    """Rows (before the division) of the cells that got a daughter, from the parent column."""
    t = sim.tissue
    parents = t["parent"][n0:]
    return np.sort(t.rows_of(parents)), parents


def test_placement_inheritance_ids_and_timers():
    sim = ready_sim(seed=5)
    t = sim.tissue
    n = len(t)
    rng = np.random.default_rng(0)
    t.velocity[:] = rng.normal(0.0, 0.5, (n, 2))
    t.motility[:] = rng.normal(0.0, 1.0, (n, 2))
    x0, v0 = t.position.copy(), t.velocity.copy()
    ids0 = t.ids.copy()
    H = sim.boundary.height

    # the state at division time, and its Voronoi geometry
    x1 = x0 + v0 * sim.dt
    sim.boundary.wrap(x1)
    far = Geometry(x1, sim.boundary).vertices.point
    expected_daughters = 0.5 * (x1 + far)
    sim.boundary.wrap(expected_daughters)

    sim.step()
    assert len(t) == 2 * n, "every ready cell divides when the timer is the only gate"
    mothers = t.rows_of(t["parent"][n:])
    np.testing.assert_array_equal(mothers, np.arange(n))  # daughters appended in mother order
    # mothers stay where they are; daughters sit midway to the furthest Voronoi vertex
    np.testing.assert_allclose(t.position[:n], x1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(t.position[n:], expected_daughters, rtol=0, atol=1e-9)
    # ... which is inside the mother's Voronoi cell and on its long axis
    d_far = np.hypot(*(far - x1).T)
    sep = t.position[n:] - x1
    sep[:, 1] -= H * np.round(sep[:, 1] / H)
    np.testing.assert_allclose(np.hypot(*sep.T), 0.5 * d_far, rtol=1e-9)

    # velocity halved on both: total momentum kept; motility reset on both
    np.testing.assert_allclose(t.velocity[:n], 0.5 * v0, rtol=1e-15)
    np.testing.assert_allclose(t.velocity[n:], 0.5 * v0, rtol=1e-15)
    np.testing.assert_allclose(t.velocity.sum(axis=0), v0.sum(axis=0), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(t.motility, 0.0)

    # ids: mothers keep theirs, daughters get new, never used ones; parent links set
    np.testing.assert_array_equal(t.ids[:n], ids0)
    assert len(np.unique(t.ids)) == 2 * n
    assert set(t.ids[n:].tolist()).isdisjoint(ids0.tolist())
    np.testing.assert_array_equal(t.ids[n:], np.arange(n, 2 * n))
    np.testing.assert_array_equal(t["parent"][n:], ids0)
    np.testing.assert_array_equal(t["parent"][:n], -1)
    np.testing.assert_allclose(t["birth_time"][n:], sim.time)
    np.testing.assert_array_equal(t["birth_time"][:n], 0.0)
    assert t.next_id == 2 * n

    # each of the two cells draws a new t_div = t + Exp(mean_cycle) > t
    assert np.all(t["t_div"] > sim.time)
    assert not np.any(t["t_div"][:n] == t["t_div"][n:]), "mother and daughter draw independently"
    assert np.all(np.isfinite(t["t_div"]))


def test_timer_gate_and_waiting_for_a_gate():
    sim = ready_sim(gates=["velocity_gate"], params={"velocity_gate": {"v_max": 1.0}})
    t = sim.tissue
    n = len(t)
    t["t_div"][:] = 50.0
    ready = np.zeros(n, bool)
    ready[[1, 4, 7, 20]] = True
    t["t_div"][ready] = 0.005  # before the first step's time 0.01
    fast = np.zeros(n, bool)
    fast[7] = True
    t.velocity[fast] = (2.0, 0.0)  # ready but blocked by the velocity gate
    sim.step()
    got, _ = mothers_of_new_cells(sim, n)
    np.testing.assert_array_equal(got, np.flatnonzero(ready & ~fast))
    # cell 7 is still ready; it divides at the first step the gate lets it
    assert t["t_div"][7] <= sim.time
    t.velocity[7] = (0.1, 0.0)
    n1 = len(t)
    sim.step()
    assert len(t) == n1 + 1
    assert t["parent"][-1] == t.ids[7]


def test_area_gate_blocks_small_cells():
    sim = ready_sim(gates=["area_gate"], seed=2)
    areas = sim.geometry.areas.copy()  # no motion: the geometry at division time
    R_d = float(np.sqrt(np.median(areas)))
    sim.rules["area_gate"].params = AreaGate.Params(R_d=R_d)
    n = len(sim.tissue)
    sim.step()
    got, _ = mothers_of_new_cells(sim, n)
    want = np.flatnonzero(areas > R_d**2)
    assert 0 < len(want) < n
    np.testing.assert_array_equal(got, want)


def test_velocity_gate_blocks_fast_cells():
    sim = ready_sim(gates=["velocity_gate"], params={"velocity_gate": {"v_max": 1.5}})
    t = sim.tissue
    n = len(t)
    speed = np.where(np.arange(n) % 3 == 0, 2.5, 0.4)
    speed[5] = 1.5  # exactly v_max: |v| < v_max is strict
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    t.velocity[:] = speed[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    sim.step()
    got, _ = mothers_of_new_cells(sim, n)
    np.testing.assert_array_equal(got, np.flatnonzero(speed < 1.5))


def test_shape_gate_blocks_round_cells():
    sim = ready_sim(gates=["shape_gate"], seed=3)
    dist = sim.geometry.vertices.distance.copy()
    R0 = float(np.median(dist))
    sim.rules["shape_gate"].params = ShapeGate.Params(R0=R0)
    n = len(sim.tissue)
    sim.step()
    got, _ = mothers_of_new_cells(sim, n)
    want = np.flatnonzero(dist > R0)
    assert 0 < len(want) < n
    np.testing.assert_array_equal(got, want)


def test_all_gates_are_anded():
    sim = ready_sim(gates=["area_gate", "velocity_gate", "shape_gate"], seed=4)
    geo = sim.geometry
    areas, dist = geo.areas.copy(), geo.vertices.distance.copy()
    t = sim.tissue
    n = len(t)
    sim.rules["area_gate"].params = AreaGate.Params(R_d=float(np.sqrt(np.quantile(areas, 0.3))))
    sim.rules["shape_gate"].params = ShapeGate.Params(R0=float(np.quantile(dist, 0.3)))
    sim.rules["velocity_gate"].params = VelocityGate.Params(v_max=1.0)
    fast = np.arange(n) % 4 == 0
    t.velocity[fast] = (0.0, 3.0)
    x1 = t.position + t.velocity * sim.dt
    sim.boundary.wrap(x1)
    g1 = Geometry(x1, sim.boundary)  # the fast cells move a little before the gates look
    want = np.flatnonzero((g1.areas > sim.rules["area_gate"].params.R_d ** 2)
                          & (g1.vertices.distance > sim.rules["shape_gate"].params.R0) & ~fast)
    sim.step()
    got, _ = mothers_of_new_cells(sim, n)
    assert 0 < len(want) < n
    np.testing.assert_array_equal(got, want)


def test_gate_rules_directly():
    geo = SimpleNamespace(areas=np.array([3.9, 4.0, 4.1, 30.0]),
                          vertices=SimpleNamespace(distance=np.array([1.0, 2.0, 2.5, 0.1])))
    np.testing.assert_array_equal(AreaGate(AreaGate.Params(R_d=2.0)).cellsheet_division_gate(geo),
                                  [False, False, True, True])
    np.testing.assert_array_equal(ShapeGate(ShapeGate.Params(R0=2.0)).cellsheet_division_gate(geo),
                                  [False, False, True, False])
    t = tissue_at(np.zeros((3, 2)), velocity=[[1.2, 1.6], [0.0, 1.99], [-3.0, 0.0]])
    gate = VelocityGate(VelocityGate.Params(v_max=2.0))
    np.testing.assert_array_equal(gate.cellsheet_division_gate(t, np.arange(3)),
                                  [False, True, False])
    # only the candidates are evaluated; the others are left out
    np.testing.assert_array_equal(gate.cellsheet_division_gate(t, np.array([0, 2])),
                                  [False, False, False])


# -- a rule that is switched off is not part of the run ------------------------------------
class SpyShapeGate(ShapeGate):
    calls: list = []

    def __init__(self, params=None):
        SpyShapeGate.calls.append("init")
        super().__init__(params)

    @hookimpl
    def cellsheet_division_gate(self, geometry):
        SpyShapeGate.calls.append("gate")
        return super().cellsheet_division_gate(geometry)


@pytest.mark.parametrize("enabled", [False, True])
def test_disabled_rule_is_never_called(enabled):
    registry = dict(available_rules())
    registry["shape_gate"] = SpyShapeGate
    SpyShapeGate.calls = []
    sim = make_sim(DIV + ["shape_gate"], registry=registry, columns=5, rows=6,
                   params={"division_timer": {"initial_max": 0.0, "mean_cycle": 0.02},
                           "shape_gate": {"enabled": enabled, "R0": 0.0}})
    n0 = len(sim.tissue)
    sim.run(3)
    assert len(sim.tissue) > n0, "divisions must happen for the check to mean anything"
    if enabled:  # the positive control: the same spy is seen when the rule is on
        assert "shape_gate" in sim.rules and SpyShapeGate.calls.count("gate") >= 1
    else:
        assert "shape_gate" not in sim.rules
        assert SpyShapeGate.calls == []
