"""What accuracy costs in time: every numerical knob of a scene, measured against fine
reference runs (``cellsheet accuracy SCENE.toml -o DIR``; docs/accuracy.md).

A *knob* is one numerical choice with a list of values: the time step (for each integrator),
the integrator at the scene's time step, and the boundary settings ``ghost_spacing``,
``alpha_radius``, ``r_offset``, the Delaunay backend and the way the tessellation is refreshed
(``boundary.tessellation``) at the scene's time step with the reference integrator
(``stochastic_heun``, whose own error there is small, so these rows show what the knob
changes and not the time step's error), and ``tolerance``: adaptive steps (``run.tolerance``,
``cellsheet.stepping``) with each integrator that estimates its error, on the same axes as the
fixed steps. Each value is one *setting* (integrator, dt, extra ``--set`` items); a setting that
two knobs share (Euler at the scene's dt is on the dt curve and on the integrator curve) runs
once. Every setting is measured twice:

- **deterministic**: the scene with noise off (every rule with a ``cellsheet_advance`` hook,
  i.e. ``ou_noise``, disabled) and division off (every rule with a division hook disabled),
  from the scene's initial sheet, run to the horizon T. Its strong error is the RMS over cells
  of |x − x_ref| (minimum image in y) against ``stochastic_heun`` at min(dt)/4. The order of
  convergence of each integrator is the least-squares slope of log(error) against log(dt).
- **stochastic**: the full scene, ``runs`` seeds (seed k as in ``cellsheet ensemble``, so the
  settings are paired: run k starts from the same sheet and noise state everywhere), run to T.
  Observables at T: v̄ = mean |v|, x_b = max x, the profiles A(x) and |γ6(x)| (ten bins). The
  reference ensemble is ``stochastic_heun`` at min(dt) with the same seeds. The weak error is
  the mean over seeds of the paired difference (setting − reference) with a Student-t 95 %
  interval from the spread of the differences; for a profile, the largest bin difference, with
  Bonferroni-corrected intervals over the bins. "Within noise" means every interval covers 0.
  ``spread`` is the standard deviation of the observable over the reference ensemble.

Cost: the wall seconds and the CPU seconds of every run (deterministic: the one run;
stochastic: the mean per run). Runs are single-threaded, so on an idle core the two agree; on a
shared machine the plot and the recommendation use the CPU seconds (``TIME_COLUMN``).

Outputs: ``DIR/accuracy.csv`` (one row per knob value), ``DIR/accuracy.png`` (error against
time, one curve per knob, the Pareto front marked) and ``DIR/summary.json`` (the fitted
orders, the references, the recommendation).
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Callable

import attrs
import numpy as np

from .errors import NumericalInstabilityError, SceneError

DT_LADDER = (0.04, 0.02, 0.01, 0.005, 0.0025, 0.00125)  # hr, halving
# run.tolerance (µm; velocities: tolerance / dt), adaptive steps with each integrator that
# estimates its error (semi_implicit_euler, stochastic_heun)
TOLERANCE_LADDER = (0.03, 0.01, 0.003, 0.001)
DETERMINISTIC_REFINEMENT = 4  # the deterministic reference runs at min(dt) / 4
DEFAULT_HORIZON = 1.0  # hr
DEFAULT_RUNS = 8
CONFIDENCE = 0.95
# What the plot and the recommendation call cost: CPU seconds of the process. On an idle core
# they equal the wall seconds (a run is single-threaded); on a shared machine the wall seconds
# measure the load as much as the setting. Both are in the table.
TIME_COLUMN = "cpu_seconds"
DIVISION_HOOKS = ("cellsheet_division_gate", "cellsheet_division_place", "cellsheet_divided")
NOISE_HOOK = "cellsheet_advance"


# -- knobs ------------------------------------------------------------------------------------
@attrs.frozen
class Setting:
    """One run configuration: integrator, time step and extra scene overrides."""

    integrator: str
    dt: float
    set: tuple[str, ...] = ()

    def label(self) -> str:
        extra = " ".join(self.set)
        return f"{self.integrator} dt={self.dt:g}" + (f" {extra}" if extra else "")


@attrs.frozen
class Knob:
    """A numerical choice. ``defaults(scene)`` gives its default values for a scene,
    ``parse`` turns one command-line value into a value, ``settings(value, base)`` the
    settings of one value (``base``: the reference integrator, the scene's dt)."""

    name: str
    doc: str
    defaults: Callable
    parse: Callable
    settings: Callable


def integrator_orders(registry=None) -> dict[str, dict]:
    """The installed integrator rules that declare their orders of convergence (the class
    attribute ``orders = {"deterministic": p, "stochastic": q}``), name -> orders. The study
    measures every one of them; a new integrator is measured once it declares its orders."""
    if registry is None:
        from .hooks.manager import available_rules

        registry = available_rules()
    return {name: dict(cls.orders) for name, cls in sorted(registry.items())
            if isinstance(cls, type) and hasattr(cls, "cellsheet_integrate")
            and isinstance(getattr(cls, "orders", None), dict)}


def reference_integrator(orders: dict[str, dict]) -> str:
    """The integrator of the highest deterministic order (the first by name on a tie): the
    fine reference runs use it."""
    return max(sorted(orders), key=lambda n: orders[n].get("deterministic", 0.0))


def _integrators() -> tuple[str, ...]:
    return tuple(integrator_orders())


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SceneError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise SceneError(f"expected a positive number, got {text!r}")
    return value


def _boundary_knob(key: str, factors: tuple[float, ...], doc: str) -> Knob:
    field = key.split(".", 1)[1]
    return Knob(key, doc,
                defaults=lambda scene: tuple(round(f * getattr(scene.boundary, field), 6)
                                             for f in factors),
                parse=_float,
                settings=lambda v, base: [(base[0], Setting(base[0], base[1],
                                                            (f"{key}={v!r}",)))])


def _choice_knob(key: str, values: tuple[str, ...], doc: str) -> Knob:
    return Knob(key, doc, defaults=lambda scene: values, parse=str,
                settings=lambda v, base: [(base[0], Setting(base[0], base[1],
                                                            (f"{key}={v!r}",)))])


def _integrator(text: str) -> str:
    return str(text)


def adaptive_integrators(registry=None) -> tuple[str, ...]:
    """The integrators the tolerance knob runs: those that declare their orders and estimate
    their local error (``error_estimate = True``)."""
    if registry is None:
        from .hooks.manager import available_rules

        registry = available_rules()
    return tuple(n for n in integrator_orders(registry)
                 if getattr(registry[n], "error_estimate", False))


def _tolerance_settings(v, base):
    names = adaptive_integrators()
    if not names:
        raise SceneError("--knobs tolerance: no installed integrator estimates its error")
    return [(n, Setting(n, base[1], (f"run.tolerance={v!r}",))) for n in names]


KNOBS: dict[str, Knob] = {k.name: k for k in [
    Knob("dt", "time step, one curve per integrator",
         defaults=lambda scene: DT_LADDER, parse=_float,
         settings=lambda v, base: [(i, Setting(i, v)) for i in _integrators()]),
    Knob("tolerance", "run.tolerance (µm): adaptive steps, their first step the scene's dt",
         defaults=lambda scene: TOLERANCE_LADDER, parse=_float, settings=_tolerance_settings),
    Knob("integrator", "the integrator rule at the scene's dt",
         defaults=lambda scene: _integrators(), parse=_integrator,
         settings=lambda v, base: [(v, Setting(v, base[1]))]),
    _boundary_knob("boundary.ghost_spacing", (0.5, 1.0, 2.0), "largest ghost spacing, µm"),
    _boundary_knob("boundary.alpha_radius", (2 / 3, 1.0, 4 / 3), "alpha-shape radius, µm"),
    _boundary_knob("boundary.r_offset", (0.5, 1.0, 1.5), "ghost offset from the alpha shape, µm"),
    _choice_knob("boundary.triangulator", ("triangle", "qhull"), "Delaunay backend"),
    _choice_knob("boundary.tessellation", ("track", "insert", "rebuild"),
                 "how the tessellation is refreshed each step: track (the cells' mesh kept "
                 "and repaired by flips), insert (cells afresh, ghosts inserted), rebuild"),
]}


def parse_knobs(items) -> list[tuple[str, tuple | None]]:
    """``["dt=0.02,0.01", "integrator"]`` → ``[("dt", (0.02, 0.01)), ("integrator", None)]``
    (None: the knob's default values). Unknown knobs are a ``SceneError``."""
    out = []
    for item in items or ():
        name, _, values = str(item).partition("=")
        name = name.strip()
        if name not in KNOBS:
            import difflib

            near = difflib.get_close_matches(name, KNOBS, n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            raise SceneError(f"--knobs: unknown knob '{name}'{hint}; known: "
                             f"{', '.join(KNOBS)}")
        if values.strip():
            try:
                parsed = tuple(KNOBS[name].parse(v.strip()) for v in values.split(",")
                               if v.strip())
            except SceneError as exc:
                raise SceneError(f"--knobs {name}: {exc}") from None
            out.append((name, parsed))
        elif "=" in str(item):
            raise SceneError(f"--knobs {name}=: give at least one value")
        else:
            out.append((name, None))
    if any(n == m for i, (n, _) in enumerate(out) for m, _ in out[:i]):
        raise SceneError("--knobs: a knob is named twice")
    return out


# -- plan ---------------------------------------------------------------------------------------
@attrs.frozen
class Row:
    knob: str
    value: object
    curve: str  # the plot curve: the knob, or "dt, <integrator>"
    setting: Setting


@attrs.define
class Plan:
    scene_path: str
    overrides: tuple[str, ...]
    horizon: float
    runs: int
    rows: list[Row]
    scene_integrator: str
    scene_dt: float
    deterministic_reference: Setting
    stochastic_reference: Setting
    seeds: list[int]
    deterministic_off: tuple[str, ...]

    @property
    def settings(self) -> list[Setting]:
        seen = {}
        for s in [self.deterministic_reference, self.stochastic_reference] + \
                [r.setting for r in self.rows]:
            seen.setdefault(s, None)
        return list(seen)


def _integrator_rules(registry) -> list[str]:
    return sorted(n for n, cls in registry.items() if hasattr(cls, "cellsheet_integrate"))


def plan_study(scene_path, *, overrides=(), horizon: float = DEFAULT_HORIZON,
               runs: int = DEFAULT_RUNS, knobs=None, registry=None) -> Plan:
    """Every row and setting of a study, each setting's scene loaded (and so validated)
    before anything runs. ``knobs``: ``parse_knobs`` output, or None for every knob with its
    default values."""
    from .ensemble import run_seeds
    from .hooks.manager import available_rules
    from .scene import load_scene

    registry = available_rules() if registry is None else registry
    if not (horizon > 0 and math.isfinite(horizon)):
        raise SceneError(f"--horizon must be > 0, got {horizon}")
    if runs < 2:
        raise SceneError(f"--runs must be >= 2 (the confidence intervals need a spread), "
                         f"got {runs}")
    overrides = tuple(overrides)
    scene = load_scene(scene_path, overrides, registry=registry)
    integ = [c.name for c in scene.active_rules() if c.name in _integrator_rules(registry)]
    if len(integ) != 1:
        raise SceneError(f"the scene must enable exactly one integrator, it enables "
                         f"{len(integ)} ({', '.join(integ) or 'none'})")
    known = _integrator_rules(registry)
    orders = integrator_orders(registry)
    reference = reference_integrator(orders)
    for name in orders:
        if name not in known:
            raise SceneError(f"integrator rule '{name}' is not installed")
    # the boundary knobs run at the scene's dt with the reference integrator, whose own error at
    # that dt is small, so that their rows show the knob's effect rather than the dt's
    base = (reference, scene.run.dt)
    # by default every knob the engine offers (a boundary key this scene schema lacks is left out)
    chosen = knobs if knobs is not None else [
        (name, None) for name in KNOBS if not name.startswith("boundary.")
        or hasattr(scene.boundary, name.split(".", 1)[1])]
    rows = []
    for name, values in chosen:
        knob = KNOBS[name]
        for value in (values if values is not None else knob.defaults(scene)):
            if name == "integrator" and value not in known:
                raise SceneError(f"--knobs integrator: '{value}' is not an integrator rule; "
                                 f"installed: {', '.join(known)}")
            for integrator, setting in knob.settings(value, base):
                curve = f"{name}, {integrator}" if name in ("dt", "tolerance") else name
                rows.append(Row(name, value, curve, setting))
    if not rows:
        raise SceneError("--knobs: nothing to measure")
    dt_min = min([r.setting.dt for r in rows] + [scene.run.dt])
    for r in rows:
        steps = horizon / r.setting.dt
        if abs(steps - round(steps)) > 1e-6 * steps:
            raise SceneError(f"--horizon {horizon:g} hr is not a whole number of steps of "
                             f"dt = {r.setting.dt:g} hr")
    off = []
    for cfg in scene.active_rules():
        cls = registry.get(cfg.name)
        if cls is not None and any(hasattr(cls, h) for h in DIVISION_HOOKS + (NOISE_HOOK,)):
            off.append(f"rules.{cfg.name}.enabled=false")
    # the stochastic reference advances its noise by the exact transition where a rule offers
    # one (ou_noise: Euler-Maruyama's stationary variance is off by dt/2τ, 0.8 % at the
    # reference's τ = 0.08 hr and dt = 0.00125 hr): it stands for the model, not for a scheme
    exact = tuple(f"rules.{cfg.name}.scheme='exact'" for cfg in scene.active_rules()
                  if "exact" in _scheme_choices(registry.get(cfg.name)))
    plan = Plan(str(scene_path), overrides, float(horizon), int(runs), rows, integ[0], base[1],
                Setting(reference, dt_min / DETERMINISTIC_REFINEMENT),
                Setting(reference, dt_min, exact), run_seeds(scene.run.seed, runs),
                tuple(off))
    if all(r.setting != plan.stochastic_reference for r in rows):  # its own row
        plan.rows.append(Row("reference", dt_min, "reference", plan.stochastic_reference))
    for s in plan.settings:  # validate every scene now, not after an hour of runs
        setting_scene(plan, s, deterministic=False, registry=registry)
        setting_scene(plan, s, deterministic=True, registry=registry)
    return plan


def _scheme_choices(cls) -> tuple:
    """The values a rule's ``scheme`` parameter takes (none: no such parameter)."""
    params = getattr(cls, "Params", None)
    if params is None or not attrs.has(params):
        return ()
    field = attrs.fields_dict(params).get("scheme")
    return tuple((field.metadata or {}).get("choices") or ()) if field is not None else ()


def setting_overrides(plan: Plan, setting: Setting, deterministic: bool) -> list[str]:
    out = list(plan.overrides)
    if setting.integrator != plan.scene_integrator:
        out += [f"rules.{plan.scene_integrator}.enabled=false",
                f"rules.{setting.integrator}.enabled=true"]
    out.append(f"run.dt={setting.dt!r}")
    out += list(setting.set)
    if deterministic:
        out += list(plan.deterministic_off)
    return out


def setting_scene(plan: Plan, setting: Setting, deterministic: bool, registry=None):
    from .scene import load_scene

    return load_scene(plan.scene_path, setting_overrides(plan, setting, deterministic),
                      registry=registry)


# -- measurements -------------------------------------------------------------------------------
@attrs.define
class Measured:
    status: str = "ok"
    wall: float = math.nan  # deterministic run, s
    cpu: float = math.nan  # its CPU time, s
    ids: np.ndarray | None = None
    position: np.ndarray | None = None
    height: float = math.nan
    wall_run: float = math.nan  # mean s per stochastic run
    cpu_run: float = math.nan  # mean CPU s per stochastic run
    attempts: float = math.nan  # steps tried (accepted + rejected) of the deterministic run
    attempts_run: float = math.nan  # mean steps tried per stochastic run
    observables: dict | None = None  # name -> (runs, ...) array


OBSERVABLES = ("mean_speed", "border", "area_profile", "hexatic_profile")
PROFILE_OBSERVABLES = ("area_profile", "hexatic_profile")


def _steps(plan: Plan, setting: Setting) -> int:
    return int(round(plan.horizon / setting.dt))


def _attempts(sim) -> int:
    """Steps tried: accepted and rejected on adaptive steps, else the steps."""
    if sim.tolerance is None:
        return sim.step_index
    return sim.steps_taken + sim.steps_rejected


def _simulation(scene, seed=None, registry=None):
    """A study's simulation, with the stability limit a prepared run has (adaptive steps),
    analysed before its clock starts."""
    from .runner import set_stability_limit
    from .scheduler import Simulation

    sim = Simulation(scene, seed=seed, registry=registry)
    set_stability_limit(sim, registry)
    return sim


def run_deterministic(plan: Plan, setting: Setting, registry=None) -> Measured:
    sim = _simulation(setting_scene(plan, setting, True, registry), registry=registry)
    start, cpu = time.perf_counter(), time.process_time()
    try:
        sim.run(_steps(plan, setting))
    except NumericalInstabilityError as exc:
        return Measured(status=f"unstable: {exc}", wall=time.perf_counter() - start,
                        cpu=time.process_time() - cpu)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return Measured(wall=wall, cpu=cpu, ids=sim.tissue.ids.copy(),
                    position=sim.tissue.position.copy(), height=sim.boundary.height,
                    attempts=_attempts(sim))


def final_observables(sim) -> dict[str, np.ndarray]:
    """v̄, x_b, A(x) and |γ6(x)| of a simulation's current state."""
    from .analysis import Snapshot, profiles

    snap = Snapshot.from_simulation(sim)
    prof = profiles(snap)
    v = sim.tissue.velocity
    return {"mean_speed": np.array(np.hypot(v[:, 0], v[:, 1]).mean()),
            "border": np.array(sim.tissue.position[:, 0].max()),
            "area_profile": prof.area, "hexatic_profile": prof.hexatic}


def run_stochastic(plan: Plan, setting: Setting, registry=None
                   ) -> tuple[str, float, float, dict | None, float]:
    """Status, mean wall and CPU seconds per run, observables (runs, ...) and the mean steps
    tried per run of one setting."""
    scene = setting_scene(plan, setting, False, registry)
    values = {k: [] for k in OBSERVABLES}
    walls, cpus, tried = [], [], []
    for seed in plan.seeds:
        sim = _simulation(scene, seed=seed, registry=registry)
        start, cpu = time.perf_counter(), time.process_time()
        try:
            sim.run(_steps(plan, setting))
        except NumericalInstabilityError as exc:
            return f"unstable (seed {seed}): {exc}", math.nan, math.nan, None, math.nan
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cpu)
        tried.append(_attempts(sim))
        for k, v in final_observables(sim).items():
            values[k].append(v)
    return "ok", float(np.mean(walls)), float(np.mean(cpus)), \
        {k: np.array(v, dtype=np.float64) for k, v in values.items()}, float(np.mean(tried))


def strong_error(m: Measured, ref: Measured) -> float:
    """RMS over cells of |x − x_ref| (µm), cells matched by id, minimum image in y."""
    if m.position is None or ref.position is None:
        return math.nan
    if not np.array_equal(m.ids, ref.ids):
        raise SceneError("the deterministic runs do not keep the same cells; division must be "
                         "off in the deterministic study")
    d = m.position - ref.position
    d[:, 1] -= ref.height * np.round(d[:, 1] / ref.height)
    return float(np.sqrt((d ** 2).sum(axis=1).mean()))


@attrs.frozen
class WeakError:
    error: float  # mean paired difference (largest |bin difference| for a profile)
    ci: float  # half-width of its interval
    spread: float  # standard deviation over the reference ensemble (same bin)
    within_noise: bool  # every interval covers 0


def weak_error(values: np.ndarray, reference: np.ndarray, confidence: float = CONFIDENCE
               ) -> WeakError:
    """Paired difference of ensemble means with a Student-t interval from the spread of the
    per-seed differences; over profile bins, Bonferroni-corrected and the largest bin reported.
    Bins without a value in some run use the runs that have one."""
    import warnings

    from scipy import stats

    values = np.asarray(values, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    d = (values - ref).reshape(len(values), -1)  # (runs, bins); a scalar is one bin
    ref = ref.reshape(len(ref), -1)
    n = np.isfinite(d).sum(axis=0)
    use = n >= 2
    if not use.any():
        return WeakError(math.nan, math.nan, math.nan, False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN bins
        mean = np.nanmean(d, axis=0)
        sd = np.nanstd(d, axis=0, ddof=1)
        sd_ref = np.nanstd(ref, axis=0, ddof=1)
    alpha = (1.0 - confidence) / int(use.sum())  # Bonferroni over the bins used
    q = stats.t.ppf(1.0 - alpha / 2.0, np.maximum(n - 1, 1))
    half = q * sd / np.sqrt(np.maximum(n, 1))
    k = int(np.argmax(np.where(use, np.abs(mean), -np.inf)))
    within = bool(np.all(np.abs(mean[use]) <= half[use]))
    return WeakError(float(mean[k]), float(half[k]), float(sd_ref[k]), within)


def fit_order(dts, errors) -> float:
    """Least-squares slope of log(error) against log(dt) over the finite, positive errors."""
    dts, errors = np.asarray(dts, dtype=float), np.asarray(errors, dtype=float)
    ok = np.isfinite(errors) & (errors > 0)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(dts[ok]), np.log(errors[ok]), 1)[0])


# -- the study ---------------------------------------------------------------------------------
@attrs.define
class Study:
    plan: Plan
    table: list[dict]
    orders: dict
    recommendation: dict
    seconds: float


def _say(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, file=sys.stderr, flush=True)


def run_study(plan: Plan, *, registry=None, quiet: bool = True) -> Study:
    """Every setting of ``plan``: the deterministic runs, the ensembles, the table."""
    start = time.perf_counter()
    measured: dict[Setting, Measured] = {}
    settings = plan.settings
    for k, s in enumerate(settings, 1):
        m = run_deterministic(plan, s, registry)
        measured[s] = m
        _say(quiet, f"[{k}/{len(settings)}] deterministic {s.label()}: {m.wall:.1f} s"
                    + ("" if m.status == "ok" else f" ({m.status})"))
    det_ref = measured[plan.deterministic_reference]
    if det_ref.status != "ok":
        raise SceneError(f"the deterministic reference ({plan.deterministic_reference.label()}) "
                         f"failed: {det_ref.status}")
    sto_settings = [s for s in settings if s != plan.deterministic_reference]
    for k, s in enumerate(sto_settings, 1):
        status, wall_run, cpu_run, obs, tried = run_stochastic(plan, s, registry)
        m = measured[s]
        m.wall_run, m.cpu_run, m.observables, m.attempts_run = wall_run, cpu_run, obs, tried
        if status != "ok" and m.status == "ok":
            m.status = status
        _say(quiet, f"[{k}/{len(sto_settings)}] {plan.runs} runs {s.label()}: "
                    f"{wall_run:.1f} s per run" + ("" if status == "ok" else f" ({status})"))
    sto_ref = measured[plan.stochastic_reference]
    if sto_ref.observables is None:
        raise SceneError(f"the stochastic reference ({plan.stochastic_reference.label()}) "
                         f"failed: {sto_ref.status}")
    table = []
    for row in plan.rows:
        m = measured[row.setting]
        rec = {"knob": row.knob, "value": row.value, "curve": row.curve,
               "integrator": row.setting.integrator, "dt": row.setting.dt,
               "set": " ".join(row.setting.set), "status": m.status,
               "wall_seconds": m.wall, "cpu_seconds": m.cpu,
               "strong_error": strong_error(m, det_ref), "runs": plan.runs,
               "wall_seconds_run": m.wall_run, "cpu_seconds_run": m.cpu_run,
               "attempts": m.attempts, "attempts_run": m.attempts_run}
        is_ref = row.setting == plan.stochastic_reference
        for name in OBSERVABLES:
            if m.observables is None or is_ref:
                w = WeakError(math.nan, math.nan, math.nan, is_ref)
            else:
                w = weak_error(m.observables[name], sto_ref.observables[name])
            rec.update({f"{name}_error": w.error, f"{name}_ci": w.ci,
                        f"{name}_spread": w.spread, f"{name}_within_noise": w.within_noise})
        rec["reference"] = "stochastic" if is_ref else ""
        table.append(rec)
    orders, theory = {}, integrator_orders()
    for integrator in theory:
        pts = sorted((r["dt"], r["strong_error"]) for r in table
                     if r["knob"] == "dt" and r["integrator"] == integrator)
        if len(pts) >= 2:
            dts, errs = zip(*pts)
            local = [math.log(errs[i + 1] / errs[i]) / math.log(dts[i + 1] / dts[i])
                     if all(np.isfinite([errs[i], errs[i + 1]])) and errs[i] > 0
                     and errs[i + 1] > 0 else math.nan for i in range(len(pts) - 1)]
            orders[integrator] = {"fitted": fit_order(dts, errs),
                                  "theoretical": theory[integrator].get("deterministic", math.nan),
                                  "dts": list(dts), "errors": list(errs), "local": local}
    return Study(plan, table, orders, recommend(table, plan), time.perf_counter() - start)


def inside_spread(rec: dict) -> bool:
    """Every weak error of a row smaller than the reference ensemble's spread."""
    if rec["status"] != "ok":
        return False
    if rec["reference"]:
        return True
    return all(abs(rec[f"{n}_error"]) <= rec[f"{n}_spread"] for n in OBSERVABLES)


def recommend(table: list[dict], plan: Plan) -> dict:
    """Per integrator: the largest dt whose weak errors all stay inside the ensemble spread,
    and its time per run against the scene's integrator at the paper's dt = 0.01 hr (or the
    scene's dt). Per other knob: the cheapest value inside the spread."""
    out = {"criterion": "every weak error |mean difference| <= the reference ensemble's "
                        "standard deviation"}
    baseline = [r for r in table if r["knob"] == "dt" and r["integrator"] ==
                plan.scene_integrator and abs(r["dt"] - plan.scene_dt) < 1e-12]
    base_wall = baseline[0][f"{TIME_COLUMN}_run"] if baseline else math.nan
    for integrator in _integrators():
        ok = [r for r in table if r["knob"] == "dt" and r["integrator"] == integrator
              and inside_spread(r)]
        if ok:
            best = max(ok, key=lambda r: r["dt"])
            out[f"dt, {integrator}"] = {
                "dt": best["dt"], "within_noise": all(best[f"{n}_within_noise"]
                                                      for n in OBSERVABLES),
                "cpu_seconds_run": best[f"{TIME_COLUMN}_run"],
                "time_vs_scene_dt": best[f"{TIME_COLUMN}_run"] / base_wall
                if base_wall == base_wall else math.nan}
    fixed = [r for r in table if r["knob"] == "dt" and inside_spread(r)]
    cheapest = min(fixed, key=lambda r: r[f"{TIME_COLUMN}_run"]) if fixed else None
    adaptive = [r for r in table if r["knob"] == "tolerance" and inside_spread(r)]
    if adaptive:
        # the loosest tolerance inside the spread, against the cheapest fixed step inside it
        best = max(adaptive, key=lambda r: r["value"])
        rec = {"tolerance": best["value"], "integrator": best["integrator"],
               "cpu_seconds_run": best[f"{TIME_COLUMN}_run"],
               "attempts_run": best["attempts_run"]}
        if cheapest is not None:
            rec.update({"cheapest_fixed": f"{cheapest['integrator']} dt={cheapest['dt']:g}",
                        "cheapest_fixed_cpu_seconds_run": cheapest[f"{TIME_COLUMN}_run"],
                        "cpu_vs_cheapest_fixed": best[f"{TIME_COLUMN}_run"]
                        / cheapest[f"{TIME_COLUMN}_run"]})
        out["tolerance"] = rec
    elif any(r["knob"] == "tolerance" for r in table):
        out["tolerance"] = {"tolerance": None, "note": "no tolerance measured keeps every "
                                                       "weak error inside the spread"}
    for knob in {r["knob"] for r in table} - {"dt", "tolerance"}:
        ok = [r for r in table if r["knob"] == knob and inside_spread(r)]
        if ok:
            best = min(ok, key=lambda r: r[f"{TIME_COLUMN}_run"])
            out[knob] = {"value": best["value"], "cpu_seconds_run": best[f"{TIME_COLUMN}_run"]}
    return out


# -- output ----------------------------------------------------------------------------------
CSV_COLUMNS = (["knob", "value", "integrator", "dt", "set", "status", "wall_seconds",
                "cpu_seconds", "strong_error", "runs", "wall_seconds_run", "cpu_seconds_run",
                "attempts", "attempts_run"]
               + [f"{n}_{k}" for n in OBSERVABLES
                  for k in ("error", "ci", "spread", "within_noise")]
               + ["reference"])


def _cell(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return v


def write_csv(study: Study, path) -> Path:
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for rec in study.table:
            w.writerow([_cell(rec[c]) for c in CSV_COLUMNS])
    return path


def pareto(points) -> list[int]:
    """Indices of the points (cost, error) no other point beats in both (ties kept)."""
    pts = [(c, e, i) for i, (c, e) in enumerate(points) if np.isfinite(c) and np.isfinite(e)]
    front, best = [], math.inf
    for c, e, i in sorted(pts):
        if e < best:
            front.append(i)
            best = e
    return front


def weak_ratio(rec: dict) -> float:
    """The largest weak error of a row relative to the ensemble spread."""
    vals = [abs(rec[f"{n}_error"]) / rec[f"{n}_spread"] for n in OBSERVABLES
            if rec[f"{n}_spread"] and np.isfinite(rec[f"{n}_error"])]
    return max(vals) if vals else math.nan


def write_png(study: Study, path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    path = Path(path)
    table = study.table
    curves = list(dict.fromkeys(r["curve"] for r in table))
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2))
    panels = [(f"{TIME_COLUMN}", "strong_error", "deterministic run: CPU time (s)",
               "strong error of positions at T (µm)", "deterministic (noise and division off)"),
              (f"{TIME_COLUMN}_run", None, "stochastic run: CPU time per run (s)",
               "largest weak error / ensemble spread", f"stochastic ({study.plan.runs} runs)")]
    cmap = plt.get_cmap("tab10")
    for ax, (xkey, ykey, xlabel, ylabel, title) in zip(axes, panels):
        ys = [r[ykey] if ykey else weak_ratio(r) for r in table]
        xs = [r[xkey] for r in table]
        for k, curve in enumerate(curves):
            idx = [i for i, r in enumerate(table) if r["curve"] == curve and
                   np.isfinite(xs[i]) and np.isfinite(ys[i]) and ys[i] > 0]
            idx.sort(key=lambda i: xs[i])
            if not idx:
                continue
            marker = "o" if curve.startswith("dt") else "^" if curve.startswith("tol") \
                else "s"
            ax.plot([xs[i] for i in idx], [ys[i] for i in idx], marker=marker, ms=5,
                    color=cmap(k % 10), label=curve, lw=1.2)
            for i in idx:
                r = table[i]
                text = f"{r['value']:g}" if isinstance(r["value"], float) else str(r["value"])
                ax.annotate(text.replace("euler_maruyama", "EM").replace("stochastic_heun",
                                                                          "Heun")
                            .replace("semi_implicit_euler", "SIE"),
                            (xs[i], ys[i]), textcoords="offset points", xytext=(4, 3),
                            fontsize=7, color=cmap(k % 10))
            if not ykey:  # hollow where some observable's interval excludes 0
                out = [i for i in idx if not all(table[i][f"{n}_within_noise"]
                                                 for n in OBSERVABLES)]
                ax.plot([xs[i] for i in out], [ys[i] for i in out], ls="none", marker="x",
                        ms=9, color="k")
        ok = [i for i in range(len(table)) if np.isfinite(ys[i]) and ys[i] > 0]
        front = pareto([(xs[i], ys[i]) for i in ok])
        fx = [xs[ok[j]] for j in front]
        fy = [ys[ok[j]] for j in front]
        ax.step(fx, fy, where="post", color="k", lw=0.8, ls="--", alpha=0.6)
        ax.plot(fx, fy, ls="none", marker="o", ms=11, mfc="none", mec="k", mew=1.2,
                label="Pareto front")
        if not ykey:
            ax.axhline(1.0, color="grey", lw=0.8, ls=":")
            ax.plot([], [], ls="none", marker="x", color="k", label="differs beyond noise")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, loc="best")
    orders = ", ".join(f"{k}: {v['fitted']:.2f}" for k, v in study.orders.items())
    fig.suptitle(f"{Path(study.plan.scene_path).name}, T = {study.plan.horizon:g} hr"
                 + (f"; fitted orders {orders}" if orders else ""), fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return _jsonable(v.item())
    return v


def write_outputs(study: Study, out) -> list[Path]:
    from .errors import OutputError

    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        csv_path = write_csv(study, out / "accuracy.csv")
        png = write_png(study, out / "accuracy.png")
        p = study.plan
        summary = {"scene": p.scene_path, "set": list(p.overrides), "horizon_hr": p.horizon,
                   "runs": p.runs, "seeds": p.seeds, "seconds": study.seconds,
                   "deterministic_reference": p.deterministic_reference.label(),
                   "stochastic_reference": p.stochastic_reference.label(),
                   "deterministic_off": list(p.deterministic_off),
                   "orders": study.orders, "recommendation": study.recommendation}
        js = out / "summary.json"
        js.write_text(json.dumps(_jsonable(summary), indent=1) + "\n")
    except OSError as exc:
        raise OutputError(f"cannot write the study to {out}: {exc}") from None
    return [csv_path, png, js]
