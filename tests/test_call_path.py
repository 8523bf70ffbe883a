"""One call path: every hook of a step goes through pluggy, so wrappers, monitoring and
profiling see the same calls; nothing the scheduler skips for speed can leave a rule with
stale state."""

from __future__ import annotations

import numpy as np
import pytest

from cellsheet.errors import PluginError
from cellsheet.hooks import Rule, hookimpl

from conftest import DIVISION, DYNAMICS, FULL, NOISE, make_sim

KAPPA0 = {"propulsion": {"kappa": 0.0}}


class WrappedDrift(Rule):
    name = "wrapped_drift"

    @hookimpl(wrapper=True)
    def cellsheet_velocity_drift(self, tissue):
        result = yield
        return result


def test_a_drift_written_as_a_wrapper_is_refused_at_registration_with_one_line():
    with pytest.raises(PluginError) as info:
        make_sim(DYNAMICS, extra_rules=[WrappedDrift()])
    text = str(info.value)
    assert "\n" not in text
    assert "rule 'wrapped_drift' implements cellsheet_velocity_drift as a hook wrapper" in text


def test_add_rule_refuses_the_wrapper_and_leaves_the_simulation_usable():
    sim = make_sim(DYNAMICS)
    with pytest.raises(PluginError, match="hook wrapper"):
        sim.add_rule(WrappedDrift())
    assert "wrapped_drift" not in sim.rules and not sim.pm.has_plugin("wrapped_drift")
    sim.step()


class IntegrateWrapper(Rule):
    """Wraps the whole integrate hook: sees the integrator's result and the state after it."""

    name = "integrate_wrapper"

    def __init__(self):
        super().__init__()
        self.seen = []

    @hookimpl(wrapper=True)
    def cellsheet_integrate(self, tissue, dt):
        before = tissue.velocity.copy()
        result = yield
        self.seen.append((result, float(np.abs(tissue.velocity - before).max()), dt))
        return result


def test_a_wrapper_around_a_whole_hook_works_with_and_without_profiling():
    for profiling in (False, True):
        wrapper = IntegrateWrapper()
        sim = make_sim(DYNAMICS, extra_rules=[wrapper])
        sim.profiling = profiling
        sim.run(3)
        assert len(wrapper.seen) == 3
        assert all(r is True and moved > 0 and dt == 0.01 for r, moved, dt in wrapper.seen)


def _monitored(sim):
    calls = []

    def before(hook, impls, kwargs):
        calls.append((hook, tuple(i.plugin_name for i in impls)))

    def after(outcome, hook, impls, kwargs):
        pass

    sim.pm.add_hookcall_monitoring(before, after)
    return calls


def _providers(sim, hook):
    return {i.plugin_name for i in getattr(sim.pm.hook, hook).get_hookimpls()}


@pytest.mark.parametrize("profiling", [False, True])
def test_monitoring_sees_every_hook_of_a_step_and_every_rule_of_it(profiling):
    # a step in which cells divide: every hook of the model is called
    sim = make_sim(FULL, params={"division_timer": {"initial_max": 0.0},
                                 "area_gate": {"R_d": 0.0}, "shape_gate": {"R0": 0.0},
                                 "velocity_gate": {"v_max": 1e9}})
    sim.profiling = profiling
    calls = _monitored(sim)
    n = len(sim.tissue)
    sim.step()
    assert len(sim.tissue) > n  # it divided
    hooks = {h for h, _ in calls}
    expected = {"cellsheet_velocity_drift", "cellsheet_motility_drift", "cellsheet_integrate",
                "cellsheet_advance", "cellsheet_constrain", "cellsheet_division_gate",
                "cellsheet_division_place", "cellsheet_divided"}
    assert expected <= hooks, expected - hooks
    for hook in ("cellsheet_velocity_drift", "cellsheet_motility_drift",
                 "cellsheet_division_gate"):  # one call per rule
        seen = [names for h, names in calls if h == hook]
        assert all(len(names) == 1 for names in seen)
        assert {names[0] for names in seen} == _providers(sim, hook)
    for hook in ("cellsheet_integrate", "cellsheet_advance", "cellsheet_constrain",
                 "cellsheet_division_place", "cellsheet_divided"):  # one call, every rule
        seen = [names for h, names in calls if h == hook]
        assert len(seen) == 1 and set(seen[0]) == _providers(sim, hook)


