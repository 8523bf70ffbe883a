"""Only the effects a scene calls for: the geometry computes what the rules of a phase and
the observers due at a step need, a run with κ = 0 and nothing reading motility does not
integrate it, a rule a scene switches off is never called, and ``--profile`` names every
phase and every rule. Spies count what is built and called."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

import cellsheet
import cellsheet.scheduler
from cellsheet import Rule, hookimpl
from cellsheet.cli import main
from cellsheet.geometry import PRODUCTS, Geometry
from cellsheet.hooks import available_rules
from cellsheet.io import FrameWriter
from cellsheet.scheduler import PHASES, STEP_HOOKS

from conftest import DIVISION, FULL, make_sim

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["initial.columns=8", "initial.rows=8", "output.path=''"]
EASY_DIVISION = {"division_timer": {"initial_max": 0.0, "mean_cycle": 0.05},
                 "area_gate": {"R_d": 1.0}, "shape_gate": {"R0": 0.5}}


# -- spies --------------------------------------------------------------------------------
@pytest.fixture
def geometries(monkeypatch):
    """Every Geometry the scheduler builds, in order."""
    built = []

    class Recorded(Geometry):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built.append(self)

    monkeypatch.setattr(cellsheet.scheduler, "Geometry", Recorded)
    return built


def products(geo) -> set[str]:
    return set(geo.computed) & set(PRODUCTS)


def spy_class(cls, calls: list):
    """A subclass of rule class ``cls`` whose hooks append (rule name, hook) to ``calls``
    before doing what ``cls`` does; its construction appends (name, "init")."""
    ns = {}
    for hook in dir(cls):
        orig = getattr(cls, hook)
        if not hook.startswith("cellsheet_") or getattr(orig, "cellsheet_impl", None) is None:
            continue

        def make(orig=orig, hook=hook):
            @functools.wraps(orig)
            def spy(self, *args, **kwargs):
                calls.append((cls.name, hook))
                return orig(self, *args, **kwargs)
            return hookimpl(spy)
        ns[hook] = make()

    def __init__(self, params=None):
        calls.append((cls.name, "init"))
        cls.__init__(self, params)
    ns["__init__"] = __init__
    return type("Spy" + cls.__name__, (cls,), ns)


def spied_registry(calls: list) -> dict:
    return {name: spy_class(cls, calls) for name, cls in available_rules().items()}


class Observer(Rule):
    """An observer with given needs, reads and cadence that counts its calls."""

    name = "test_observer"

    def __init__(self, needs=(), reads=(), every=None):
        super().__init__()
        self.needs, self.reads, self.every = frozenset(needs), frozenset(reads), every
        self.steps = []

    @hookimpl
    def cellsheet_observe(self, sim):
        self.steps.append(sim.step_index)


class NeedsDrift(Rule):
    """A velocity drift of zero that declares ``needs``."""

    name = "needs_drift"

    def __init__(self, needs):
        super().__init__()
        self.needs = frozenset(needs)

    @hookimpl
    def cellsheet_velocity_drift(self):
        return None


def scene(name="hexanematic", *overrides):
    path = ROOT / "examples" / (f"{name}.toml" if name == "hexanematic"
                                else f"ablations/{name}.toml")
    return cellsheet.load_scene(path, SMALL + list(overrides))


# -- geometry: the union of the needs of this phase's rules and the observers due ----------
def test_phase_one_computes_exactly_what_the_drift_rules_need(geometries):
    sim = make_sim(["euler_maruyama", "velocity_damping", "wall"],
                   extra_rules=[NeedsDrift({"neighbours"})])
    sim.run(3)
    assert len(geometries) == 3  # one per step; without observers the last state has none
    for geo in geometries:
        assert products(geo) - {"ghosts"} == {"neighbours"}


def test_without_division_or_an_observer_that_needs_them_no_vertices_are_computed(geometries):
    obs = Observer(needs={"areas", "coordination"})
    sim = cellsheet.Simulation(scene("no_division"), observers=[obs])
    sim.run(5)
    built = set().union(*(products(g) for g in geometries))
    assert "vertices" not in built and "polygons" not in built and "centroids" in built
    assert {"areas", "neighbours", "front_ghosts", "coordination"} <= built
    # the control: with division on, the shape gate and the placement do compute them
    geometries.clear()
    sim = cellsheet.Simulation(scene("hexanematic", *[f"rules.{r}.{k}={v}" for r, p in
                                                      EASY_DIVISION.items() for k, v in
                                                      p.items()]), observers=[obs])
    sim.run(5)
    assert len(sim.tissue) > 64
    assert "vertices" in set().union(*(products(g) for g in geometries))


def test_observers_that_are_not_due_cause_no_geometry_work(geometries):
    obs = Observer(needs={"polygons"}, every=4)
    sim = make_sim(["euler_maruyama", "velocity_damping", "wall"], extra_rules=[obs])
    sim.run(10)
    assert obs.steps == [0, 4, 8, 10]  # due steps, the first and the last state
    worked = {g.step: products(g) for g in geometries if products(g)}
    assert sorted(worked) == [0, 4, 8, 10]
    assert all(p == {"polygons", "ghosts"} for p in worked.values())


def test_geometry_gates_run_only_once_a_cheap_gate_passes_someone(geometries):
    calls = []
    registry = spied_registry(calls)
    rules = ["euler_maruyama", "velocity_damping"] + DIVISION
    never = make_sim(rules, registry=registry, params={"division_timer": {"initial_max": 50.0}})
    never.run(5)
    assert ("division_timer", "cellsheet_division_gate") in calls
    assert ("area_gate", "cellsheet_division_gate") not in calls
    assert ("shape_gate", "cellsheet_division_gate") not in calls
    assert all(products(g) == set() for g in geometries)  # nothing needed a geometry at all
    # the control: when the timer lets cells through, the geometry gates run on a geometry
    calls.clear()
    geometries.clear()
    ready = make_sim(rules, registry=registry, params=EASY_DIVISION)
    ready.run(5)
    assert ("area_gate", "cellsheet_division_gate") in calls
    assert any("areas" in products(g) for g in geometries)
    assert len(ready.tissue) > 64


def test_when_the_drifts_need_the_geometry_the_geometry_gates_go_first():
    # the geometry of the updated state is the next step's anyway: the selective area gate
    # runs first, and the velocity gate is handed only the cells it let through
    from cellsheet_rules.division import AreaGate, VelocityGate

    calls = []

    class CountingAreaGate(AreaGate):
        @hookimpl
        def cellsheet_division_gate(self, geometry):
            allowed = super().cellsheet_division_gate(geometry)
            calls.append(("area", int(np.count_nonzero(allowed))))
            return allowed

    class CountingVelocityGate(VelocityGate):
        @hookimpl
        def cellsheet_division_gate(self, tissue, candidates):
            calls.append(("velocity", len(candidates), len(tissue)))
            return super().cellsheet_division_gate(tissue, candidates)

    registry = dict(available_rules(), velocity_gate=CountingVelocityGate,
                    area_gate=CountingAreaGate)
    params = {"division_timer": {"initial_max": 0.0}, "area_gate": {"R_d": 2.75}}
    make_sim(["euler_maruyama", "velocity_damping", "pair_potential"] + DIVISION,
             registry=registry, params=params).run(5)
    assert calls and calls[0][0] == "area"
    velocity = [k for k, c in enumerate(calls) if c[0] == "velocity"]
    assert velocity
    for k in velocity:  # right after the area gate, handed at most the cells it allowed
        assert calls[k - 1][0] == "area"
        assert calls[k][1] <= calls[k - 1][1] < calls[k][2]  # fewer than the sheet's
    # the control: with no drift needing a geometry the cheap gates go first
    calls.clear()
    make_sim(["euler_maruyama", "velocity_damping"] + DIVISION, registry=registry,
             params=params).run(5)
    assert calls[0][0] == "velocity" and calls[0][1] == calls[0][2]


# -- kappa = 0: the motility equation is integrated only when something reads motility -------
class Integrator(Rule):
    """Euler, recording the dm it is given; it may be given dm=None."""

    name = "recording_integrator"
    motility_optional = True
    reads = frozenset({"position", "velocity"})  # the promise that lets a run skip motility

    def __init__(self):
        super().__init__()
        self.dm = []

    @hookimpl
    def cellsheet_integrate(self, tissue, dv, dm, dt):
        self.dm.append(dm)
        tissue.position += tissue.velocity * dt
        tissue.velocity += dv * dt
        if dm is not None:
            tissue.motility += dm * dt
        return True


KAPPA0 = [f"rules.{r}.{k}={v}" for r, p in EASY_DIVISION.items() for k, v in p.items()]


def test_kappa0_without_a_reader_calls_no_motility_drift(geometries):
    calls = []
    sim = cellsheet.Simulation(scene("kappa0", *KAPPA0), registry=spied_registry(calls))
    assert not sim.integrates_motility and sim.motility_readers == ()
    sim.run(5)
    called = {rule for rule, hook in calls if hook == "cellsheet_motility_drift"}
    assert called == set()
    assert ("ou_noise", "cellsheet_advance") in calls  # the noise still draws its numbers
    # front_ghosts is needed only by a motility drift, so it is never computed
    assert not any("front_ghosts" in products(g) for g in geometries)
    np.testing.assert_array_equal(sim.tissue.motility, 0.0)
    # the control: κ = 1 reads motility, so every motility drift is called
    calls.clear()
    sim = cellsheet.Simulation(scene("hexanematic", *KAPPA0), registry=spied_registry(calls))
    assert sim.motility_readers == ("propulsion",)
    sim.run(2)
    called = {rule for rule, hook in calls if hook == "cellsheet_motility_drift"}
    assert called == {"motility_decay", "ou_noise", "alignment", "front_bias"}


def test_kappa0_without_a_reader_does_not_ask_the_integrator_to_update_motility():
    sc = scene("kappa0", "rules.semi_implicit_euler.enabled=false")
    lazy = Integrator()
    cellsheet.Simulation(sc, rules=[lazy]).run(3)
    assert lazy.dm == [None, None, None]
    busy = Integrator()
    sim = cellsheet.Simulation(sc, rules=[busy], observers=[Observer(reads={"motility"})])
    assert sim.motility_readers == ("test_observer",)
    sim.run(3)
    assert all(dm is not None and np.abs(dm).max() > 0 for dm in busy.dm)


def test_kappa0_positions_are_those_of_the_integrated_run():
    skipped = cellsheet.Simulation(scene("kappa0", *KAPPA0))
    integrated = cellsheet.Simulation(scene("kappa0", *KAPPA0))
    integrated.reads = {"motility"}
    assert not skipped.integrates_motility and integrated.integrates_motility
    skipped.run(30)
    integrated.run(30)
    assert len(skipped.tissue) > 64  # divisions happened, with their random draws
    assert np.abs(integrated.tissue.motility).max() > 0.1  # motility was integrated there
    for col in ("id", "parent", "position", "velocity", "t_div", "eta"):
        np.testing.assert_array_equal(skipped.tissue[col], integrated.tissue[col])


def test_what_makes_a_run_integrate_motility(tmp_path):
    assert cellsheet.Simulation(scene("hexanematic")).motility_readers == ("propulsion",)
    writer = FrameWriter(tmp_path / "k0.h5", 10)
    with cellsheet.Simulation(scene("kappa0"), observers=[writer]) as sim:
        assert sim.motility_readers == ("hdf5_output",)  # the file stores motility
    assert not cellsheet.Simulation(scene("kappa0")).integrates_motility
    sim = cellsheet.Simulation(scene("kappa0"))
    sim.run(1)
    with pytest.raises(cellsheet.PluginError, match="before the first step"):
        sim.reads = {"motility"}


# -- a rule a scene switches off is never called ---------------------------------------------
OPTIONAL = [r for r in FULL if r not in ("euler_maruyama", "division")]


@pytest.mark.parametrize("how", ["disabled", "omitted"])
@pytest.mark.parametrize("off", OPTIONAL)
def test_a_rule_switched_off_is_never_built_or_called(off, how):
    calls = []
    registry = spied_registry(calls)
    rules = {r: {} for r in FULL if not (how == "omitted" and r == off)}
    if how == "disabled":
        rules[off]["enabled"] = False
    sim = make_sim(rules, registry=registry, params={k: v for k, v in EASY_DIVISION.items()
                                                     if k != off or how == "disabled"})
    sim.run(4)
    assert off not in sim.rules
    assert [c for c in calls if c[0] == off] == []
    assert len(sim.tissue) > 64 or off == "division_timer"  # division ran its hooks
    # the control: the same spy records the rule when it is on
    calls.clear()
    make_sim(FULL, registry=registry, params=EASY_DIVISION).run(4)
    assert any(c[0] == off and c[1] != "init" for c in calls)


# -- --profile: every phase, every rule and hook ---------------------------------------------
def test_profile_names_every_phase_and_every_hook_of_every_rule(tmp_path, capsys):
    args = ["run", str(ROOT / "examples" / "hexanematic.toml"), "--steps", "4", "--profile",
            "-o", str(tmp_path / "p.h5"), "--no-figure", "-q"]
    for r, p in EASY_DIVISION.items():
        args += [f"--set=rules.{r}.{k}={v}" for k, v in p.items()]
    args += ["--set=initial.columns=8", "--set=initial.rows=8"]
    assert main(args) == 0
    out = capsys.readouterr().out
    phases = {line.split()[0]: line for line in out.splitlines() if line.split()
              and line.split()[0] in PHASES}
    assert set(phases) == set(PHASES)
    rows = {tuple(line.split()[:2]): line for line in out.splitlines() if len(line.split()) > 2}
    sim = cellsheet.Simulation(cellsheet.load_scene(ROOT / "examples" / "hexanematic.toml"))
    expected = {(name, hook[10:]) for name, rule in sim.rules.items() for hook in STEP_HOOKS
                if callable(getattr(rule, hook, None))}
    expected |= {("hdf5_output", "observe"), ("checkpoint", "observe")}
    assert len(expected) >= 20
    for key in expected:
        assert key in rows, key
        assert "not called" not in rows[key], key  # easy division: every hook ran
        float(rows[key].split()[2])
    assert "motility: integrated (read by propulsion, hdf5_output)" in out


def test_profiling_does_not_change_the_run():
    a = cellsheet.Simulation(scene("hexanematic", *KAPPA0))
    b = cellsheet.Simulation(scene("hexanematic", *KAPPA0))
    b.profiling = True
    a.run(10)
    b.run(10)
    np.testing.assert_array_equal(a.tissue.position, b.tissue.position)
    assert any(k.startswith("rule:") for k in b.profile)
    assert not any(k.startswith("rule:") for k in a.profile)
