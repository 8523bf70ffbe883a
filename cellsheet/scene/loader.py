"""Read a scene TOML file into a validated ``Scene``.

Scene files are data: nothing in them is evaluated. ``extends = "base.toml"`` inherits another
scene (tables merge key by key); ``overrides`` are ``dotted.key=value`` strings (the CLI's
``--set``), whose values are read as TOML values (falling back to a plain string).
Every error names the key and, where it comes from a file, the line.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any, Iterable

import attrs

from ..errors import SceneError
from .params import as_table, build, suggest
from .schema import (BoundaryConfig, DomainConfig, InitialConfig, OutputConfig, RuleConfig,
                     RunConfig, Scene)

SECTIONS = {"run": RunConfig, "initial": InitialConfig, "domain": DomainConfig,
            "boundary": BoundaryConfig, "output": OutputConfig}
TOP_LEVEL = set(SECTIONS) | {"rules", "extends"}


class _Locator:
    """Finds the line a dotted key was written on (headers ``[a.b]`` and ``key = ...``)."""

    def __init__(self):
        self.files: list[tuple[str, list[str]]] = []  # most specific first
        self.from_cli: set[str] = set()

    def add(self, source: str, text: str) -> None:
        self.files.append((source, text.splitlines()))

    def __call__(self, dotted: str) -> int | None:
        where = self.where(dotted)
        return where[1] if where else None

    def where(self, dotted: str, only: str | None = None) -> tuple[str, int] | None:
        for source, lines in self.files:
            if only is not None and source != only:
                continue
            table = ""
            for lineno, raw in enumerate(lines, start=1):
                line = raw.split("#", 1)[0].strip()
                m = re.match(r"^\[+\s*([^\]]+?)\s*\]+$", line)
                if m:
                    table = m.group(1).replace('"', "").replace(" ", "")
                    if table == dotted:
                        return source, lineno
                    continue
                m = re.match(r'^"?([A-Za-z0-9_\-\.]+)"?\s*=', line)
                if m:
                    full = f"{table}.{m.group(1)}" if table else m.group(1)
                    if full == dotted:
                        return source, lineno
        return None


def _read_toml(path: Path, locator: _Locator, seen: tuple = ()) -> dict:
    if not path.exists():
        raise SceneError(f"scene file not found: {path}")
    text = path.read_text(encoding="utf-8")
    locator.add(str(path), text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise SceneError(f"not valid TOML: {exc}", source=str(path),
                         line=int(m.group(1)) if m else None) from None
    # a relative positions file is relative to the scene file that names it
    ini = data.get("initial")
    if isinstance(ini, dict) and isinstance(ini.get("file"), str) and ini["file"] \
            and not Path(ini["file"]).is_absolute():
        ini["file"] = str((path.parent / ini["file"]).resolve())
    base = data.pop("extends", None)
    if base is None:
        return data
    here = locator.where("extends", only=str(path))
    line = here[1] if here else None
    if not isinstance(base, str):
        raise SceneError("expected a path string", key="extends", source=str(path), line=line)
    target = path.parent / base
    seen = seen + (path.resolve(),)
    if target.resolve() in seen:
        raise SceneError(f"'extends' makes a cycle through {target}", key="extends",
                         source=str(path), line=line)
    if not target.exists():
        raise SceneError(f"scene file not found: {target}", key="extends", source=str(path),
                         line=line)
    parent = _read_toml(target, locator, seen)
    return _merge(parent, data)


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b.c=value"`` -> (["a", "b", "c"], value)."""
    if "=" not in text:
        raise SceneError(f"--set expects dotted.key=value, got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not re.fullmatch(r"[A-Za-z0-9_\-]+(\.[A-Za-z0-9_\-]+)*", key):
        raise SceneError(f"--set: not a dotted key: {key!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def dotted_items(table: dict, prefix: str = "") -> dict:
    """A nested table as ``{"a.b.c": value}`` (the inverse of how ``--set`` keys nest)."""
    out = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(dotted_items(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def apply_overrides(data: dict, overrides: Iterable[str], locator: _Locator | None = None
                    ) -> dict:
    for text in overrides:
        path, value = parse_override(text)
        node = data
        for part in path[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise SceneError(f"--set: '{part}' is not a table", key=".".join(path))
            node = nxt
        node[path[-1]] = value
        if locator is not None:
            locator.from_cli.add(".".join(path))
    return data


def load_scene(path: str | Path, overrides: Iterable[str] = (), registry: dict | None = None
               ) -> Scene:
    """Load, merge, override and validate a scene file."""
    path = Path(path)
    locator = _Locator()
    data = _read_toml(path, locator)
    apply_overrides(data, overrides, locator)
    return scene_from_dict(data, registry=registry, source=str(path), base_dir=str(path.parent),
                           locator=locator)


def scene_from_dict(data: dict, *, registry: dict | None = None, source: str = "",
                    base_dir: str = ".", locator: _Locator | None = None) -> Scene:
    """Validate a plain dict (as parsed from TOML) into a Scene."""
    from ..hooks.manager import available_rules

    locator = locator or _Locator()

    def locate(key: str):
        return None if key in locator.from_cli else locator(key)

    def from_cli(key: str) -> bool:
        return any(k == key or k.startswith(key + ".") for k in locator.from_cli)

    def err(msg, key):
        where = None if key in locator.from_cli else locator.where(key)
        if where is None and from_cli(key):
            return SceneError(msg, key=key, source="--set")
        src = where[0] if where else source
        return SceneError(msg, key=key, line=where[1] if where else None, source=src or None)

    for key in data:
        if key not in TOP_LEVEL:
            raise err("unknown section" + suggest(key, TOP_LEVEL), key)
    sections = {}
    for name, cls in SECTIONS.items():
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise err("expected a table", name)
        try:
            sections[name] = build(cls, table, name, locate)
        except SceneError as exc:
            raise _with_source(exc, locator, source) from None
    registry = available_rules() if registry is None else registry
    rules_table = data.get("rules", {})
    if not isinstance(rules_table, dict):
        raise err("expected a table of rules", "rules")
    rules = {}
    for name, table in rules_table.items():
        key = f"rules.{name}"
        from ..hooks.manager import BROKEN

        if name not in registry and name in BROKEN:
            raise err(f"rule '{name}' is installed but {BROKEN[name]}", key)
        if name not in registry:
            raise err("unknown rule" + suggest(name, registry) +
                      f"; installed rules: {', '.join(sorted(registry))}", key)
        if not isinstance(table, dict):
            raise err("expected a table (use [rules.NAME])", key)
        enabled = table.get("enabled", True)
        if not isinstance(enabled, bool):
            raise err("expected true or false", key + ".enabled")
        cls = registry[name]
        params_cls = getattr(cls, "Params", None)
        try:
            if params_cls is None:
                extra = [k for k in table if k != "enabled"]
                if extra:
                    raise SceneError(f"rule '{name}' takes no parameters",
                                     key=f"{key}.{extra[0]}", line=locate(f"{key}.{extra[0]}"))
                params = None
            else:
                params = build(params_cls, table, key, locate, ignore=("enabled",))
        except SceneError as exc:
            raise _with_source(exc, locator, source) from None
        resolved = {"enabled": enabled, **(as_table(params) if params is not None else {})}
        rules[name] = RuleConfig(name=name, enabled=enabled, params=params, table=resolved)
    return Scene(rules=rules, source=source, base_dir=base_dir, **sections)


def _with_source(exc: SceneError, locator: _Locator, source: str) -> SceneError:
    if exc.key and exc.key in locator.from_cli:
        return SceneError(exc.args[0].split(": ", 1)[-1], key=exc.key, source="--set")
    if exc.key and exc.source is None:
        where = locator.where(exc.key)
        if where:
            return SceneError(exc.args[0].split(": ", 1)[-1], key=exc.key, line=where[1],
                              source=where[0])
        if exc.key in locator.from_cli:
            return SceneError(exc.args[0].split(": ", 1)[-1], key=exc.key, source="--set")
    return exc


def scene_to_dict(scene: Scene) -> dict:
    """The fully resolved scene (defaults filled) as a TOML-ready dict."""
    out = {name: as_table(getattr(scene, name)) for name in SECTIONS}
    out["rules"] = {name: dict(rule.table) for name, rule in scene.rules.items()}
    return out


def scene_to_toml(scene: Scene) -> str:
    import tomli_w

    return tomli_w.dumps(scene_to_dict(scene))


def replace(scene: Scene, **sections) -> Scene:
    """A copy of the scene with whole sections replaced (``run=RunConfig(...)``)."""
    return attrs.evolve(scene, **sections)
