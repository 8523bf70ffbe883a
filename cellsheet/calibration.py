"""Calibration: scene values whose ensembles reproduce target observables
(``cellsheet calibrate SCENE --targets TARGETS.toml --param KEY=LO:HI[:log] [--param ...] -o DIR``;
docs/calibration.md).

A *trial* gives every ``--param`` a value. It runs K seeds of the scene with those values (the
seeds of ``cellsheet ensemble``: run k gets seed k of ``SeedSequence(run.seed)``, so trials are
paired), under every *condition* the targets name (the scene itself, ``base``, and variants of
it), for ``--horizon`` hours. Each run's per-run metrics are those of the results table
(``cellsheet.analysis.metrics.run_metrics``); a target compares the ensemble mean of one of
them (or a ratio or relative change of two conditions' means) with a value, and the loss is

    Σ_targets ((ensemble value − value) / tolerance)²,

or, for a band target (``min`` and/or ``max`` instead of ``value``), the squared distance to
the band in tolerances (zero inside it).

The search is optuna's TPE sampler, through its ask/tell interface: P trials are in flight
(``--in-flight``), each run is one Dask task. Trials are told in the order they were asked,
and trial i is asked right after trial i − P is told, with a sampler seeded from
(``--seed``, i); so what each trial sees (the finished trials and the ones still running) and
hence every number of the study depend on the seed and P, never on the number of workers or
on which run finishes first. The study lives in optuna's journal storage in DIR: running the
same command again continues it (finished trials are kept, trials that were running are run
again with their parameters, new ones up to ``--trials``), and yields the same study as an
uninterrupted run.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import time
import tomllib
import uuid
import warnings
from pathlib import Path

import attrs
import numpy as np

from .errors import CalibrationError, CellsheetError, EnsembleError, SceneError

STUDY_NAME = "calibration"
JOURNAL = "study.journal"
BASE = "base"  # the condition of the scene itself
DEFAULT_IN_FLIGHT = 4
DEFAULT_STARTUP = 10  # random trials before TPE takes over (optuna's default)
FORBIDDEN = {"run.seed": "run seeds are those of the ensemble (seed k of the scene's run.seed)",
             "run.steps": "the run length is the scene's run.steps or --horizon",
             "output.": "each run writes its own file"}
TARGET_KEYS = {"observable", "value", "min", "max", "tolerance", "condition", "relative_to",
               "change_from", "undefined"}
RESERVED_COLUMNS = {"trial", "state", "loss", "seconds", "error"}
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*")


# -- parameters ---------------------------------------------------------------------------------
@attrs.frozen
class Param:
    """One calibrated scene value, ``KEY=LO:HI[:log]``."""

    key: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    def distribution(self):
        from optuna.distributions import FloatDistribution, IntDistribution

        if self.integer:
            return IntDistribution(int(self.low), int(self.high), log=self.log)
        return FloatDistribution(float(self.low), float(self.high), log=self.log)

    def override(self, value) -> str:
        return f"{self.key}={int(value)}" if self.integer else f"{self.key}={float(value)!r}"

    def as_dict(self) -> dict:
        return {"key": self.key, "low": self.low, "high": self.high, "log": self.log,
                "integer": self.integer}


def _forbidden(key: str) -> str | None:
    for k, why in FORBIDDEN.items():
        if key == k or (k.endswith(".") and key.startswith(k)):
            return why
    return None


def parse_param(text: str, scene_values: dict) -> Param:
    """``"rules.pair_potential.U0=100:400"`` (``:log`` for a log-uniform range) against the
    scene's dotted values: the key must exist and be a number."""
    from .scene.params import suggest

    def fail(msg, key=None):
        return CalibrationError(msg, key=key, source="--param")

    if "=" not in text:
        raise fail(f"expected KEY=LO:HI[:log], got {text!r}")
    key, spec = (s.strip() for s in text.split("=", 1))
    if key not in scene_values:
        raise fail("not a key of the scene" + suggest(key, scene_values), key)
    why = _forbidden(key)
    if why:
        raise fail(f"cannot be calibrated: {why}", key)
    current = scene_values[key]
    if isinstance(current, bool) or not isinstance(current, (int, float)):
        raise fail(f"not a number (the scene has {current!r})", key)
    parts = spec.split(":")
    log = False
    if len(parts) == 3:
        if parts[2].strip() != "log":
            raise fail(f"expected LO:HI or LO:HI:log, got {spec!r}", key)
        log = True
    elif len(parts) != 2:
        raise fail(f"expected LO:HI or LO:HI:log, got {spec!r}", key)
    integer = isinstance(current, int)
    try:
        lo, hi = (int(p) if integer else float(p) for p in parts[:2])
    except ValueError:
        kind = "integers (the scene's value is an integer)" if integer else "numbers"
        raise fail(f"LO and HI must be {kind}, got {spec!r}", key) from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise fail(f"LO and HI must be finite, got {spec!r}", key)
    if not lo < hi:
        raise fail(f"LO must be below HI, got {spec!r}", key)
    if log and lo <= 0:
        raise fail(f"a log range needs LO > 0, got {spec!r}", key)
    return Param(key, lo, hi, log, integer)


# -- observables --------------------------------------------------------------------------------
def observables() -> dict:
    """The per-run metrics a target can name: name -> None (a number) or the length of a
    profile (index it: ``area_profile[9]``). Taken from ``run_metrics`` itself."""
    from types import SimpleNamespace

    from .analysis.metrics import Windows, run_metrics
    from .analysis.series import TimeSeries

    z = np.zeros(2)
    rd = SimpleNamespace(series=TimeSeries(np.array([0.0, 1.0]), np.array([0, 1]), *[z] * 6),
                         profiles={}, polarity=None, births=None)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        m = run_metrics(rd, Windows())
    return {k: (len(v) if np.ndim(v) else None) for k, v in m.items()}


_OBSERVABLE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(-?\d+)\])?$")


# -- targets ------------------------------------------------------------------------------------
@attrs.frozen
class Condition:
    name: str
    set: tuple  # "dotted.key=value" overrides on top of the scene and the trial's values


