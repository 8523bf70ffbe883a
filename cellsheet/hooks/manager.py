"""Finding rules (entry points), building the plugin manager of one scene, checking contracts."""

from __future__ import annotations

import functools
import re
from importlib import metadata

import attrs
import pluggy

from ..errors import PluginError
from . import hookspecs

ENTRY_POINT_GROUP = "cellsheet.rules"
SINGLE_PROVIDER = ("cellsheet_integrate", "cellsheet_division_place")


BROKEN: dict[str, str] = {}  # rule name -> why its entry point failed to load


@attrs.frozen
class Provider:
    """One installed distribution's rule of a given name."""

    distribution: str  # its name ('' when the entry point has none)
    version: str
    value: str  # the entry point, "module:Class"
    cls: type

    def describe(self) -> str:
        dist = f"{self.distribution} {self.version}".strip() or "an unnamed distribution"
        return f"{dist} ({self.value})"


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


class Ambiguous:
    """A rule name that more than one installed distribution publishes (a third-party rule
    named like a built-in one, or two packages with one name). It is no rule: a scene that
    uses the name must choose, ``provider = "DISTRIBUTION"`` in its ``[rules.NAME]`` table."""

    def __init__(self, name: str, choices: list[Provider]):
        self.name = name  # cellsheet's own rule first, then by distribution
        self.choices = sorted(choices, key=lambda p: (p.distribution != "cellsheet",
                                                      _canonical(p.distribution)))

    def problem(self) -> str:
        names = " and ".join(p.describe() for p in self.choices)
        options = " or ".join(f'"{p.distribution}"' for p in self.choices if p.distribution)
        return (f"rule '{self.name}' is published by {len(self.choices)} installed "
                f"distributions: {names}; choose one with provider = {options or '...'} in "
                f"[rules.{self.name}]")

    def pick(self, provider: str | None) -> type:
        """The class of the distribution ``provider`` names (``PluginError`` otherwise)."""
        if not provider:
            raise PluginError(self.problem())
        for p in self.choices:
            if _canonical(p.distribution) == _canonical(provider):
                return p.cls
        raise PluginError(f"rule '{self.name}': provider '{provider}' publishes no such rule; "
                          f"installed: {', '.join(p.describe() for p in self.choices)}")

    def __call__(self, *args, **kwargs):  # instantiated without a choice
        raise PluginError(self.problem())

    def __repr__(self) -> str:
        return f"<ambiguous rule {self.name}: {', '.join(p.distribution for p in self.choices)}>"


def resolve(registry: dict, name: str, provider: str | None = None):
    """The class ``registry`` holds under ``name`` (None when it holds none), with the
    ``provider`` choice applied: an ``Ambiguous`` name needs one; for a unique one it must
    name the distribution the rule comes from."""
    cls = registry.get(name)
    if isinstance(cls, Ambiguous):
        return cls.pick(provider)
    if cls is not None and provider:
        dist = rule_distribution(cls)
        if dist and _canonical(dist) != _canonical(provider):
            raise PluginError(f"rule '{name}' comes from {dist}, not from provider "
                              f"'{provider}'")
    return cls


def available_rules() -> dict[str, type]:
    """Every rule class installed under the ``cellsheet.rules`` entry-point group.

    A rule whose module fails to import is left out (and listed in ``BROKEN``) so that one
    broken third-party package does not stop every scene; naming it in a scene is an error
    that quotes the import failure. A name that several distributions publish maps to an
    ``Ambiguous`` (never silently to one of them)."""
    found: dict[str, list[Provider]] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
        except Exception as exc:
            BROKEN[ep.name] = f"{ep.value} failed to load: {type(exc).__name__}: {exc}"
            continue
        dist = getattr(ep, "dist", None)
        found.setdefault(ep.name, []).append(Provider(
            getattr(dist, "name", "") or "", getattr(dist, "version", "") or "", ep.value, cls))
    out = {}
    for name, choices in found.items():
        for p in choices:
            _ORIGIN[p.cls] = p.distribution
        out[name] = choices[0].cls if len(choices) == 1 else Ambiguous(name, choices)
    return out


_ORIGIN: dict[type, str] = {}  # rule class -> the distribution whose entry point named it


def rule_distribution(cls_or_rule) -> str:
    """The distribution a rule (class or object) comes from ('' when unknown)."""
    cls = cls_or_rule if isinstance(cls_or_rule, type) else type(cls_or_rule)
    if cls in _ORIGIN:
        return _ORIGIN[cls]
    try:
        dists = _distributions().get(cls.__module__.split(".")[0], [])
    except Exception:
        return ""
    return dists[0] if dists else ""


def rule_origin(rule) -> str:
    """Where a rule object comes from, for messages: "distribution NAME VERSION", else its
    class."""
    dist = rule_distribution(rule)
    if dist:
        try:
            return f"distribution {dist} {metadata.version(dist)}"
        except Exception:
            return f"distribution {dist}"
    cls = type(rule)
    return f"class {cls.__module__}.{cls.__qualname__}"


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


def providers(pm: pluggy.PluginManager, hook: str, *, wrappers: bool = True) -> list[str]:
    """The rules implementing ``hook`` (without its hook wrappers when ``wrappers`` is false:
    a wrapper provides nothing, it wraps the providers)."""
    return [impl.plugin_name for impl in getattr(pm.hook, hook).get_hookimpls()
            if wrappers or not (impl.wrapper or impl.hookwrapper)]


def check_contracts(pm: pluggy.PluginManager, dividing: bool) -> None:
    """firstresult hooks must have exactly one provider (when the phase runs at all)."""
    for hook in SINGLE_PROVIDER:
        if hook == "cellsheet_division_place" and not dividing:
            continue
        names = providers(pm, hook, wrappers=False)
        if len(names) > 1:
            raise PluginError(f"conflicting rules: {', '.join(sorted(names))} all provide "
                              f"{hook}; enable exactly one")
        if not names:
            hint = {"cellsheet_integrate": "enable an integrator such as 'euler_maruyama'",
                    "cellsheet_division_place": "enable 'division'"}[hook]
            raise PluginError(f"no rule provides {hook}: {hint}")
