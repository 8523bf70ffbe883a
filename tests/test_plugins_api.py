"""The Python API and the plugin contract: custom rule objects, hook-contract errors,
``tissue.cells[id]`` and stable ids, and the runnable examples/custom_rule.py."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import attrs
import numpy as np
import pytest

import cellsheet
from cellsheet import Cell, PluginError, Rule, Simulation, hookimpl, param

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "examples" / "hexanematic.toml"
SMALL = ["initial.columns=8", "initial.rows=8"]
EASY_DIVISION = ["rules.area_gate.R_d=1.0", "rules.division_timer.initial_max=0.1",
                 "rules.shape_gate.R0=0.5"]


def scene(*overrides):
    return cellsheet.load_scene(REFERENCE, [*SMALL, *overrides])


class Push(Rule):
    """A constant push along x: dv/dt += (F, 0)."""

    name = "push"

    @attrs.frozen
    class Params:
        F: float = param(5.0, unit="µm/hr²", doc="push along +x")

    @hookimpl
    def cellsheet_velocity_drift(self, tissue):
        out = np.zeros((len(tissue), 2))
        out[:, 0] = self.params.F
        return out


class WrongShape(Rule):
    name = "wrong_shape"

    @hookimpl
    def cellsheet_velocity_drift(self, tissue):
        return np.zeros((len(tissue), 3))


class WrongLength(Rule):
    name = "wrong_length"

    @hookimpl
    def cellsheet_motility_drift(self, tissue):
        return np.zeros((len(tissue) + 1, 2))


class WrongGate(Rule):
    name = "wrong_gate"

    @hookimpl
    def cellsheet_division_gate(self, tissue):
        return np.ones(len(tissue) - 1, dtype=bool)


class SecondIntegrator(Rule):
    name = "second_integrator"

    @hookimpl
    def cellsheet_integrate(self, tissue, dv, dm, dt):
        return True


class NeedsNonsense(Rule):
    name = "needs_nonsense"
    needs = frozenset({"curvature"})

    @hookimpl
    def cellsheet_velocity_drift(self, tissue):
        return None


class Lineage(Rule):
    """Tags every initial cell with its own id; daughters inherit the column, so a cell's tag is
    its founder's id however rows move."""

    name = "lineage"
    columns = {"founder": ((), np.int64, -1)}

    @hookimpl
    def cellsheet_setup(self, tissue):
        tissue["founder"] = tissue.ids


def mean_vx(sim) -> float:
    return float(np.mean(sim.tissue.velocity[:, 0]))


# -- custom rules change the outcome -------------------------------------------------------
def test_custom_velocity_drift_pushes_in_its_direction():
    base = Simulation(scene()).run(20)
    pushed = Simulation(scene(), rules=[Push()]).run(20)
    pulled = Simulation(scene(), rules=[Push(Push.Params(F=-5.0))]).run(20)
    assert "push" in pushed.rules
    # same seed, same random stream: the difference is the push, ~ F (1 - e^{-t}) ~ 0.9
    assert mean_vx(pushed) - mean_vx(base) > 0.5
    assert mean_vx(base) - mean_vx(pulled) > 0.5
    assert np.mean(pushed.tissue.position[:, 0]) > np.mean(base.tissue.position[:, 0])


def test_a_rule_added_after_construction_also_acts():
    sim = Simulation(scene())
    sim.add_rule(Push())
    base = Simulation(scene()).run(10)
    assert mean_vx(sim.run(10)) > mean_vx(base) + 0.2
    with pytest.raises(PluginError, match="before the first step"):
        sim.add_rule(Lineage())


def test_same_seed_same_numbers():
    a = Simulation(scene()).run(15)
    b = Simulation(scene()).run(15)
    c = Simulation(scene(), seed=2).run(15)
    assert np.array_equal(a.tissue.position, b.tissue.position)
    assert not np.array_equal(a.tissue.position, c.tissue.position)


# -- the hook contract ----------------------------------------------------------------------
@pytest.mark.parametrize("rule, match", [(WrongShape(), r"wrong_shape.*\(64, 3\)"),
                                         (WrongLength(), r"wrong_length.*\(65, 2\)")])
def test_drift_of_the_wrong_shape_is_a_plugin_error(rule, match):
    sim = Simulation(scene(), rules=[rule])
    with pytest.raises(PluginError, match=match):
        sim.step()


def test_gate_of_the_wrong_shape_is_a_plugin_error():
    # gates short-circuit once no cell is left, so let the timer pass cells at once
    sim = Simulation(scene(*EASY_DIVISION), rules=[WrongGate()])
    with pytest.raises(PluginError, match="wrong_gate.*gate of shape"):
        sim.run(3)


def test_two_integrators_conflict():
    with pytest.raises(PluginError, match="conflicting") as info:
        Simulation(scene(), rules=[SecondIntegrator()])
    assert "semi_implicit_euler" in str(info.value) and "second_integrator" in str(info.value)


