"""Testing a rule: small simulations at given positions, and ``check_rule``, the one call a
rule author puts in a test (the way pytest plugin authors use ``pytester``)::

    from cellsheet.testing import check_rule

    def test_my_rule():
        check_rule(MyRule())

``check_rule`` needs ``hypothesis`` (``pip install 'cellsheet[test]'``); ``simulation`` and
``reference_scene`` do not.
"""

from __future__ import annotations

import copy
import tempfile
from pathlib import Path

import attrs
import numpy as np

from ..hooks.manager import SINGLE_PROVIDER, available_rules, make_manager
from .invariants import DivisionMomentumCheck, MembershipCheck, check_finite, check_simulation
from .reference import DIVISION_RULES, REFERENCE_RULES

__all__ = ["REFERENCE_RULES", "DIVISION_RULES", "reference_scene", "simulation", "check_rule"]

DRIFTS = ("cellsheet_velocity_drift", "cellsheet_motility_drift")
# hooks that must leave the tissue as they found it
READ_ONLY = DRIFTS + ("cellsheet_division_gate", "cellsheet_division_place",
                      "cellsheet_removal", "cellsheet_event", "cellsheet_observe")


def reference_scene(columns: int = 6, rows: int = 6, *, steps: int = 10, seed: int = 1,
                    rules=REFERENCE_RULES) -> dict:
    """The reference model (every rule of examples/hexanematic.toml at its reference value) on
    a small hexagonal sheet, as a scene dict for ``cellsheet.scene_from_dict``."""
    return {"run": {"seed": seed, "dt": 0.01, "steps": steps},
            "initial": {"kind": "hexagonal", "columns": columns, "rows": rows},
            "domain": {}, "boundary": {}, "output": {"path": "", "figure": False},
            "rules": {name: {} for name in rules}}


def simulation(scene=None, positions=None, *, rules=(), observers=(), seed=None,
               registry=None):
    """A ``cellsheet.Simulation`` of ``scene`` (a scene dict as for ``scene_from_dict``, a
    ``Scene``, or ``None`` for ``reference_scene()``), optionally started from ``positions``
    = ``(positions, height)`` (what ``cellsheet.testing.positions`` draws) instead of the
    scene's initial sheet. The positions go through the scene's ``initial.kind = "file"``
    path (a temporary .npy file, removed once the simulation is built), so they are validated
    like a user's file. ``rules``, ``observers``, ``seed`` and ``registry`` are passed on to
    ``Simulation``."""
    from ..scene import Scene, scene_from_dict
    from ..scheduler import Simulation

    scene = reference_scene() if scene is None else scene
    with tempfile.TemporaryDirectory(prefix="cellsheet-testing-") as tmp:
        if positions is not None:
            pts, height = positions
            path = Path(tmp) / "positions.npy"
            np.save(path, np.asarray(pts, dtype=np.float64))
        if isinstance(scene, Scene):
            if positions is not None:
                scene = attrs.evolve(
                    scene, initial=attrs.evolve(scene.initial, kind="file", file=str(path)),
                    domain=attrs.evolve(scene.domain, height=float(height)))
        else:
            data = copy.deepcopy(scene)
            if positions is not None:
                data.setdefault("initial", {}).update(kind="file", file=str(path))
                data.setdefault("domain", {})["height"] = float(height)
            scene = scene_from_dict(data, registry=registry)
        return Simulation(scene, rules=list(rules), observers=list(observers), seed=seed,
                          registry=registry)


# -- check_rule -------------------------------------------------------------------------------
def _rule_name(rule) -> str:
    return getattr(rule, "name", "") or type(rule).__name__


def _hooks_of(rule) -> set[str]:
    """The hooks ``rule`` implements, as pluggy sees them (none if pluggy refuses the rule:
    the simulation then raises its own PluginError)."""
    import pluggy

    pm = make_manager()
    try:
        pm.register(rule, name="probe")
    except pluggy.PluginValidationError:
        return set()
    return {caller.name for caller in pm.get_hookcallers(rule) or []}


