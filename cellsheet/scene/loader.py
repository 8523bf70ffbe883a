"""Read a scene TOML file into a validated ``Scene``.

Scene files are data: nothing in them is evaluated. ``extends = "base.toml"`` inherits another
scene (tables merge key by key); ``overrides`` are ``dotted.key=value`` strings (the CLI's
``--set``), whose values are read as TOML values (falling back to a plain string).
Every error names the key and, where it comes from a file, the line.
"""

from __future__ import annotations

import re
import stat
import tomllib
from pathlib import Path
from typing import Any, Iterable

import attrs

from ..errors import SceneError
from .packaged import is_packaged, packaged_path, scene_file
from .params import as_table, build, suggest
from .schema import (BoundaryConfig, DomainConfig, InitialConfig, OutputConfig, RuleConfig,
                     RunConfig, Scene)

SECTIONS = {"run": RunConfig, "initial": InitialConfig, "domain": DomainConfig,
            "boundary": BoundaryConfig, "output": OutputConfig}
TOP_LEVEL = set(SECTIONS) | {"rules", "extends"}
RESERVED = ("enabled", "provider")  # keys of every [rules.NAME] table, not parameters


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


MAX_SCENE_BYTES = 16 * 2**20  # a scene is a page of settings; anything larger is a mistake
MAX_DEPTH = 32  # tables and arrays nested deeper are no scene (and would exhaust the stack)


def _check_file(path: Path) -> None:
    """A ``SceneError`` (without a source) when ``path`` names no regular file of a scene's
    size."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise SceneError(f"scene file not found: {path}") from None
    except OSError as exc:
        raise SceneError(f"cannot read scene file {path}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise SceneError(f"{path} is a directory, not a scene file")
    if not stat.S_ISREG(st.st_mode):  # a device (/dev/zero) or a pipe would be read forever
        raise SceneError(f"{path} is not a regular file; give a TOML scene file")
    if st.st_size > MAX_SCENE_BYTES:
        raise SceneError(f"{path} is {st.st_size} bytes; a scene file is at most "
                         f"{MAX_SCENE_BYTES >> 20} MiB")


def _read_text(path: Path) -> str:
    """The text of a scene file: ``_check_file``'s errors, then one with the file (and line)
    when its bytes are not UTF-8 text."""
    _check_file(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SceneError(f"cannot read scene file {path}: {exc.strerror or exc}") from None
    if b"\0" in data:
        raise SceneError("a binary file, not a TOML scene (it holds NUL bytes)",
                         source=str(path), line=data[:data.index(b"\0")].count(b"\n") + 1)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"not UTF-8 text (byte 0x{data[exc.start]:02x}); a TOML scene file "
                         "is UTF-8", source=str(path),
                         line=data[:exc.start].count(b"\n") + 1) from None


def _too_deep(data: dict) -> str | None:
    """The dotted key of the first value nested more than MAX_DEPTH levels, or None."""
    stack = [(data, "", 0)]
    while stack:
        node, key, depth = stack.pop()
        if depth > MAX_DEPTH:
            return key
        items = node.items() if isinstance(node, dict) else ((None, v) for v in node)
        for k, v in items:
            if isinstance(v, (dict, list)):
                sub = key if k is None else f"{key}.{k}" if key else k  # arrays keep the key
                stack.append((v, sub, depth + 1))
    return None


def _read_toml(path: Path, locator: _Locator, seen: tuple = ()) -> dict:
    text = _read_text(path)
    locator.add(str(path), text)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise SceneError(f"not valid TOML: {exc}", source=str(path),
                         line=int(m.group(1)) if m else None) from None
    except RecursionError:
        raise SceneError(f"tables or arrays nested too deeply (at most {MAX_DEPTH} levels)",
                         source=str(path)) from None
    deep = _too_deep(data)
    if deep is not None:
        where = locator.where(deep, only=str(path))
        raise SceneError(f"nested more than {MAX_DEPTH} levels deep", key=deep or None,
                         source=str(path), line=where[1] if where else None)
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
        raise SceneError("expected a path string (or cellsheet:NAME, a packaged scene)",
                         key="extends", source=str(path), line=line)
    if not base.strip():
        raise SceneError("is empty: name the parent scene file, or remove the line",
                         key="extends", source=str(path), line=line)
    if is_packaged(base):  # cellsheet:NAME, a scene shipped in the package
        try:
            target = packaged_path(base)
        except SceneError as exc:
            raise SceneError(str(exc), key="extends", source=str(path), line=line) from None
    else:
        target = path.parent / base
    seen = seen + (path.resolve(),)
    if target.resolve() in seen:
        raise SceneError(f"'extends' makes a cycle through {target}", key="extends",
                         source=str(path), line=line)
    try:
        _check_file(target)  # what the path names (a directory, a device) is this line's error
    except SceneError as exc:
        raise SceneError(str(exc), key="extends", source=str(path), line=line) from None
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
    except (tomllib.TOMLDecodeError, RecursionError):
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
    """Load, merge, override and validate a scene file (``cellsheet:NAME``: a packaged
    scene)."""
    path = scene_file(path)
    locator = _Locator()
    data = _read_toml(path, locator)
    apply_overrides(data, overrides, locator)
    return scene_from_dict(data, registry=registry, source=str(path), base_dir=str(path.parent),
                           locator=locator)


def scene_from_dict(data: dict, *, registry: dict | None = None, source: str = "",
                    base_dir: str = ".", locator: _Locator | None = None) -> Scene:
    """Validate a plain dict (as parsed from TOML) into a Scene."""
    from ..errors import PluginError
    from ..hooks.manager import available_rules, resolve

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

    deep = _too_deep(data)
    if deep is not None:  # from --set or a stored scene (a file's own is caught as it is read)
        raise err(f"nested more than {MAX_DEPTH} levels deep", deep)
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
    if sections["initial"].kind == "hexagonal":  # what it costs is known before it is built
        from ..limits import check, hexagonal_extent

        def fail(msg, key):
            raise err(msg, key)

        check(sections["boundary"], sections["initial"],
              hexagonal_extent(sections["initial"], sections["domain"]), fail)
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
        provider = table.get("provider", "")
        if not isinstance(provider, str):
            raise err("expected the name of an installed distribution", key + ".provider")
        try:  # a name two distributions publish must say which (docs/plugins.md)
            cls = resolve(registry, name, provider)
        except PluginError as exc:
            raise err(str(exc), key + ".provider" if provider else key) from None
        params_cls = getattr(cls, "Params", None)
        try:
            if params_cls is None:
                extra = [k for k in table if k not in RESERVED]
                if extra:
                    raise SceneError(f"rule '{name}' takes no parameters",
                                     key=f"{key}.{extra[0]}", line=locate(f"{key}.{extra[0]}"))
                params = None
            else:
                params = build(params_cls, table, key, locate, ignore=RESERVED)
        except SceneError as exc:
            raise _with_source(exc, locator, source) from None
        resolved = {"enabled": enabled, **({"provider": provider} if provider else {}),
                    **(as_table(params) if params is not None else {})}
        rules[name] = RuleConfig(name=name, enabled=enabled, params=params, table=resolved,
                                 provider=provider)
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
        if source:  # a stored scene (resume): no lines, but the file it came from
            return SceneError(exc.args[0].split(": ", 1)[-1], key=exc.key, source=source)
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