def test_profiling_changes_no_number_and_charges_every_rule():
    plain = make_sim(FULL)
    plain.run(15)
    prof = make_sim(FULL)
    prof.profiling = True
    prof.run(15)
    for k in plain.tissue.columns:
        np.testing.assert_array_equal(plain.tissue[k], prof.tissue[k], err_msg=k)
    for name in ("pair_potential", "propulsion", "front_bias", "ou_noise", "wall",
                 "euler_maruyama", "area_gate"):
        assert any(k.startswith(f"rule:{name}:") and v > 0 for k, v in prof.profile.items()), name
    assert not any(key.startswith("rule:") for key in plain.profile)


class ReadsMotilityUndeclared(Rule):
    """An observer that keeps the motility it sees and declares nothing about what it reads."""

    name = "motility_spy"

    def __init__(self, reads=None):
        super().__init__()
        if reads is not None:
            self.reads = frozenset(reads)
        self.seen = []

    @hookimpl
    def cellsheet_observe(self, tissue):
        self.seen.append(tissue.motility.copy())


def test_a_rule_that_does_not_declare_what_it_reads_sees_current_motility():
    # kappa = 0 and no output: without the spy nothing reads motility outside its equation
    spy = ReadsMotilityUndeclared()
    sim = make_sim(DYNAMICS + NOISE, params=KAPPA0, extra_rules=[spy])
    assert sim.integrates_motility and "motility_spy" in sim.motility_readers
    sim.run(5)
    assert np.abs(spy.seen[-1] - spy.seen[0]).max() > 0  # motility moves

    # the same with the rule declaring that it does not read motility: the run may skip it
    frozen = ReadsMotilityUndeclared(reads={"position"})
    sim = make_sim(DYNAMICS + NOISE, params=KAPPA0, extra_rules=[frozen])
    assert not sim.integrates_motility
    sim.run(5)
    np.testing.assert_array_equal(frozen.seen[-1], frozen.seen[0])


def test_a_custom_object_without_reads_is_a_reader_too():
    class Plain:  # any object works as a rule; it has no ``reads`` at all
        name = "plain"

        @hookimpl
        def cellsheet_observe(self, tissue):
            pass

    sim = make_sim(DYNAMICS, params=KAPPA0, extra_rules=[Plain()])
    assert "plain" in sim.motility_readers


def test_assigning_positions_invalidates_the_geometry():
    sim = make_sim(DYNAMICS)
    geo = sim.geometry
    sim.tissue.position = sim.tissue.position + np.array([0.25, 0.0])
    fresh = sim.geometry
    assert fresh is not geo
    np.testing.assert_array_equal(fresh.positions, sim.tissue.position)
    # so does assignment through the column name
    sim.tissue["position"] = sim.tissue.position * 1.001
    np.testing.assert_array_equal(sim.geometry.positions, sim.tissue.position)
    # other columns leave the geometry as it is
    geo = sim.geometry
    sim.tissue.velocity = sim.tissue.velocity + 1.0
    sim.tissue["area"] = 1.0
    assert sim.geometry is geo


def test_division_is_decided_alike_at_construction_and_by_add_rule():
    class Placement(Rule):
        name = "placement_only"

        @hookimpl
        def cellsheet_division_place(self, tissue, mothers):
            return tissue.position[mothers] + 0.1

    with pytest.raises(PluginError, match="no division gate"):
        make_sim(DYNAMICS, extra_rules=[Placement()])
    sim = make_sim(DYNAMICS)
    with pytest.raises(PluginError, match="no division gate"):
        sim.add_rule(Placement())
    assert make_sim(DYNAMICS + DIVISION).dividing and not make_sim(DYNAMICS).dividing
