"""The two integrators: orders of convergence on a problem with a known answer, symmetry,
the re-evaluation of the drifts at the predicted state, and the contract errors."""

from __future__ import annotations

import numpy as np
import pytest

from cellsheet.errors import PluginError
from cellsheet.hooks import Rule, hookimpl

from conftest import DYNAMICS, make_sim, match_points, min_image, mirror, mirror_symmetric_sheet

HEUN_DYNAMICS = ["stochastic_heun"] + [r for r in DYNAMICS if r != "euler_maruyama"]

# m' = -a2 m,  v' = -a1 v + k m,  x' = v  (motility decay + propulsion + damping, no geometry)
A1, A2, KAPPA = 1.0, 2.5, 1.5
M0 = np.array([3.0, -1.0])


def exact(t):
    e1, e2 = np.exp(-A1 * t), np.exp(-A2 * t)
    m = M0 * e2
    v = KAPPA * M0 * (e2 - e1) / (A1 - A2)
    x = KAPPA * M0 * ((1 - e2) / A2 - (1 - e1) / A1) / (A1 - A2)
    return x, v, m


def linear_run(integrator, dt, horizon=1.0):
    sim = make_sim([integrator, "velocity_damping", "propulsion", "motility_decay"],
                   params={"velocity_damping": {"alpha1": A1}, "propulsion": {"kappa": KAPPA},
                           "motility_decay": {"alpha2": A2}}, columns=2, rows=2, dt=dt)
    start = sim.tissue.position.copy()
    sim.tissue.motility[:] = M0
    sim.run(int(round(horizon / dt)))
    x, v, m = exact(horizon)
    H = sim.boundary.height
    err = [np.abs(min_image(sim.tissue.position - start - x, H)).max(),
           np.abs(sim.tissue.velocity - v).max(), np.abs(sim.tissue.motility - m).max()]
    return max(err)


@pytest.mark.parametrize("integrator, order", [("euler_maruyama", 1.0),
                                               ("stochastic_heun", 2.0)])
def test_order_of_convergence_against_the_exact_solution(integrator, order):
    dts = np.array([0.1, 0.05, 0.025, 0.0125])
    errors = np.array([linear_run(integrator, dt) for dt in dts])
    slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert abs(slope - order) < 0.1, (slope, errors)
    assert errors[-1] < (2e-2 if order == 1 else 3e-4)


class Spy(Rule):
    """Records the geometry positions every velocity-drift call sees."""

    name = "spy"
    needs = frozenset({"areas"})

    def __init__(self):
        self.seen = []

    @hookimpl
    def cellsheet_velocity_drift(self, tissue, geometry):
        self.seen.append((geometry.positions.copy(), geometry.areas.copy()))
        return None


def test_heun_reads_the_drifts_at_the_predicted_state_with_its_own_geometry():
    spy = Spy()
    sim = make_sim(HEUN_DYNAMICS, extra_rules=[spy])
    v = np.column_stack([np.linspace(0.0, 20.0, len(sim.tissue)), np.ones(len(sim.tissue))])
    sim.tissue.velocity[:] = v
    x0 = sim.tissue.position.copy()
    sim.step()
    assert len(spy.seen) == 2  # start of the step, predicted state
    (p0, a0), (p1, a1) = spy.seen
    np.testing.assert_array_equal(p0, x0)
    predicted = x0 + 0.01 * v
    sim.boundary.wrap(predicted)
    np.testing.assert_allclose(p1, predicted, atol=1e-12)
    assert np.abs(a1 - a0).max() > 1e-6  # a new tessellation, not the cached one
    # after the step the area column holds the start-of-step areas, as with Euler
    np.testing.assert_array_equal(sim.tissue["area"], a0)


def test_noise_free_symmetric_sheet_stays_symmetric_with_heun(tmp_path):
    pts, H = mirror_symmetric_sheet(3)
    np.save(tmp_path / "sym.npy", pts)
    sim = make_sim(HEUN_DYNAMICS, initial={"kind": "file", "file": str(tmp_path / "sym.npy")},
                   domain={"height": H})
    start = sim.tissue.position.copy()
    sim.run(30)
    t = sim.tissue
    assert np.abs(t.velocity).max() > 0.1
    perm = match_points(mirror(start, H), start, H, tol=1e-12)
    flip = np.array([1.0, -1.0])
    err = max(np.abs(min_image(t.position[perm] - mirror(t.position, H), H)).max(),
              np.abs(t.velocity[perm] - flip * t.velocity).max(),
              np.abs(t.motility[perm] - flip * t.motility).max())
    assert err < 1e-9


class Shrinker(Rule):
    """Removes a cell the second time its drift is called (inside a Heun step)."""

    name = "shrinker"

    def __init__(self):
        self.calls = 0

    @hookimpl
    def cellsheet_velocity_drift(self, tissue):
        self.calls += 1
        if self.calls == 2:
            tissue.remove(np.array([0]))
        return None


def test_heun_fails_clearly_when_the_tissue_changes_size_mid_step():
    sim = make_sim(["stochastic_heun"], extra_rules=[Shrinker()])
    with pytest.raises(PluginError, match=r"rule 'shrinker' .*changed the tissue from 64 to "
                                          r"63 cells in cellsheet_velocity_drift at step 1"):
        sim.step()


def test_two_integrators_are_a_configuration_error():
    with pytest.raises(PluginError, match="conflicting"):
        make_sim(DYNAMICS + ["stochastic_heun"])


def test_drifts_at_evaluates_a_trial_state_and_leaves_the_tissue_as_it_was():
    sim = make_sim(DYNAMICS, jitter=0.05)
    t = sim.tissue
    before = {k: t[k].copy() for k in ("position", "velocity", "motility", "area")}
    dv0, dm0 = sim.drifts_at(t.position.copy())
    trial = t.position.copy()
    trial[:, 0] += np.linspace(0.0, 0.3, len(t))
    dv1, dm1 = sim.drifts_at(trial)
    assert np.abs(dv1 - dv0).max() > 1e-3  # the trial positions' own geometry and forces
    for k, col in before.items():
        np.testing.assert_array_equal(t[k], col, err_msg=k)
    assert dv0.shape == dm0.shape == (len(t), 2)
    # the geometry after the call is that of the restored positions
    np.testing.assert_array_equal(sim.geometry.positions, t.position)
