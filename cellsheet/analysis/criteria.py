"""The rules the rows of the results table are judged by. Each criterion is one small object:
``criterion(measured)`` judges a ``metrics.Measured`` and ``str(criterion)`` is the rule as
the table prints it, both from the same parameters, so the printed rule cannot drift from the
judgement.

A criterion reads the row's ensemble mean or, with ``on``, one of the further values the
row's metric measured (``measured.judged[on]``; ``on`` is also how the rule names it). It
returns True (the row agrees), False (it differs) or None when a value it needs is missing
or not a finite number (the row is then n/a, never "differs"). Edges are compared with a
slack of 1e-9 so that round-off never decides: a closed edge takes values within 1e-9 of it,
an open edge refuses them.
"""

from __future__ import annotations

import math

import attrs
import numpy as np

from .metrics import Windows, front_is_lowest
from .profiles import NBINS, bin_centres

SLACK = 1e-9


def _num(x: float) -> str:
    """A number as the rules print it: shortest form, a real minus sign."""
    return f"{x:g}".replace("-", "−")


def _pct(x: float) -> str:
    return f"{_num(x * 100)} %"


def _value(m, on):
    v = m.mean if on is None else m.judged.get(on)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _subject(on) -> str:
    return f"{on} " if on else ""


class Criterion:
    """Base of the rules: ``__call__`` judges, ``__str__`` prints."""

    on: str | None = None

    def __call__(self, m) -> bool | None:  # pragma: no cover - every rule overrides it
        raise NotImplementedError

    def __and__(self, other: Criterion) -> All:
        return All((self, other))


@attrs.frozen
class Within(Criterion):
    """|value − target| ≤ tolerance: ``rel`` (a fraction of the target) or ``abs``."""

    target: float
    rel: float | None = None
    abs: float | None = None
    on: str | None = None

    def __attrs_post_init__(self):
        if (self.rel is None) == (self.abs is None):
            raise ValueError("Within needs exactly one of rel and abs")

    @property
    def bounds(self) -> tuple[float, float]:
        tol = self.rel * abs(self.target) if self.rel is not None else self.abs
        return self.target - tol, self.target + tol

    def __call__(self, m) -> bool | None:
        v = _value(m, self.on)
        if v is None:
            return None
        lo, hi = self.bounds
        return lo - SLACK <= v <= hi + SLACK

    def __str__(self) -> str:
        if self.rel is not None:
            lo, hi = self.bounds
            return (f"{_subject(self.on)}within ±{_pct(self.rel)} of {_num(self.target)} "
                    f"({_num(lo)}–{_num(hi)})")
        return f"{_subject(self.on)}within ±{_num(self.abs)} of {_num(self.target)}"


@attrs.frozen
class Between(Criterion):
    """lo ≤ value ≤ hi; an open end excludes its edge; ``widen`` moves both ends out (the
    rule prints the interval before widening too)."""

    lo: float
    hi: float
    open_lo: bool = False
    open_hi: bool = False
    widen: float = 0.0
    on: str | None = None

    def __call__(self, m) -> bool | None:
        v = _value(m, self.on)
        if v is None:
            return None
        lo, hi = self.lo - self.widen, self.hi + self.widen
        above = v > lo + SLACK if self.open_lo else v >= lo - SLACK
        below = v < hi - SLACK if self.open_hi else v <= hi + SLACK
        return above and below

    def __str__(self) -> str:
        lo, hi = self.lo - self.widen, self.hi + self.widen
        text = (f"{_subject(self.on)}in {'(' if self.open_lo else '['}{_num(lo)}, {_num(hi)}"
                f"{')' if self.open_hi else ']'}")
        if self.widen:
            text += f" ({_num(self.lo)}–{_num(self.hi)} widened by {_num(self.widen)} each side)"
        return text


@attrs.frozen
class AtLeast(Criterion):
    """value ≥ least (``percent``: printed as a percentage; ``unit`` after the number)."""

    least: float
    on: str | None = None
    percent: bool = False
    unit: str = ""

    def __call__(self, m) -> bool | None:
        v = _value(m, self.on)
        return None if v is None else v >= self.least - SLACK

    def __str__(self) -> str:
        x = _pct(self.least) if self.percent else _num(self.least)
        return f"{_subject(self.on)}≥ {x}{self.unit}"


