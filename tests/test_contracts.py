"""Hook-contract details: call order, typos, scene order independence, gate arguments."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import cellsheet
from cellsheet.errors import InitialConditionError, PluginError

SCENE = Path(__file__).resolve().parent.parent / "examples" / "hexanematic.toml"
SMALL = ["initial.columns=6", "initial.rows=6"]


def small(*extra):
    return cellsheet.load_scene(SCENE, SMALL + list(extra))


def test_a_misspelled_hook_is_rejected():
    class Typo(cellsheet.Rule):
        name = "typo"

        @cellsheet.hookimpl
        def cellsheet_velocity_drfit(self, tissue):
            return None

    with pytest.raises(PluginError, match="cellsheet_velocity_drfit"):
        cellsheet.Simulation(small(), rules=[Typo()])


def test_scene_rule_order_does_not_change_the_numbers(tmp_path):
    text = cellsheet.scene.packaged_path("hexanematic").read_text(encoding="utf-8")
    start = text.index("\n[rules.") + 1  # the first rule block, whichever rule it is
    head, rules = text[:start], text[start:]
    blocks = rules.split("\n[rules.")
    blocks = [blocks[0]] + ["[rules." + b for b in blocks[1:]]
    shuffled = tmp_path / "shuffled.toml"
    shuffled.write_text(head + "\n".join(reversed(blocks)) + "\n")
    a = cellsheet.Simulation(cellsheet.load_scene(SCENE, SMALL)).run(30)
    b = cellsheet.Simulation(cellsheet.load_scene(shuffled, SMALL)).run(30)
    assert list(a.scene.rules) != list(b.scene.rules)
    for col in ("position", "velocity", "motility", "eta", "t_div"):
        assert np.array_equal(a.tissue[col], b.tissue[col]), col


def test_observers_follow_pluggy_order():
    calls = []

    class Early(cellsheet.Rule):
        name = "early"

        @cellsheet.hookimpl(tryfirst=True)
        def cellsheet_observe(self):
            calls.append("early")

    class Late(cellsheet.Rule):
        name = "late"

        @cellsheet.hookimpl(trylast=True)
        def cellsheet_observe(self):
            calls.append("late")

    cellsheet.Simulation(small(), observers=[Late(), Early()]).run(2)
    assert calls[:2] == ["early", "late"] and len(calls) == 6


def test_a_gate_that_asks_for_geometry_gets_it():
    seen = []

    class Gate(cellsheet.Rule):  # no `needs`, but its signature names geometry
        name = "gate"

        @cellsheet.hookimpl
        def cellsheet_division_gate(self, tissue, geometry):
            seen.append(geometry is not None)
            return np.ones(len(tissue), dtype=bool)

    cellsheet.Simulation(small("rules.division_timer.initial_max=0.0"), rules=[Gate()]).run(3)
    assert seen and all(seen)


def test_domain_height_must_fit_the_hexagonal_sheet():
    with pytest.raises(InitialConditionError, match="domain.height"):
        cellsheet.Simulation(small("domain.height=10.0"))
