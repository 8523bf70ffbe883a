"""The conditions the results table reads and how it finds them: a condition is a stored scene
and its runs (``ConditionRuns``); the reference (the paper's κ ≠ 0, R_d = 5.2 µm, β = 0.16), a
sweep over one scene value, the full-model partner of a κ = 0 condition and the lower-density
variant of the reference are picked by comparing the stored scenes value by value (seed and
output path aside)."""

from __future__ import annotations

import attrs

R_D = "rules.area_gate.R_d"
BETA = "rules.alignment.beta"
MEAN_AREA = "initial.mean_area"
REFERENCE_SCENE = {R_D: 5.2, BETA: 0.16}
_IGNORED = ("run.seed", "output.path")


@attrs.define
class ConditionRuns:
    """One condition: its name (``family/cNN``), label, stored scene (a dict) and runs (each
    with ``seed`` and the attributes ``metrics.run_metrics`` reads)."""

    name: str
    label: str
    scene: dict
    runs: list

    @property
    def title(self) -> str:
        """How the table names it: ``R_d/c01 (R_d=5.2)``."""
        return f"{self.name} ({self.label})"


def dotted(scene: dict) -> dict:
    from ..scene import dotted_items

    return dotted_items(scene)


def kappa(scene: dict) -> float:
    """κ of a stored scene: 0 when the propulsion rule is absent or switched off."""
    p = scene.get("rules", {}).get("propulsion")
    if p is None or not p.get("enabled", True):
        return 0.0
    return float(p.get("kappa", 1.0))


def scene_distance(a: dict, b: dict, also_ignore=()) -> int:
    """Number of scene values (dotted keys) in which two scenes differ, seed and output path
    aside, and any key starting with one of ``also_ignore``."""
    la, lb = dotted(a), dotted(b)
    keys = {k for k in set(la) | set(lb)
            if k not in _IGNORED and not any(k.startswith(p) for p in also_ignore)}
    return sum(1 for k in keys if la.get(k) != lb.get(k))


def _close(a, b) -> bool:
    try:
        return a is not None and abs(float(a) - float(b)) < 1e-9
    except (TypeError, ValueError):
        return False


def reference_condition(conds: list) -> ConditionRuns | None:
    """The paper's reference (κ ≠ 0, R_d = 5.2 µm, β = 0.16): the first such condition; else
    the first κ ≠ 0 condition; else the first."""
    if not conds:
        return None
    full = [c for c in conds if kappa(c.scene) != 0.0]
    for c in full:
        d = dotted(c.scene)
        if all(_close(d.get(k), v) for k, v in REFERENCE_SCENE.items()):
            return c
    return (full or conds)[0]


def sweep_group(conds: list, key: str, reference=None) -> list:
    """κ ≠ 0 conditions that differ from each other only in ``key``, one per value, sorted by
    it: the largest such group (ties: the one holding ``reference``, then the first)."""
    full = [c for c in conds if kappa(c.scene) != 0.0 and key in dotted(c.scene)]
    best: list = []
    for c in full:
        group = [d for d in full if scene_distance(c.scene, d.scene, also_ignore=(key,)) == 0]
        by_value: dict = {}
        for d in group:
            by_value.setdefault(float(dotted(d.scene)[key]), d)
        g = [by_value[v] for v in sorted(by_value)]
        if len(g) > len(best) or (len(g) == len(best) and reference is not None
                                  and reference in g and reference not in best):
            best = g
    return best if len(best) >= 2 else []


def kappa_partner(conds: list, zero) -> ConditionRuns | None:
    """The full-model condition whose scene differs least from the κ = 0 condition ``zero``
    (the propulsion rule's own settings aside)."""
    full = [d for d in conds if kappa(d.scene) != 0.0]
    if not full:
        return None
    return min(full, key=lambda d: scene_distance(zero.scene, d.scene,
                                                  also_ignore=("rules.propulsion.",)))


def low_density_condition(conds: list, ref) -> ConditionRuns | None:
    """The condition that differs from ``ref`` only in a larger ``initial.mean_area`` (the
    smallest such); None without one."""
    if ref is None:
        return None
    a_ref = dotted(ref.scene).get(MEAN_AREA)
    best = None
    for c in conds:
        a = dotted(c.scene).get(MEAN_AREA)
        if c is ref or a is None or a_ref is None or not float(a) > float(a_ref):
            continue
        if scene_distance(ref.scene, c.scene, also_ignore=(MEAN_AREA, "domain.height")) == 0:
            best = c if best is None or float(a) < float(dotted(best.scene)[MEAN_AREA]) else best
    return best


def group_title(g: list, key: str) -> str:
    """How the table names a sweep: ``R_d/c00 / R_d/c01 (R_d = 4.8, 5.2)``."""
    short = key.rsplit(".", 1)[-1]
    vals = ", ".join(f"{dotted(c.scene)[key]:g}" for c in g)
    return f"{' / '.join(c.name for c in g)} ({short} = {vals})"
