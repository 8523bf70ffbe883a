"""Finding rules (entry points), building the plugin manager of one scene, checking contracts."""

from __future__ import annotations

import functools
from importlib import metadata

import pluggy

from ..errors import PluginError
from . import hookspecs

ENTRY_POINT_GROUP = "cellsheet.rules"
SINGLE_PROVIDER = ("cellsheet_integrate", "cellsheet_division_place")


BROKEN: dict[str, str] = {}  # rule name -> why its entry point failed to load


def available_rules() -> dict[str, type]:
    """Every rule class installed under the ``cellsheet.rules`` entry-point group.

    A rule whose module fails to import is left out (and listed in ``BROKEN``) so that one
    broken third-party package does not stop every scene; naming it in a scene is an error
    that quotes the import failure."""
    found = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            found[ep.name] = ep.load()
        except Exception as exc:
            BROKEN[ep.name] = f"{ep.value} failed to load: {type(exc).__name__}: {exc}"
    return found


@functools.lru_cache(maxsize=None)
def _distributions() -> dict:
    return metadata.packages_distributions()


def rule_version(obj) -> str:
    """Version of the distribution a rule comes from ('' when unknown)."""
    module = type(obj).__module__.split(".")[0]
    try:
        dists = _distributions().get(module, [])
        return metadata.version(dists[0]) if dists else ""
    except Exception:
        return ""


def make_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    return pm


def check_pending(pm: pluggy.PluginManager) -> None:
    """A method named like a hook (``cellsheet_...``) that matches no hook is a typo."""
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        raise PluginError(f"{exc} (known hooks: see `cellsheet plugins`)") from None


def register(pm: pluggy.PluginManager, rule, name: str | None = None) -> None:
    name = name or getattr(rule, "name", None) or type(rule).__name__
    if pm.has_plugin(name):
        raise PluginError(f"two rules are named '{name}'")
    try:
        pm.register(rule, name=name)
    except pluggy.PluginValidationError as exc:
        raise PluginError(f"rule '{name}' breaks the hook contract: {exc}") from None


def providers(pm: pluggy.PluginManager, hook: str) -> list[str]:
    return [impl.plugin_name for impl in getattr(pm.hook, hook).get_hookimpls()]


def check_contracts(pm: pluggy.PluginManager, dividing: bool) -> None:
    """firstresult hooks must have exactly one provider (when the phase runs at all)."""
    for hook in SINGLE_PROVIDER:
        if hook == "cellsheet_division_place" and not dividing:
            continue
        names = providers(pm, hook)
        if len(names) > 1:
            raise PluginError(f"conflicting rules: {', '.join(sorted(names))} all provide "
                              f"{hook}; enable exactly one")
        if not names:
            hint = {"cellsheet_integrate": "enable an integrator such as 'euler_maruyama'",
                    "cellsheet_division_place": "enable 'division'"}[hook]
            raise PluginError(f"no rule provides {hook}: {hint}")