@attrs.frozen
class Target:
    name: str
    observable: str  # as written, e.g. "area_profile[9]"
    metric: str  # the run_metrics key
    index: int | None  # into a profile
    condition: str
    relation: str  # "value", "relative_to" or "change_from"
    other: str | None  # the condition of the denominator
    value: float  # NaN for a band target (min and/or max)
    tolerance: float
    low: float = -math.inf  # a band target: no loss inside [low, high]
    high: float = math.inf
    undefined: float = math.nan  # the value scored when the observable is undefined

    @property
    def band(self) -> bool:
        return not math.isfinite(self.value)

    def term(self, q: float) -> float:
        """This target's part of the loss for the ensemble value ``q``."""
        if not self.band:
            return ((q - self.value) / self.tolerance) ** 2
        if self.low <= q <= self.high:
            return 0.0
        edge = self.low if q < self.low else self.high
        return ((q - edge) / self.tolerance) ** 2

    def criterion(self) -> str:
        """The target as text: "4 ± 0.2", "≥ 1.5 (± 0.3)", "in [2, 3] (± 0.5)"."""
        if not self.band:
            return f"{self.value:g} ± {self.tolerance:g}"
        if math.isfinite(self.low) and math.isfinite(self.high):
            return f"in [{self.low:g}, {self.high:g}] (± {self.tolerance:g})"
        if math.isfinite(self.low):
            return f"≥ {self.low:g} (± {self.tolerance:g})"
        return f"≤ {self.high:g} (± {self.tolerance:g})"

    def describe(self) -> str:
        where = "" if self.condition == BASE and self.relation == "value" else \
            f" at {self.condition}"
        if self.relation == "relative_to":
            return f"{self.observable}{where} / at {self.other}"
        if self.relation == "change_from":
            return f"({self.observable}{where} − at {self.other}) / at {self.other}"
        return f"{self.observable}{where}"

    def as_dict(self) -> dict:
        d = {"name": self.name, "observable": self.observable, "condition": self.condition,
             "tolerance": self.tolerance}
        if self.band:
            d.update({k: v for k, v in (("min", self.low), ("max", self.high))
                      if math.isfinite(v)})
        else:
            d["value"] = self.value
        if math.isfinite(self.undefined):
            d["undefined"] = self.undefined
        if self.relation != "value":
            d[self.relation] = self.other
        return d


@attrs.frozen
class Targets:
    path: str
    conditions: dict  # name -> Condition: those the targets use (base, the scene, first)
    targets: tuple

    def as_dict(self) -> dict:
        return {"conditions": {n: list(c.set) for n, c in self.conditions.items()},
                "targets": [t.as_dict() for t in self.targets]}


