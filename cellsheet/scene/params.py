"""Typed, documented parameters: attrs fields whose metadata carry unit, bounds and source.

``param(default, unit=..., min=..., doc=..., source=...)`` declares a field; ``build(cls,
table, key_prefix, locate)`` turns a TOML table into an instance, rejecting unknown keys
(with the near miss), wrong types and out-of-range values with the dotted key and line.
"""

from __future__ import annotations

import difflib
from typing import Any, Callable

import attrs

from ..errors import SceneError

Locate = Callable[[str], "int | None"]


def param(default: Any, *, unit: str = "", doc: str = "", source: str = "",
          min: float | None = None, max: float | None = None, strict_min: bool = False,
          type: type | None = None, choices: tuple | None = None):
    """An attrs field with the metadata the scene validator and the docs use."""
    kind = type or (bool if isinstance(default, bool) else
                    float if isinstance(default, float) else
                    int if isinstance(default, int) else
                    str if isinstance(default, str) else None)
    return attrs.field(default=default, metadata={
        "unit": unit, "doc": doc, "source": source, "min": min, "max": max,
        "strict_min": strict_min, "type": kind, "choices": choices})


def suggest(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def check_value(value: Any, field: attrs.Attribute, key: str, locate: Locate) -> Any:
    """Check one value against its field's metadata; returns the coerced value."""
    meta = field.metadata
    kind = meta.get("type")
    line = locate(key)

    def fail(msg: str):
        raise SceneError(msg, key=key, line=line)

    if value is None and field.default is None:
        return None
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(f"expected a number, got {_describe(value)}")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            fail("expected a finite number")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(f"expected a whole number, got {_describe(value)}")
    elif kind is bool:
        if not isinstance(value, bool):
            fail(f"expected true or false, got {_describe(value)}")
    elif kind is str:
        if not isinstance(value, str):
            fail(f"expected a string, got {_describe(value)}")
    lo, hi = meta.get("min"), meta.get("max")
    if lo is not None and kind in (int, float):
        if value < lo or (meta.get("strict_min") and value == lo):
            fail(f"must be {'>' if meta.get('strict_min') else '>='} {lo}, got {value}")
    if hi is not None and kind in (int, float) and value > hi:
        fail(f"must be <= {hi}, got {value}")
    choices = meta.get("choices")
    if choices and value not in choices:
        fail(f"must be one of {', '.join(map(repr, choices))}, got {value!r}"
             + (suggest(value, choices) if isinstance(value, str) else ""))
    return value


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        return f"a string ({value!r})" if len(value) <= 60 else f"a string ({value[:40]!r}...)"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "a list"
    return f"{type(value).__name__} ({value!r})"


def build(cls, table: dict | None, prefix: str, locate: Locate, *, ignore=()):
    """Instance of attrs class ``cls`` from ``table``; every problem names ``prefix.key``."""
    table = dict(table or {})
    if not isinstance(table, dict):
        raise SceneError(f"expected a table, got {_describe(table)}", key=prefix,
                         line=locate(prefix))
    fields = {f.name: f for f in attrs.fields(cls)}
    kwargs = {}
    for key, value in table.items():
        if key in ignore:
            continue
        dotted = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            raise SceneError("unknown key" + suggest(key, fields), key=dotted,
                             line=locate(dotted))
        kwargs[key] = check_value(value, fields[key], dotted, locate)
    return cls(**kwargs)


def describe_params(cls) -> list[dict]:
    """Rows (name, default, unit, doc, source) for docs and ``cellsheet plugins``."""
    return [{"name": f.name, "default": f.default, **f.metadata} for f in attrs.fields(cls)]


def as_table(obj) -> dict:
    """An attrs instance as a TOML-ready table (None values dropped)."""
    return {k: v for k, v in attrs.asdict(obj, recurse=False).items() if v is not None}