def _class_hooks(cls) -> set[str]:
    return {h for h in dir(cls) if h.startswith("cellsheet_")
            and getattr(getattr(cls, h, None), "cellsheet_impl", None) is not None}


def _adapt(data: dict, name: str, hooks: set[str], registry: dict) -> dict:
    """Make room for the rule in a scene dict: switch off a scene rule of the same name and
    any scene rule providing a single-provider hook the rule provides; switch division on
    when the rule takes part in it."""
    data = copy.deepcopy(data)
    rules = data.setdefault("rules", {})
    if name in rules:
        rules[name]["enabled"] = False
    for hook in SINGLE_PROVIDER:
        if hook in hooks:
            for other, table in rules.items():
                cls = registry.get(other)
                if cls is not None and hook in _class_hooks(cls):
                    table["enabled"] = False
    if hooks & {"cellsheet_division_gate", "cellsheet_division_place"}:
        for other in ("division", "division_timer"):
            if other != name and other in registry:
                table = rules.setdefault(other, {})
                if not (other == "division" and "cellsheet_division_place" in hooks):
                    table["enabled"] = True
    return data


def _state(tissue) -> dict:
    return {k: tissue[k].copy() for k in tissue.columns}


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    if a.shape != b.shape:
        return False
    if np.issubdtype(a.dtype, np.floating):
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))


class _Contract:
    """The hook contract of one rule, checked at every pluggy call of its hooks through
    ``pm.add_hookcall_monitoring`` (the rule's implementations are left as registered).
    Per-rule hooks (drifts, gates, observers) are called one rule at a time, so their
    checks see that rule's own result; a whole hook (advance, constrain, divided) is checked
    after all of its implementations ran."""

    def __init__(self, sim, rule, name: str):
        self.sim, self.rule, self.name = sim, rule, name
        self.before: list = []  # a stack: hooks do not nest today, but may

    def mine(self, impls) -> bool:
        return any(i.plugin is self.rule and not (i.wrapper or i.hookwrapper) for i in impls)

    def on_before(self, hook, impls, kwargs) -> None:
        if self.mine(impls):
            tissue = self.sim.tissue
            self.before.append((len(tissue), _state(tissue) if hook in READ_ONLY else None))

    def on_after(self, outcome, hook, impls, kwargs) -> None:
        if not self.mine(impls):
            return
        n, before = self.before.pop()
        if outcome.exception is not None:
            return  # the simulation names the rule and the hook that raised
        out = outcome.get_result()
        if isinstance(out, list):  # pluggy's non-None results of a call of this one rule
            out = out[0] if out else None
        self.check(hook, n, before, out, kwargs)

    def check(self, hook: str, n: int, before, out, kwargs) -> None:
        tissue, where = self.sim.tissue, f"rule '{self.name}', {hook}"
        if before is not None:
            after = _state(tissue)
            changed = [k for k in before if k not in after or not _same(before[k], after[k])]
            if changed or len(tissue) != n:
                raise AssertionError(f"{where} changed the tissue (column "
                                     f"'{(changed or ['rows'])[0]}'); this hook must only read "
                                     f"it")
        if hook in DRIFTS and out is not None:
            arr = np.asarray(out)
            if arr.shape != (n, 2):
                raise AssertionError(f"{where} returned shape {arr.shape}; expected ({n}, 2) "
                                     f"(one row per cell) or None")
            if not np.issubdtype(arr.dtype, np.number) or not np.isfinite(arr).all():
                bad = np.flatnonzero(~np.isfinite(arr.astype(float)).all(axis=1))
                raise AssertionError(f"{where} returned non-finite values (NaN or inf) for "
                                     f"{len(bad)} cell(s); first: cell {int(tissue.ids[bad[0]])}"
                                     f" gets {arr[bad[0]].tolist()}")
        elif hook == "cellsheet_division_gate":
            arr = np.asarray(out)
            if arr.shape != (n,):
                raise AssertionError(f"{where} returned shape {arr.shape}; expected ({n},), one "
                                     f"boolean per cell")
            if arr.dtype != np.bool_:
                raise AssertionError(f"{where} returned dtype {arr.dtype}; expected a boolean "
                                     f"mask")
        elif hook == "cellsheet_removal" and out is not None:
            arr = np.asarray(out)
            if arr.shape != (n,) or arr.dtype != np.bool_:
                raise AssertionError(f"{where} returned {arr.dtype} of shape {arr.shape}; "
                                     f"expected None or a boolean mask of shape ({n},)")
        elif hook == "cellsheet_division_place":
            arr = np.asarray(out, dtype=float) if out is not None else None
            mothers = kwargs.get("mothers")
            k = len(mothers) if mothers is not None else (None if arr is None else len(arr))
            if arr is None or arr.shape != (k, 2):
                raise AssertionError(f"{where} returned "
                                     f"{'None' if arr is None else 'shape ' + str(arr.shape)}; "
                                     f"expected ({k}, 2) daughter positions")
            if not np.isfinite(arr).all():
                raise AssertionError(f"{where} returned non-finite daughter positions")
        elif hook == "cellsheet_integrate":
            if out is None:
                raise AssertionError(f"{where} returned None; return True (it is a firstresult "
                                     f"hook)")
            _finite_after(tissue, where, self.rule)
        elif hook in ("cellsheet_advance", "cellsheet_constrain", "cellsheet_divided",
                      "cellsheet_mark"):
            _finite_after(tissue, where, self.rule)