def load_targets(path, scene=None, overrides=()) -> Targets:
    """Read and check a targets file (docs/calibration.md). ``scene`` (a path): also check
    that every condition's ``set`` gives a valid scene. Errors name the file, line and key."""
    from .scene.loader import _Locator
    from .scene.params import suggest

    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"targets file not found: {path}")
    text = path.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise CalibrationError(f"not valid TOML: {exc}", source=str(path),
                               line=int(m.group(1)) if m else None) from None
    locator = _Locator()
    locator.add(str(path), text)

    def fail(msg, key):
        line = None
        k = key
        while k and line is None:  # the key's own line, else its table's
            line = locator(k)
            k = k.rpartition(".")[0]
        if line is None:  # a section known only by its subtables: [name.sub]
            head = re.compile(r"^\s*\[+\s*" + re.escape(key) + r"\s*[.\]]")
            line = next((n for n, raw in enumerate(text.splitlines(), 1) if head.match(raw)),
                        None)
        return CalibrationError(msg, key=key, line=line, source=str(path))

    for key in data:
        if key not in ("conditions", "targets"):
            raise fail("unknown section" + suggest(key, ["conditions", "targets"]) +
                       "; a targets file has [conditions.NAME] and [targets.NAME] tables", key)
    conds_raw = data.get("conditions", {})
    if not isinstance(conds_raw, dict):
        raise fail("expected tables [conditions.NAME]", "conditions")
    conditions = {BASE: Condition(BASE, ())}
    for name, table in conds_raw.items():
        key = f"conditions.{name}"
        if name == BASE:
            raise fail(f"'{BASE}' is the scene itself and cannot be redefined", key)
        if not _NAME.fullmatch(name):
            raise fail("a condition name is a letter followed by letters, digits, _ or -", key)
        if not isinstance(table, dict):
            raise fail("expected a table with set = [\"dotted.key=value\", ...]", key)
        for k in table:
            if k != "set":
                raise fail("unknown key" + suggest(k, ["set"]) + "; a condition has only 'set'",
                           f"{key}.{k}")
        sets = table.get("set", [])
        if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
            raise fail('expected a list of "dotted.key=value" strings', f"{key}.set")
        from .scene import parse_override

        for s in sets:
            try:
                dotted = ".".join(parse_override(s)[0])
            except SceneError as exc:
                raise fail(str(exc).replace("--set: ", "").replace("--set expects", "expected"),
                           f"{key}.set") from None
            why = _forbidden(dotted)
            if why:
                raise fail(f"cannot set {dotted}: {why}", f"{key}.set")
        conditions[name] = Condition(name, tuple(sets))

    tg_raw = data.get("targets")
    if tg_raw is None:
        raise CalibrationError("no targets: add at least one [targets.NAME] table with "
                               "observable, value and tolerance", source=str(path))
    if not isinstance(tg_raw, dict) or not tg_raw:
        raise fail("expected tables [targets.NAME] with observable, value and tolerance",
                   "targets")
    obs = observables()
    targets = []
    for name, table in tg_raw.items():
        key = f"targets.{name}"
        if not _NAME.fullmatch(name):
            raise fail("a target name is a letter followed by letters, digits, _ or -", key)
        if name in RESERVED_COLUMNS:
            raise fail(f"'{name}' is a column of trials.csv; choose another name", key)
        if not isinstance(table, dict):
            raise fail("expected a table with observable, value and tolerance", key)
        for k in table:
            if k not in TARGET_KEYS:
                raise fail("unknown key" + suggest(k, TARGET_KEYS), f"{key}.{k}")
        for k in ("observable", "tolerance"):
            if k not in table:
                raise fail(f"missing '{k}'", key)
        if "value" in table and ("min" in table or "max" in table):
            raise fail("give a value, or a band with min and/or max, not both", key)
        if not any(k in table for k in ("value", "min", "max")):
            raise fail("missing 'value' (or a band: 'min' and/or 'max')", key)
        text_obs = table["observable"]
        if not isinstance(text_obs, str):
            raise fail("expected the name of a per-run metric, e.g. \"steady_speed\"",
                       f"{key}.observable")
        m = _OBSERVABLE.match(text_obs.strip())
        metric = m.group(1) if m else text_obs
        if not m or metric not in obs:
            scalars = ", ".join(k for k, n in obs.items() if n is None)
            raise fail(f"unknown observable {text_obs!r}" + suggest(metric, obs) +
                       f"; observables: {scalars}; profiles (index them, e.g. "
                       f"area_profile[9]): " + ", ".join(k for k, n in obs.items() if n),
                       f"{key}.observable")
        index = None if m.group(2) is None else int(m.group(2))
        n = obs[metric]
        if n is None and index is not None:
            raise fail(f"{metric} is a number, not a profile: drop [{index}]",
                       f"{key}.observable")
        if n is not None:
            if index is None:
                raise fail(f"{metric} is a profile of {n} bins: pick one, e.g. "
                           f"{metric}[{n - 1}]", f"{key}.observable")
            if not 0 <= index < n:
                raise fail(f"index {index} outside the {n} bins of {metric} (0 to {n - 1})",
                           f"{key}.observable")
        nums = {"value": math.nan, "min": -math.inf, "max": math.inf}
        for k in [k for k in ("value", "min", "max", "tolerance") if k in table]:
            v = table[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise fail(f"expected a finite number, got {v!r}", f"{key}.{k}")
            nums[k] = float(v)
        if nums["tolerance"] <= 0:
            raise fail(f"must be > 0, got {table['tolerance']!r}", f"{key}.tolerance")
        undefined = math.nan
        if "undefined" in table:
            v = table["undefined"]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise fail(f"expected a finite number, got {v!r}", f"{key}.undefined")
            undefined = float(v)
        if nums["min"] > nums["max"]:
            raise fail(f"min {nums['min']:g} is above max {nums['max']:g}", f"{key}.min")
        cond = table.get("condition", BASE)
        for k in ("condition", "relative_to", "change_from"):
            if k in table:
                v = table[k]
                if not isinstance(v, str) or v not in conditions:
                    raise fail(f"unknown condition {v!r}" + suggest(str(v), conditions) +
                               f"; conditions: {', '.join(conditions)}", f"{key}.{k}")
        if "relative_to" in table and "change_from" in table:
            raise fail("give relative_to or change_from, not both", key)
        relation = next((k for k in ("relative_to", "change_from") if k in table), "value")
        other = table.get(relation) if relation != "value" else None
        if other is not None and other == cond:
            raise fail(f"{relation} names the target's own condition '{cond}'",
                       f"{key}.{relation}")
        targets.append(Target(name, text_obs.strip(), metric, index, cond, relation, other,
                              nums["value"], nums["tolerance"], nums["min"], nums["max"],
                              undefined))
    used = {t.condition for t in targets} | {t.other for t in targets if t.other}
    kept = {n: c for n, c in conditions.items() if n in used}
    if scene is not None:
        from .scene import load_scene

        for c in kept.values():
            if not c.set:
                continue
            try:
                load_scene(scene, list(overrides) + list(c.set))
            except SceneError as exc:
                msg = str(exc).split(": ", 1)[-1] if exc.source == "--set" else str(exc)
                raise fail(f"{exc.key}: {msg}" if exc.key else msg,
                           f"conditions.{c.name}.set") from None
    return Targets(str(path), kept, tuple(targets))


# -- evaluating a trial -------------------------------------------------------------------------
def _mean(values) -> float:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else math.nan


def run_value(metrics: dict, target: Target) -> float:
    v = metrics.get(target.metric)
    if target.index is not None and v is not None:
        v = v[target.index]
    return math.nan if v is None else float(v)


def evaluate(targets: Targets, results: dict, runs: int) -> tuple[float, dict, str | None]:
    """(loss, {target: ensemble value}, error) from ``results[(condition, k)]`` = metrics.
    A target whose value is undefined (NaN in every run, or a zero denominator) is scored at
    its ``undefined`` value when it has one (e.g. no cell large enough for a boundary layer:
    no layer at all), else it makes the trial fail: the error names it."""
    values, loss, error = {}, 0.0, None
    for t in targets.targets:
        def mean(cond):
            return _mean(run_value(results[(cond, k)], t) for k in range(runs))

        a = mean(t.condition)
        if t.relation == "value":
            q = a
        else:
            b = mean(t.other)
            if not (math.isfinite(b) and b != 0):
                q = math.nan
            else:
                q = a / b if t.relation == "relative_to" else (a - b) / b
        if not math.isfinite(q) and math.isfinite(t.undefined):
            q = t.undefined
        values[t.name] = q
        if not math.isfinite(q):
            error = error or (f"target {t.name}: {t.describe()} is undefined (NaN in every run"
                              + (", or a zero denominator" if t.relation != "value" else "")
                              + ")")
        else:
            loss += t.term(q)
    return (loss if error is None else math.nan), values, error


# -- the plan ---------------------------------------------------------------------------------
@attrs.frozen
class Plan:
    scene: str  # absolute path of the scene file
    scene_text: str  # the scene with --set applied, fully resolved (what every run starts from)
    overrides: tuple  # --set
    params: tuple  # Param
    targets: Targets
    runs: int
    seeds: tuple  # run k's seed (cellsheet.ensemble.run_seeds of the scene's run.seed)
    horizon: float | None  # hr; None: the scene's run.steps
    seed: int  # the sampler's
    in_flight: int
    startup: int
    out: Path
    keep_runs: bool = False

    def fingerprint(self) -> dict:
        """What makes two calibrations the same study: a hash per part."""
        scene = tomllib.loads(self.scene_text)
        scene.get("output", {}).pop("path", None)

        def h(obj):
            return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]

        return {"scene": h(scene), "targets": h(self.targets.as_dict()),
                "params": h([p.as_dict() for p in self.params]),
                "settings": h({"runs": self.runs, "horizon": self.horizon, "seed": self.seed,
                               "in_flight": self.in_flight, "startup": self.startup})}

    def config(self) -> dict:
        return {"scene": self.scene, "set": list(self.overrides),
                "targets_file": self.targets.path, **self.targets.as_dict(),
                "params": [p.as_dict() for p in self.params], "runs": self.runs,
                "seeds": list(self.seeds), "horizon": self.horizon, "seed": self.seed,
                "in_flight": self.in_flight, "startup": self.startup}


