"""The ablation scenes in examples/ablations: each loads, differs from the reference scene in
exactly the intended values, and does what it claims in a short run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import cellsheet
from cellsheet.scene import dotted_items, scene_to_dict

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "examples" / "hexanematic.toml"
ABLATIONS = ROOT / "examples" / "ablations"
PACKAGED = ROOT / "cellsheet" / "scenes" / "ablations"  # the canonical files the examples extend
SMALL = ["initial.columns=8", "initial.rows=8"]
EASY_DIVISION = ["rules.area_gate.R_d=1.0", "rules.division_timer.initial_max=0.1",
                 "rules.shape_gate.R0=0.5"]
DIVISION_RULES = ("division", "division_timer", "area_gate", "velocity_gate", "shape_gate")

# ablation -> {dotted key: the ablation's value}; the reference has a different value there
EXPECTED = {
    "kappa0": {"rules.propulsion.kappa": 0.0},
    "no_velocity_gate": {"rules.velocity_gate.enabled": False},
    "beta0": {"rules.alignment.beta": 0.0},
    "no_division": {f"rules.{r}.enabled": False for r in DIVISION_RULES},
}


def load(name: str, *overrides):
    path = REFERENCE if name == "reference" else ABLATIONS / f"{name}.toml"
    return cellsheet.load_scene(path, list(overrides))


def run(name: str, steps: int, *overrides, observers=()):
    return cellsheet.Simulation(load(name, *SMALL, *overrides), observers=observers).run(steps)


class WatchMotility(cellsheet.Rule):
    """An observer that reads motility, so a κ = 0 run still integrates it."""

    name = "watch_motility"
    reads = frozenset({"motility"})

    @cellsheet.hookimpl
    def cellsheet_observe(self, tissue):
        pass


def test_the_four_ablations_exist():
    assert {p.stem for p in ABLATIONS.glob("*.toml")} >= set(EXPECTED)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_ablation_differs_from_the_reference_exactly_as_intended(name):
    ref = dotted_items(scene_to_dict(load("reference")))
    abl = dotted_items(scene_to_dict(load(name)))
    assert set(abl) == set(ref)  # no rule or key added or lost
    diff = {k: abl[k] for k in ref if ref[k] != abl[k]}
    assert diff == EXPECTED[name]
    assert all(type(abl[k]) is type(ref[k]) for k in diff)  # 0 became 0.0, not int
    assert list(load(name).rules) == list(load("reference").rules)


@pytest.mark.parametrize("name", list(EXPECTED))
def test_ablation_file_has_a_header_and_extends_the_reference(name):
    text = (PACKAGED / f"{name}.toml").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert lines[0].startswith("# Ablation:"), lines[0]
    assert any("Tests" in line for line in lines if line.startswith("#"))
    assert 'extends = "cellsheet:hexanematic"' in text
    example = (ABLATIONS / f"{name}.toml").read_text(encoding="utf-8")
    assert example.splitlines()[0] == lines[0]  # the example's header is the packaged one's
    assert f'extends = "cellsheet:ablations/{name}"' in example


@pytest.mark.parametrize("name", list(EXPECTED))
def test_ablation_runs(name):
    sim = run(name, 5)
    assert sim.step_index == 5 and np.isfinite(sim.tissue.position).all()


def test_ablation_headers_name_the_papers_figures():
    assert "SI Fig. 5" in (PACKAGED / "kappa0.toml").read_text(encoding="utf-8")
    assert "Fig. 3F-H" in (PACKAGED / "beta0.toml").read_text(encoding="utf-8")


# -- kappa = 0: velocities no longer depend on motility --------------------------------------
def test_kappa0_velocity_does_not_depend_on_motility():
    steps = 20
    a = run("kappa0", steps, observers=[WatchMotility()])
    b = run("kappa0", steps, "rules.ou_noise.sigma0=0.5", "rules.front_bias.D=10.0",
            observers=[WatchMotility()])
    assert a.integrates_motility and b.integrates_motility
    # the motility changed a lot ...
    assert not np.allclose(a.tissue.motility, b.tissue.motility, atol=1e-3)
    # ... and the velocities did not change at all (same random stream, no coupling)
    assert len(a.tissue) == len(b.tissue)
    assert np.array_equal(a.tissue.velocity, b.tissue.velocity)
    assert np.array_equal(a.tissue.position, b.tissue.position)


def test_with_propulsion_the_same_change_does_move_cells():
    steps = 20
    a = run("reference", steps)
    b = run("reference", steps, "rules.ou_noise.sigma0=0.5", "rules.front_bias.D=10.0")
    assert not np.allclose(a.tissue.velocity, b.tissue.velocity, atol=1e-3)


def test_kappa0_is_the_same_as_switching_propulsion_off():
    a = run("kappa0", 10)
    b = run("reference", 10, "rules.propulsion.enabled=false")
    assert np.array_equal(a.tissue.velocity, b.tissue.velocity)


def test_beta0_is_the_same_as_switching_alignment_off():
    a = run("beta0", 10)
    b = run("reference", 10, "rules.alignment.enabled=false")
    c = run("reference", 10)
    assert np.array_equal(a.tissue.motility, b.tissue.motility)
    assert not np.array_equal(a.tissue.motility, c.tissue.motility)


# -- no division ------------------------------------------------------------------------------
def test_no_division_keeps_the_cell_count():
    ref = run("reference", 20, *EASY_DIVISION)
    ablated = run("no_division", 20, *EASY_DIVISION)
    assert len(ref.tissue) > 64  # with easy division the reference grows ...
    assert len(ablated.tissue) == 64  # ... and the ablation does not
    assert ablated.tissue.next_id == 64
    assert not ablated.dividing


def test_no_velocity_gate_divides_more_under_a_strict_speed_limit():
    # with a strict speed limit the reference is held back; without the gate it is not
    strict = [*EASY_DIVISION, "rules.velocity_gate.v_max=0.05"]
    ref = run("reference", 20, *strict)
    ablated = run("no_velocity_gate", 20, *strict)
    assert len(ablated.tissue) > len(ref.tissue)
    assert "velocity_gate" not in ablated.rules