def _finite_after(tissue, where: str, rule) -> None:
    try:
        check_finite(tissue)
    except AssertionError as exc:
        raise AssertionError(f"after {where}: {exc}") from None
    for col, spec in (getattr(rule, "columns", None) or {}).items():
        default = spec[2] if len(spec) > 2 else 0.0
        values = tissue[col]
        if np.issubdtype(values.dtype, np.floating) and not np.isnan(default):
            bad = np.isnan(values.reshape(len(values), -1)).any(axis=1)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise AssertionError(f"after {where}: column '{col}' of cell "
                                     f"{int(tissue.ids[k])} is NaN")


def _describe(data: dict, tissue) -> str:
    rules = data.get("rules", {})
    off = sorted(k for k, v in rules.items() if not v.get("enabled", True))
    if tissue is None:
        ini = data.get("initial", {})
        what = (f"a {ini.get('columns', 38)} x {ini.get('rows', 40)} hexagonal sheet (jitter "
                f"{ini.get('jitter', 0.05)})")
    else:
        what = f"{len(tissue[0])} cells in a strip {tissue[1]:.6g} µm high"
    seed = data.get("run", {}).get("seed", 1)
    return f"{what}, seed {seed}" + (f", rules off: {', '.join(off)}" if off else "")


def run_rule_case(rule, data: dict, tissue=None, *, steps: int = 5, momentum: bool = True,
                  registry=None):
    """One example of ``check_rule``: ``rule`` (a fresh copy) in a simulation of scene dict
    ``data`` (adapted so the rule fits, see ``check_rule``), optionally from ``tissue`` =
    ``(positions, height)``, for ``steps`` steps; the hook contract is checked at every call
    of the rule's hooks and ``check_simulation`` after set-up and after every step. Returns
    the finished simulation."""
    registry = available_rules() if registry is None else registry
    try:
        rule = copy.deepcopy(rule)
    except Exception:  # a rule holding something that cannot be copied: use it as it is
        pass
    name = _rule_name(rule)
    hooks = _hooks_of(rule)
    data = _adapt(data, name, hooks, registry)
    context = _describe(data, tissue)
    observers = [MembershipCheck()] + ([DivisionMomentumCheck()] if momentum else [])
    sim = simulation(data, tissue, rules=[rule], observers=observers, registry=registry)
    contract = _Contract(sim, rule, name)
    sim.pm.add_hookcall_monitoring(contract.on_before, contract.on_after)
    with sim:
        try:
            check_simulation(sim)
        except AssertionError as exc:
            raise AssertionError(f"{context}: after set-up: {exc}") from exc
        for k in range(1, steps + 1):
            try:
                sim.step()
            except AssertionError as exc:
                raise AssertionError(f"{context}: during step {k}: {exc}") from exc
            try:
                check_simulation(sim)
            except AssertionError as exc:
                raise AssertionError(f"{context}: after step {k}: {exc}") from exc
    return sim