def plan_calibration(scene, targets, params, *, runs: int, out, horizon: float | None = None,
                     overrides=(), seed: int = 0, in_flight: int = DEFAULT_IN_FLIGHT,
                     startup: int = DEFAULT_STARTUP, keep_runs: bool = False,
                     need_params: bool = True) -> Plan:
    """Check everything (scene, targets, parameter ranges) and fix the study's settings;
    nothing is run. ``params``: ``"KEY=LO:HI[:log]"`` strings or ``Param``."""
    from .ensemble import run_seeds
    from .scene import (dotted_items, load_scene, parse_override, scene_file, scene_to_dict,
                        scene_to_toml)

    scene_path = scene_file(scene).resolve()  # cellsheet:NAME: a packaged scene
    if runs < 1:
        raise CalibrationError("--runs must be >= 1")
    if in_flight < 1:
        raise CalibrationError("--in-flight must be >= 1")
    if startup < 0:
        raise CalibrationError("--startup must be >= 0")
    if not 0 <= int(seed) < 2**63:
        raise CalibrationError(f"--seed must be in [0, 2^63), got {seed}")
    if horizon is not None and not (math.isfinite(horizon) and horizon > 0):
        raise CalibrationError(f"--horizon must be a positive number of hours, got {horizon}")
    for text in overrides:
        key = ".".join(parse_override(text)[0])
        if key in ("run.seed", "output.path"):
            raise CalibrationError(f"cannot be set in a calibration: {_forbidden(key)}",
                                   key=key, source="--set")
    base = load_scene(scene_path, list(overrides))
    values = dotted_items(scene_to_dict(base))
    parsed = [p if isinstance(p, Param) else parse_param(p, values) for p in params]
    if not parsed and need_params:
        raise CalibrationError("give at least one --param KEY=LO:HI")
    keys = [p.key for p in parsed]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise CalibrationError("given twice", key=dup[0], source="--param")
    for p in parsed:  # both ends of the range must make a valid scene
        for v in (p.low, p.high):
            try:
                load_scene(scene_path, list(overrides) + [p.override(v)])
            except SceneError as exc:
                raise CalibrationError(f"{p.key}={v:g} is not a valid value: "
                                       f"{str(exc).split(': ', 1)[-1]}", key=p.key,
                                       source="--param") from None
    tg = targets if isinstance(targets, Targets) else load_targets(targets, scene_path,
                                                                   overrides)
    for c in tg.conditions.values():
        if horizon is not None:
            steps = _steps(load_scene(scene_path, list(overrides) + list(c.set)), horizon)
            if steps < 1:
                raise CalibrationError(f"--horizon {horizon:g} hr is shorter than one step")
    return Plan(str(scene_path), scene_to_toml(base), tuple(overrides), tuple(parsed), tg,
                int(runs), tuple(run_seeds(base.run.seed, runs)), horizon, int(seed),
                int(in_flight), int(startup), Path(out).resolve(), bool(keep_runs))


def _steps(scene, horizon: float | None) -> int:
    return int(scene.run.steps) if horizon is None else int(round(horizon / scene.run.dt))


def run_overrides(plan: Plan, values: dict, condition: str, k: int) -> list[str]:
    """Every override of run k of a trial under a condition, on top of ``plan.scene_text``:
    the trial's values, the condition's ``set``, the run length, seed k; no checkpoints on
    schedule (only the one at the run's end: an interrupted trial is re-run whole)."""
    from .scene import apply_overrides, scene_from_dict

    ov = [p.override(values[p.key]) for p in plan.params]
    ov += list(plan.targets.conditions[condition].set)
    scene = scene_from_dict(apply_overrides(tomllib.loads(plan.scene_text), ov),
                            source=plan.scene, base_dir=str(Path(plan.scene).parent))
    return ov + [f"run.steps={_steps(scene, plan.horizon)}", f"run.seed={plan.seeds[k]}",
                 'output.path=""', "output.checkpoint_every=0"]


# -- one run (on a worker) -------------------------------------------------------------------
def _plain(v):
    """JSON-ready: arrays as lists, NaN as None."""
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def run_one(spec: dict) -> dict:
    """Run one seed of one trial under one condition and return its per-run metrics. A
    model error (a numerical instability, a bad value) is returned, not raised."""
    from .analysis.metrics import REFERENCE_LENGTH, Windows, run_metrics
    from .analysis.rundata import MAP_TIMES, PROFILE_TIMES, load_run
    from .ensemble import worker_threads
    from .runner import prepare_run
    from .scene import apply_overrides, scene_from_dict

    start = time.perf_counter()
    path = Path(spec["h5"])
    out = {"status": "failed", "metrics": None, "error": None, "cells": None,
           "worker": f"{os.uname().nodename}:{os.getpid()}"}
    try:
        scene = scene_from_dict(apply_overrides(tomllib.loads(spec["scene"]),
                                                spec["overrides"]),
                                source=spec["source"], base_dir=spec["base_dir"])
        path.parent.mkdir(parents=True, exist_ok=True)
        run = prepare_run(scene, output=path, overwrite=True)
        worker_threads(run.sim)  # one process per core: its worker's threads, not every core
        summary = run.execute(figure=False)
        # the windows of the results table, scaled to the run's length as for a short run
        w = Windows.for_length(scene.run.steps * scene.run.dt)
        f = w.length / REFERENCE_LENGTH
        rd = load_run(path, times=[t * f for t in PROFILE_TIMES],
                      map_times=[t * f for t in MAP_TIMES], with_maps=False)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            metrics = run_metrics(rd, w)
        out.update(status="done", metrics={k: _plain(v) for k, v in metrics.items()},
                   cells=summary.cells)
    except CellsheetError as exc:
        out["error"] = str(exc)
    finally:
        if not spec.get("keep") and path.exists():
            path.unlink()
    out["seconds"] = round(time.perf_counter() - start, 3)
    return out