@attrs.frozen
class AtMost(Criterion):
    """value ≤ most; ``absolute``: |value| ≤ most (printed |on|)."""

    most: float
    on: str | None = None
    absolute: bool = False
    percent: bool = False
    unit: str = ""

    def __call__(self, m) -> bool | None:
        v = _value(m, self.on)
        if v is None:
            return None
        return (abs(v) if self.absolute else v) <= self.most + SLACK

    def __str__(self) -> str:
        x = _pct(self.most) if self.percent else _num(self.most)
        name = f"|{self.on}| " if self.absolute and self.on else _subject(self.on)
        return f"{name}≤ {x}{self.unit}"


@attrs.frozen
class SmallChange(Criterion):
    """A relative change small in size: |value| ≤ most (printed as a percentage)."""

    most: float

    def __call__(self, m) -> bool | None:
        v = _value(m, None)
        return None if v is None else abs(v) <= self.most + SLACK

    def __str__(self) -> str:
        return f"|change| ≤ {_pct(self.most)}"


@attrs.frozen
class Decreasing(Criterion):
    """The values ``judged[on]`` (in sweep order) strictly decrease along the sweep."""

    on: str
    over: str  # what the sweep varies, for the text

    def __call__(self, m) -> bool | None:
        vals = m.judged.get(self.on)
        if vals is None or len(vals) < 2 or not np.all(np.isfinite(vals)):
            return None
        return all(a > b for a, b in zip(vals[:-1], vals[1:]))

    def __str__(self) -> str:
        return f"{self.on} strictly decreasing in {self.over}"


@attrs.frozen
class InsideWindow(Criterion):
    """A time strictly inside one of the table's windows (``Windows``; scaled with the runs),
    so a peak found at an end of the window, where the values still rise, does not count."""

    window: str = "early"
    on: str | None = None

    def __call__(self, m) -> bool | None:
        v = _value(m, self.on)
        if v is None or m.windows is None:
            return None
        lo, hi = getattr(m.windows, self.window)
        return lo + SLACK < v < hi - SLACK

    def __str__(self) -> str:
        lo, hi = getattr(Windows(), self.window)
        return f"{_subject(self.on)}inside ({_num(lo)}, {_num(hi)}) hr, not at its end"


@attrs.frozen
class FrontLowest(Criterion):
    """The front bin of the profile ``judged[on]`` is the lowest of bins 1 … 9."""

    on: str = "profile"

    def __call__(self, m) -> bool | None:
        p = m.judged.get(self.on)
        return None if p is None else front_is_lowest(p)

    def __str__(self) -> str:
        return "the front bin is the lowest of bins 1–9"


@attrs.frozen
class NotEdgeBin(Criterion):
    """A normalised x (``judged[on]``) in neither the first nor the last bin."""

    on: str

    def __call__(self, m) -> bool | None:
        v = _value(m, self.on)
        if v is None:
            return None
        c = bin_centres(NBINS)
        return bool(c[0] + SLACK < v < c[-1] - SLACK)

    def __str__(self) -> str:
        return f"{self.on} in neither the first nor the last bin"


@attrs.frozen
class Near(Criterion):
    """|judged[on] − judged[other]| ≤ within."""

    on: str
    other: str
    within: float

    def __call__(self, m) -> bool | None:
        a, b = _value(m, self.on), _value(m, self.other)
        if a is None or b is None:
            return None
        return abs(a - b) <= self.within + SLACK

    def __str__(self) -> str:
        return f"{self.on} within ±{_num(self.within)} of {self.other}"


@attrs.frozen
class All(Criterion):
    """Every part holds (None when a part cannot be judged); printed joined by "and", a
    repeated subject said once."""

    parts: tuple

    def __call__(self, m) -> bool | None:
        verdicts = [p(m) for p in self.parts]
        if any(v is None for v in verdicts):
            return None
        return all(verdicts)

    def __and__(self, other: Criterion) -> All:
        return All((*self.parts, other))

    def __str__(self) -> str:
        out, prev = [], None
        for p in self.parts:
            text = str(p)
            if p.on is not None and p.on == prev and text.startswith(p.on + " "):
                text = text[len(p.on) + 1:]
            out.append(text)
            prev = p.on
        return " and ".join(out)