def check_rule(rule, *, steps: int = 5, examples: int = 10, scenes=None, tissues=None,
               momentum: bool = True, registry=None, shrink: bool = False) -> None:
    """Run ``rule`` through small simulations and fail with an ``AssertionError`` that names
    the hook (or the invariant), the step and the example when something is wrong.

    ``examples`` examples are drawn with hypothesis (derandomized: the same examples every
    run): a scene from ``scenes`` (default ``strategies.scenes()``: the reference model on a
    small sheet with rules switched off and parameters varied), started either from the
    scene's own sheet or from a tissue of ``tissues`` (default
    ``strategies.positions()``: random, hexagonal, square, collinear, near-coincident, seam
    and sparse configurations). A fresh copy of ``rule`` is added to each simulation; the
    scene is adapted so that it fits: a scene rule of the same name is switched off, as is a
    scene rule that provides a hook the rule provides and that takes exactly one provider
    (``cellsheet_integrate``, ``cellsheet_division_place``), and division is switched on
    (``division`` and ``division_timer``) when the rule provides a gate or the placement.

    Checked at every call of the rule's hooks:

    * drifts return ``None`` or a finite (N, 2) array;
    * gates return an (N,) boolean array, removal rules None or an (N,) boolean array;
    * the placement returns finite (k, 2) positions for k mothers;
    * drifts, gates, placement, removal masks, event listeners and observers leave the
      tissue unchanged;
    * the integrator returns a value (not ``None``), and after the integrator, ``advance``,
      ``constrain``, ``divided`` and ``mark`` position, velocity and motility are finite and
      the rule's own float columns hold no NaN;

    and after set-up and after each of ``steps`` steps, ``check_simulation`` (finite state,
    unique ids, y in the strip, the cells tile, are closed, and neighbours are symmetric).
    With ``momentum`` (and division on), every division must keep momentum (mother +
    daughter velocity = the mother's before). At every step the number of cells is the
    initial number + divisions - removals and no removed cell is alive (``MembershipCheck``).
    A ``NumericalInstabilityError`` or
    ``PluginError`` of the simulation itself propagates unchanged.

    ``shrink=True`` lets hypothesis shrink a failing example to a minimal one (slower).
    """
    try:
        from hypothesis import HealthCheck, Phase, given, settings
        from hypothesis import strategies as st
    except ImportError as exc:  # pragma: no cover - hypothesis is in the [test] extra
        raise ImportError("cellsheet.testing.check_rule needs hypothesis: "
                          "pip install 'cellsheet[test]'") from exc
    from . import strategies

    scene_st = scenes if scenes is not None else strategies.scenes(steps=steps)
    tissue_st = tissues if tissues is not None else strategies.positions()
    phases = [Phase.explicit, Phase.generate] + ([Phase.shrink] if shrink else [])

    @settings(max_examples=examples, deadline=None, database=None, derandomize=True,
              phases=phases, report_multiple_bugs=False, print_blob=False,
              suppress_health_check=list(HealthCheck))
    @given(data=scene_st, tissue=st.one_of(st.none(), tissue_st))
    def check_rule_example(data, tissue):
        run_rule_case(rule, data, tissue, steps=steps, momentum=momentum, registry=registry)

    check_rule_example()