# -- the study --------------------------------------------------------------------------------
def _sampler(plan: Plan, number: int):
    """TPE seeded from (seed, trial number): trial i's values depend only on the study so far,
    not on how many trials this process asked before it (so a resumed study is the same)."""
    import optuna

    s = int(np.random.SeedSequence([plan.seed, number]).generate_state(1)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=s, n_startup_trials=plan.startup,
                                          multivariate=True, constant_liar=True)


def _suggest(trial, p: Param):
    """The trial's value of ``p`` (sampled unless it has one)."""
    if p.integer:
        return trial.suggest_int(p.key, int(p.low), int(p.high), log=p.log)
    return trial.suggest_float(p.key, float(p.low), float(p.high), log=p.log)


def _repair_journal(path: Path) -> None:
    """Drop a torn last line (a process killed inside a write): optuna would refuse the
    journal once anything is appended after it."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def _shown(path: Path) -> str:
    """A path for a message: relative to the working directory when inside it."""
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def open_study(plan: Plan):
    """Create the study in ``plan.out`` or load the one there; a study of another calibration
    (scene, targets, params or settings differ) is refused."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    journal = plan.out / JOURNAL
    _repair_journal(journal)
    stale = journal.with_name(journal.name + ".lock")  # optuna's, left by a killed writer
    if stale.is_symlink() or stale.exists():
        stale.unlink()
    storage = JournalStorage(JournalFileBackend(str(journal)))
    fp = plan.fingerprint()
    if STUDY_NAME in optuna.get_all_study_names(storage):
        study = optuna.load_study(study_name=STUDY_NAME, storage=storage,
                                  sampler=_sampler(plan, 0))
        old = study.user_attrs.get("fingerprint")
        if old is None and not study.trials:  # killed right after creating it
            study.set_user_attr("fingerprint", fp)
        elif old != fp:
            parts = [k for k in fp if (old or {}).get(k) != fp[k]]
            raise CalibrationError(
                f"{_shown(plan.out)} holds the study of another calibration ({', '.join(parts)} "
                "differ); use another -o DIR, or remove it to start again")
    else:
        study = optuna.create_study(study_name=STUDY_NAME, storage=storage,
                                    direction="minimize", sampler=_sampler(plan, 0))
        study.set_user_attr("fingerprint", fp)
    return study


@attrs.define
class _Job:
    trial: object  # optuna Trial
    values: dict
    specs: dict  # (condition, k) -> spec
    results: dict = attrs.Factory(dict)
    error: str | None = None  # the trial's values make no valid scene

    @property
    def done(self) -> bool:
        return len(self.results) == len(self.specs)


@attrs.frozen
class CalibrationResult:
    study: object  # optuna Study
    plan: Plan
    ran: int  # trials finished by this call (new, or re-run after an interruption)
    files: tuple = ()

    @property
    def best(self):
        """The best complete trial (an optuna FrozenTrial), or None."""
        done = [t for t in self.study.get_trials(deepcopy=False) if t.value is not None
                and t.state.name == "COMPLETE"]
        return min(done, key=lambda t: (t.value, t.number)) if done else None


def _run_dir(plan: Plan, number: int) -> Path:
    return plan.out / "runs" / f"trial_{number:04d}"


def _run_name(condition: str, k: int) -> str:
    return f"{condition}_r{k:02d}"


def _job(plan: Plan, trial, values: dict) -> _Job:
    specs = {}
    d = _run_dir(plan, trial.number)
    for cond in plan.targets.conditions:
        for k in range(plan.runs):
            try:
                ov = run_overrides(plan, values, cond, k)
            except SceneError as exc:  # e.g. two calibrated values that exclude each other
                return _Job(trial, values, {}, error=f"{cond}: {exc}")
            specs[(cond, k)] = _spec(plan, ov, d / (_run_name(cond, k) + ".h5"))
    return _Job(trial, values, specs)


def _spec(plan: Plan, overrides: list, h5: Path) -> dict:
    """What ``run_one`` needs for one run of the plan's scene with ``overrides``."""
    return {"scene": plan.scene_text, "source": plan.scene,
            "base_dir": str(Path(plan.scene).parent), "overrides": overrides, "h5": str(h5),
            "keep": plan.keep_runs}


def _cached(spec: dict) -> dict | None:
    """A run's metrics from an earlier, interrupted call, when they are of the same run."""
    path = Path(spec["h5"]).with_suffix(".json")
    try:
        stored = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return stored["result"] if stored.get("overrides") == spec["overrides"] else None


def _store(spec: dict, result: dict) -> None:
    path = Path(spec["h5"]).with_suffix(".json")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps({"overrides": spec["overrides"], "result": result}) + "\n")
    os.replace(tmp, path)