def test_no_integrator():
    with pytest.raises(PluginError, match="no rule provides cellsheet_integrate"):
        Simulation(scene("rules.semi_implicit_euler.enabled=false"))


def test_unknown_geometry_need():
    with pytest.raises(PluginError, match="needs_nonsense.*unknown geometry product 'curvature'"):
        Simulation(scene(), rules=[NeedsNonsense()])


def test_two_rules_with_one_name():
    with pytest.raises(PluginError, match="two rules are named 'push'"):
        Simulation(scene(), rules=[Push(), Push()])


def test_division_without_a_gate():
    off = [f"rules.{r}.enabled=false" for r in ("division_timer", "area_gate",
                                                "velocity_gate", "shape_gate")]
    with pytest.raises(PluginError, match="division_timer"):
        Simulation(scene(*off))


def test_a_hook_with_an_unknown_argument_breaks_the_contract():
    class Bad(Rule):
        name = "bad_args"

        @hookimpl
        def cellsheet_velocity_drift(self, tissue, weather):
            return None

    with pytest.raises(PluginError, match="bad_args.*hook contract"):
        Simulation(scene(), rules=[Bad()])


# -- cells by id ------------------------------------------------------------------------------
def test_cell_attributes_match_its_row():
    sim = Simulation(scene(*EASY_DIVISION)).run(5)
    t = sim.tissue
    for cell_id in (0, 17, int(t.ids[-1])):
        cell = t.cells[cell_id]
        assert isinstance(cell, Cell) and cell.id == cell_id
        row = cell.row
        assert t.ids[row] == cell_id
        assert np.array_equal(cell.position, t.position[row])
        assert np.array_equal(cell.velocity, t.velocity[row])
        assert np.array_equal(cell.motility, t.motility[row])
        assert cell.area == t.area[row] and np.isfinite(cell.area)
        assert cell.parent == t["parent"][row]
        assert cell.t_div == t["t_div"][row]  # a rule's column is a cell attribute too
        assert np.array_equal(cell.eta, t["eta"][row])
    c = t.cells[3]
    p = c.position
    p[:] = -1.0  # attributes are copies, not views
    assert not np.array_equal(t.cells[3].position, p)
    with pytest.raises(AttributeError, match="no property"):
        c.colour
    with pytest.raises(KeyError):
        t.cells[10**6]
    assert len(t.cells) == len(t) and [x.id for x in t.cells] == t.ids.tolist()


def test_ids_survive_divisions():
    sim = Simulation(scene(*EASY_DIVISION), rules=[Lineage()])
    t = sim.tissue
    watched = t.cells[5]
    sim.run(20)
    assert len(t) > 64  # there were divisions
    assert t.next_id == len(t)  # no deaths: every id ever given is alive
    assert sorted(t.ids.tolist()) == list(range(t.next_id))
    founders = t["founder"]
    # the original cells keep their id and their data
    for row in np.flatnonzero(t.ids < 64):
        assert founders[row] == t.ids[row]
    # daughters: ids never reused, parent is an older cell of the same lineage
    new = np.flatnonzero(t.ids >= 64)
    parents = t["parent"][new]
    assert (parents < t.ids[new]).all()
    assert np.array_equal(founders[new], t["founder"][t.rows_of(parents)])
    assert watched.id == 5 and watched.founder == 5
    assert np.array_equal(watched.position, t.position[t.rows_of(5)[0]])


def test_ids_survive_removal():
    t = cellsheet.Tissue(np.column_stack([np.arange(6.0) + 3, np.zeros(6)]))
    t.remove([1, 3])
    assert t.ids.tolist() == [0, 2, 4, 5]
    assert t.cells[4].position[0] == 7.0
    with pytest.raises(KeyError):
        t.cells[1]


# -- examples/custom_rule.py ------------------------------------------------------------------
@pytest.mark.subprocess
def test_custom_rule_example_runs_and_biases_migration(tmp_path):
    script = ROOT / "examples" / "custom_rule.py"
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert list(tmp_path.iterdir()) == []  # writes nothing
    without = re.search(r"without chemotaxis: mean x-velocity = (-?[\d.]+)", r.stdout)
    with_ = re.search(r"with chemotaxis:\s+mean x-velocity = (-?[\d.]+)", r.stdout)
    assert without and with_, r.stdout
    assert float(with_.group(1)) > float(without.group(1)) + 0.1, r.stdout


def test_custom_rule_example_as_a_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("custom_rule", ROOT / "examples" /
                                                  "custom_rule.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    rule = mod.Chemotaxis(mod.Chemotaxis.Params(chi=3.0, angle=90.0))
    assert rule.needs == frozenset()
    np.testing.assert_allclose(rule.direction, [0.0, 1.0], atol=1e-15)
    sim = Simulation(scene(), rules=[rule]).run(10)
    base = Simulation(scene()).run(10)
    assert np.mean(sim.tissue.motility[:, 1]) > np.mean(base.tissue.motility[:, 1]) + 0.1