def run_calibration(plan: Plan, trials: int, *, client=None, scheduler: str | None = None,
                    workers: int | None = None, progress: bool = False) -> CalibrationResult:
    """Run the study in ``plan.out`` up to ``trials`` finished trials (complete or failed).

    ``client``: an existing ``dask.distributed.Client`` (else one is made: on ``scheduler``,
    or a LocalCluster of ``workers`` processes, default one per core)."""
    import optuna
    from optuna.trial import Trial, TrialState
    from tqdm import tqdm

    from .io.lock import FileLock

    if trials < 1:
        raise CalibrationError("--trials must be >= 1")
    plan.out.mkdir(parents=True, exist_ok=True)
    lock = FileLock(plan.out / "study").acquire()  # one calibration per directory at a time
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    own = bar = None
    futures = {}
    try:
        study = open_study(plan)
        tmp = plan.out / "calibration.json"
        tmp.with_suffix(".json.tmp").write_text(json.dumps(plan.config(), indent=1) + "\n")
        os.replace(tmp.with_suffix(".json.tmp"), tmp)
        existing = study.get_trials(deepcopy=False)
        finished = sum(t.state.is_finished() for t in existing)
        jobs: dict[int, _Job] = {}
        for t in existing:
            if t.state == TrialState.RUNNING:  # interrupted: run again with its values
                # a process killed inside ask() left values unsampled: the sampler seeded
                # for this trial, on the same study, draws what it would have drawn
                study.sampler = _sampler(plan, t.number)
                trial = Trial(study, t._trial_id)
                values = {p.key: _suggest(trial, p) for p in plan.params}
                jobs[t.number] = _job(plan, trial, values)
        state = {"next": len(existing), "told": finished, "ran": 0}
        best = [min((t.value for t in existing if t.state == TrialState.COMPLETE),
                    default=math.nan)]
        import shutil

        size = shutil.get_terminal_size((100, 20))  # tqdm reads 0 x 0 on a bare pty
        bar = tqdm(total=max(trials, finished + len(jobs)), initial=finished, unit="trial",
                   desc="trials", disable=not progress, ncols=min(size.columns or 100, 120),
                   nrows=size.lines or 20)

        def show():
            bar.set_postfix_str(f"best loss {best[0]:.4g}" if math.isfinite(best[0]) else "")

        show()
        dists = {p.key: p.distribution() for p in plan.params}

        def ask():
            # trial i is asked right after trial i - P was told: what it sees is fixed
            while state["next"] < trials and state["next"] < state["told"] + plan.in_flight:
                study.sampler = _sampler(plan, state["next"])
                trial = study.ask(dists)
                state["next"] = trial.number + 1
                jobs[trial.number] = _job(plan, trial, dict(trial.params))
                submit(jobs[trial.number])

        def submit(job):
            for key, spec in job.specs.items():
                got = _cached(spec)
                if got is not None:
                    job.results[key] = got
                    continue
                fut = client.submit(run_one, spec, pure=False,
                                    key=f"cellsheet-trial{job.trial.number:04d}-"
                                        f"{_run_name(*key)}-{uuid.uuid4().hex[:8]}")
                futures[fut] = (job, key)
                pending.add(fut)

        def tell_in_order():
            while jobs and jobs[min(jobs)].done:
                job = jobs.pop(min(jobs))
                loss, vals, error = math.nan, {}, job.error
                if error is None:
                    loss, vals, error = evaluate(plan.targets, {
                        k: (r["metrics"] or {}) for k, r in job.results.items()}, plan.runs)
                    failed = next(((k, r["error"]) for k, r in job.results.items()
                                   if r["status"] != "done"), None)
                    if failed is not None:
                        (cond, k), msg = failed
                        error = f"{_run_name(cond, k)}: {msg}"
                job.trial.set_user_attr("targets", {k: _plain(v) for k, v in vals.items()})
                job.trial.set_user_attr("seconds", round(sum(r.get("seconds", 0.0)
                                                             for r in job.results.values()), 3))
                if error is None:
                    study.tell(job.trial, loss)
                    if not math.isfinite(best[0]) or loss < best[0]:
                        best[0] = loss
                else:
                    job.trial.set_user_attr("error", error)
                    study.tell(job.trial, state=TrialState.FAIL)
                if not plan.keep_runs:
                    for f in _run_dir(plan, job.trial.number).glob("*.h5"):
                        f.unlink(missing_ok=True)
                state["told"] += 1
                state["ran"] += 1
                bar.update(1)
                show()
                write_trials_csv(plan, study)
                ask()

        if not jobs and state["next"] >= trials:
            write_trials_csv(plan, study)
            return CalibrationResult(study, plan, 0)
        from dask.distributed import as_completed

        if client is None:
            from .ensemble import _Cluster

            own = _Cluster(scheduler, workers,
                           plan.in_flight * plan.runs * len(plan.targets.conditions))
            client = own.client
        pending = as_completed(loop=client.loop)
        for job in list(jobs.values()):
            submit(job)
        ask()
        tell_in_order()
        for fut in pending:
            job, key = futures.pop(fut)
            try:
                result = fut.result()
            except Exception as exc:  # the worker died, or a bug: the trial stays to redo
                raise EnsembleError(f"trial {job.trial.number}, run {_run_name(*key)}: "
                                    f"{type(exc).__name__}: {exc}; run the same command "
                                    "again to redo it") from None
            _store(job.specs[key], result)
            job.results[key] = result
            tell_in_order()
        write_trials_csv(plan, study)
    except BaseException:
        if client is not None and futures:
            try:
                client.cancel(list(futures))
            except Exception:
                pass
        raise
    finally:
        if bar is not None:
            bar.close()
        if own is not None:
            own.close()
        optuna.logging.set_verbosity(verbosity)
        lock.release()
    return CalibrationResult(study, plan, state["ran"])


# -- outputs ----------------------------------------------------------------------------------
def trial_rows(plan: Plan, study) -> list[dict]:
    """One dict per trial: trial, state, loss, each parameter, each target's ensemble value,
    seconds (the runs' summed wall time), error."""
    rows = []
    for t in study.get_trials(deepcopy=False):
        r = {"trial": t.number, "state": t.state.name.lower(),
             "loss": t.value if t.state.name == "COMPLETE" else None}
        for p in plan.params:
            r[p.key] = t.params.get(p.key)
        tv = t.user_attrs.get("targets", {})
        for tg in plan.targets.targets:
            r[tg.name] = tv.get(tg.name)
        r["seconds"] = t.user_attrs.get("seconds")
        r["error"] = t.user_attrs.get("error", "")
        rows.append(r)
    return rows


def write_trials_csv(plan: Plan, study) -> Path:
    path = plan.out / "trials.csv"
    rows = trial_rows(plan, study)
    fields = (["trial", "state", "loss"] + [p.key for p in plan.params]
              + [t.name for t in plan.targets.targets] + ["seconds", "error"])
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(fields)
        for r in rows:
            w.writerow(["" if r[f] is None else (repr(float(r[f])) if isinstance(r[f], float)
                                                 else r[f]) for f in fields])
    os.replace(tmp, path)
    return path


def _fmt(v, digits=4) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.{digits}g}"


def summary(plan: Plan, study) -> dict:
    rows = trial_rows(plan, study)
    done = [r for r in rows if r["state"] == "complete"]
    best = min(done, key=lambda r: (r["loss"], r["trial"])) if done else None
    out = {**plan.config(),
           "trials": {"total": len(rows), "complete": len(done),
                      "failed": sum(r["state"] == "fail" for r in rows)},
           "loss": "sum over targets of ((ensemble value - value) / tolerance)^2; a band "
                   "target adds ((distance to [min, max]) / tolerance)^2",
           "best": None}
    if best is not None:
        out["best"] = {
            "trial": best["trial"], "loss": best["loss"],
            "params": {p.key: best[p.key] for p in plan.params},
            "targets": [{**t.as_dict(), "mean": best[t.name],
                         "criterion": t.criterion(),
                         "term": t.term(best[t.name]) if best[t.name] is not None else None}
                        for t in plan.targets.targets]}
    return out


def best_scene_toml(plan: Plan, best: dict) -> str:
    """The scene with the best values, ready for ``cellsheet run`` (its own run.steps)."""
    from .scene import load_scene, scene_to_toml

    values = best["params"]
    scene = load_scene(plan.scene, list(plan.overrides)
                       + [p.override(values[p.key]) for p in plan.params])
    head = [f"# The best trial ({best['trial']}, loss {best['loss']:.4g}) of "
            f"`cellsheet calibrate` on {Path(plan.scene).name}"
            + (f" with --set {' '.join(plan.overrides)}" if plan.overrides else "") + ":"]
    head += [f"#   {p.key} = {values[p.key]!r}" for p in plan.params]
    return "\n".join(head) + "\n\n" + scene_to_toml(scene)


def summary_markdown(s: dict) -> str:
    lines = [f"# Calibration of {Path(s['scene']).name}", ""]
    t = s["trials"]
    horizon = "the scene's run.steps" if s["horizon"] is None else f"{s['horizon']:g} hr"
    lines.append(f"{t['total']} trials ({t['complete']} complete, {t['failed']} failed), "
                 f"{s['runs']} run{'s' * (s['runs'] != 1)} per trial and condition, horizon "
                 f"{horizon}, sampler seed "
                 f"{s['seed']}, {s['in_flight']} trials in flight. Loss: Σ ((ensemble value − "
                 "value) / tolerance)², a band target's distance to its band in tolerances.")
    lines.append("")
    b = s["best"]
    if b is None:
        lines.append("No trial completed.")
        return "\n".join(lines) + "\n"
    lines += [f"Best: trial {b['trial']}, loss {b['loss']:.4g}.", "",
              "| parameter | range | best |", "|---|---|---|"]
    for p in s["params"]:
        rng = f"{p['low']:g} – {p['high']:g}" + (" (log)" if p["log"] else "")
        lines.append(f"| `{p['key']}` | {rng} | {_fmt(b['params'][p['key']], 5)} |")
    lines += ["", "| target | observable | ensemble value | target | term |",
              "|---|---|---|---|---|"]
    for tg in b["targets"]:
        desc = tg["observable"]
        if tg["condition"] != BASE:
            desc += f" at {tg['condition']}"
        if "relative_to" in tg:
            desc += f" / at {tg['relative_to']}"
        if "change_from" in tg:
            desc = f"relative change of {desc} from {tg['change_from']}"
        lines.append(f"| {tg['name']} | {desc.replace('|', chr(92) + '|')} | "
                     f"{_fmt(tg['mean'])} | {tg['criterion']} | "
                     f"{_fmt(tg['term'], 3)} |")
    return "\n".join(lines) + "\n"


def plot_study(plan: Plan, rows: list[dict], path: Path) -> Path:
    """The loss of each trial with the running best, and the loss against each parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    done = [r for r in rows if r["state"] == "complete"]
    n = 1 + len(plan.params)
    cols = min(n, 3)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.6 * nrows), squeeze=False)
    flat = axes.ravel()
    x = [r["trial"] for r in done]
    y = [r["loss"] for r in done]
    positive = bool(y) and min(y) > 0
    ax = flat[0]
    ax.plot(x, y, "o", color="tab:blue", ms=4, label="trial")
    run_best, b = [], math.inf
    for v in y:
        b = min(b, v)
        run_best.append(b)
    if x:
        ax.step(x, run_best, where="post", color="tab:red", label="best so far")
    failed = [r["trial"] for r in rows if r["state"] == "fail"]
    if failed and y:
        ax.plot(failed, [max(y)] * len(failed), "x", color="0.4", label="failed")
    ax.set_xlabel("trial")
    ax.set_ylabel("loss")
    ax.set_title("loss history", fontsize=10)
    if positive:
        ax.set_yscale("log")
    ax.legend(fontsize=8)
    best = min(done, key=lambda r: (r["loss"], r["trial"])) if done else None
    for ax, p in zip(flat[1:], plan.params):
        sc = ax.scatter([r[p.key] for r in done], y, c=x, cmap="viridis", s=16)
        fig.colorbar(sc, ax=ax, label="trial", pad=0.01)
        if best is not None:
            ax.plot([best[p.key]], [best["loss"]], "*", color="tab:red", ms=14,
                    label=f"best: {best[p.key]:.4g}")
            ax.legend(fontsize=8)
        ax.set_xlabel(p.key)
        ax.set_ylabel("loss")
        ax.set_xlim(p.low - 0.02 * (p.high - p.low) if not p.log else p.low / 1.05,
                    p.high + 0.02 * (p.high - p.low) if not p.log else p.high * 1.05)
        if p.log:
            ax.set_xscale("log")
            # a range of less than a decade: plain numbers at a few ticks, none of the
            # overlapping "2×10⁰ 3×10⁰" labels matplotlib gives minor ticks
            ax.xaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        if positive:
            ax.set_yscale("log")
        ax.set_title(f"loss against {p.key.rsplit('.', 1)[-1]}", fontsize=10)
    for ax in flat[n:]:
        ax.set_visible(False)
    fig.suptitle(f"cellsheet calibrate: {Path(plan.scene).name}, {len(rows)} trials", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / (3.6 * nrows)))  # room for the title
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(plan: Plan, study) -> list[Path]:
    """trials.csv, summary.json, summary.md, best_scene.toml and calibration.png in DIR."""
    out = plan.out
    written = [write_trials_csv(plan, study)]
    s = summary(plan, study)
    p = out / "summary.json"
    p.write_text(json.dumps(s, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    written.append(p)
    p = out / "summary.md"
    p.write_text(summary_markdown(s), encoding="utf-8")
    written.append(p)
    if s["best"] is not None:
        p = out / "best_scene.toml"
        p.write_text(best_scene_toml(plan, s["best"]), encoding="utf-8")
        written.append(p)
    written.append(plot_study(plan, trial_rows(plan, study), out / "calibration.png"))
    return written


def calibrate(scene, targets, params, *, trials: int, runs: int, out,
              horizon: float | None = None, overrides=(), seed: int = 0,
              in_flight: int = DEFAULT_IN_FLIGHT, startup: int = DEFAULT_STARTUP,
              keep_runs: bool = False, client=None, scheduler: str | None = None,
              workers: int | None = None, progress: bool = False) -> CalibrationResult:
    """Plan, run (or continue) and write a calibration; see the module's docstring.

    >>> result = calibrate("scene.toml", "targets.toml", ["rules.pair_potential.U0=100:400"],
    ...                    trials=40, runs=4, horizon=20, out="out/cal")
    >>> result.best.params, result.best.value
    """
    plan = plan_calibration(scene, targets, params, runs=runs, out=out, horizon=horizon,
                            overrides=overrides, seed=seed, in_flight=in_flight,
                            startup=startup, keep_runs=keep_runs)
    result = run_calibration(plan, trials, client=client, scheduler=scheduler,
                             workers=workers, progress=progress)
    return attrs.evolve(result, files=tuple(write_outputs(plan, result.study)))


# -- the loss of one scene ---------------------------------------------------------------------
@attrs.frozen
class Score:
    """The loss of a scene as it is (``score_scene``): the same runs, seeds and terms as a
    trial of ``cellsheet calibrate`` with these settings."""

    loss: float
    values: dict  # target name -> ensemble value
    terms: dict  # target name -> its term of the loss
    criteria: dict  # target name -> its criterion, as text
    runs: int
    seconds: float


def score_scene(scene, targets, *, runs: int, horizon: float | None = None, overrides=(),
                workers: int | None = None) -> Score:
    """Run ``runs`` seeds of every condition of ``targets`` on ``scene`` (with ``overrides``)
    and score them: run k has the seed of run k of a calibration trial, so a trial's values
    given as ``overrides`` reproduce its loss, and more runs measure how much it owes to
    its seeds. A run that fails raises ``CalibrationError`` naming it."""
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    with tempfile.TemporaryDirectory(prefix="cellsheet-score-") as tmp:
        plan = plan_calibration(scene, targets, [], runs=runs, out=tmp, horizon=horizon,
                                overrides=overrides, need_params=False)
        specs = {}
        for cond in plan.targets.conditions:
            for k in range(plan.runs):
                specs[(cond, k)] = _spec(plan, run_overrides(plan, {}, cond, k),
                                         Path(tmp) / (_run_name(cond, k) + ".h5"))
        start = time.perf_counter()
        n = max(1, min(len(specs), workers or os.cpu_count() or 1))
        with ProcessPoolExecutor(n) as pool:
            got = dict(zip(specs, pool.map(run_one, specs.values())))
    for (cond, k), r in got.items():
        if r["status"] != "done":
            raise CalibrationError(f"{_run_name(cond, k)} (condition {cond}, seed "
                                   f"{plan.seeds[k]}): {r['error']}")
    loss, values, error = evaluate(plan.targets, {key: (r["metrics"] or {})
                                                  for key, r in got.items()}, plan.runs)
    if error is not None:
        raise CalibrationError(error)
    tg = plan.targets.targets
    return Score(loss, values, {t.name: t.term(values[t.name]) for t in tg},
                 {t.name: t.criterion() for t in tg}, plan.runs,
                 round(time.perf_counter() - start, 1))


def score_cli(args) -> int:
    """``cellsheet score`` (the parser is in cellsheet.cli)."""
    if args.workers is not None and args.workers < 1:
        raise CalibrationError("--workers must be >= 1")
    s = score_scene(args.scene, args.targets, runs=args.runs, horizon=args.horizon,
                    overrides=args.set, workers=args.workers)
    print(f"loss {s.loss:.4g} ({s.runs} run{'s' * (s.runs != 1)} per condition, "
          f"{s.seconds:.0f} s)")
    width = max(len(k) for k in s.values)
    for name, v in s.values.items():
        term = s.terms[name]
        print(f"  {name:<{width}}  {_fmt(v):>8}  target {s.criteria[name]:<18}"
              + (f"  term {term:.3g}" if term > 0 else ""))
    return 0


# -- command line -----------------------------------------------------------------------------
def run_cli(args) -> int:
    """``cellsheet calibrate`` (the parser is in cellsheet.cli)."""
    import signal
    import sys

    if not args.output:
        raise CalibrationError("give the calibration directory with -o DIR")
    if args.workers is not None and args.workers < 1:
        raise CalibrationError("--workers must be >= 1")
    if args.workers is not None and args.scheduler:
        raise CalibrationError("--workers sizes a local cluster; the cluster at --scheduler "
                               "has its own workers")
    plan = plan_calibration(args.scene, args.targets, args.param, runs=args.runs,
                            out=args.output, horizon=args.horizon, overrides=args.set,
                            seed=args.seed, in_flight=args.in_flight, startup=args.startup,
                            keep_runs=args.keep_runs)

    def stop(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)  # SIGTERM stops the cluster like Ctrl-C
    start = time.perf_counter()
    try:
        result = run_calibration(plan, args.trials, scheduler=args.scheduler,
                                 workers=args.workers,
                                 progress=not args.quiet and sys.stderr.isatty())
    except KeyboardInterrupt:
        print(f"cellsheet: interrupted; finished trials are kept, run the same command again "
              f"to continue ({args.output})", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    files = write_outputs(plan, result.study)
    if not args.quiet:
        out = Path(args.output)  # as given: messages name no absolute paths of their own
        s = summary(plan, result.study)
        t = s["trials"]
        print(f"{t['total']} trials in {out} ({result.ran} ran now, "
              f"{t['total'] - result.ran} already done, {t['failed']} failed) in "
              f"{time.perf_counter() - start:.1f} s")
        b = s["best"]
        if b is not None:
            print(f"best: trial {b['trial']}, loss {b['loss']:.4g}")
            for k, v in b["params"].items():
                print(f"  {k} = {v:.6g}")
            for tg in b["targets"]:
                print(f"  {tg['name']}: {_fmt(tg['mean'])} (target {tg['criterion']})")
        print("files: " + ", ".join(str(out / p.name) for p in files))
    rows = trial_rows(plan, result.study)
    if rows and not any(r["state"] == "complete" for r in rows):
        first = next((r for r in rows if r["error"]), None)
        raise CalibrationError(f"no trial of {args.output} completed ({len(rows)} failed"
                               + (f"; first: trial {first['trial']}: {first['error']}"
                                  if first else "") + ")")
    return 0
