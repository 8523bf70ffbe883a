"""The scheduler: one Simulation owns the tissue, the boundary, the random stream and the
rules of its scene, and runs the phases of each step in a fixed order."""

from __future__ import annotations

import time as _time
from collections import defaultdict
from typing import Iterable

import attrs
import numpy as np

from .colonies import boundary_from_scene
from .errors import (CellsheetError, Interrupted,
                     NumericalInstabilityError, PluginError, RuleError, SceneError)
from .geometry import Geometry
from .geometry.tracking import MeshTracker
from .geometry import voronoi_kernels as kernels
from .guard import check_step
from . import heap, parallel
from .hooks.manager import (available_rules, check_contracts, check_pending, make_manager,
                            providers, register, resolve, rule_origin, rule_version)
from .initial import initial_positions, restore_initial_state
from .noise import NoisePaths
from . import stepping as _stepping
from . import profiling as _profiling
from .plan import (MOTILITY_CONSUMERS, PER_RULE, RunPlan, check_needs, make_plan, needs_of,
                   refuse_wrappers)
from .scene import Scene
from .tissue import Tissue

__all__ = ["Simulation", "MOTILITY_CONSUMERS", "PHASES", "STEP_HOOKS", "MAX_SUBSTEPS"]
PHASES, STEP_HOOKS = _profiling.PHASES, _profiling.STEP_HOOKS

# pluggy's own executor: a manager's ``_inner_hookexec`` until a monitor or tracer replaces it
_PLUGGY_EXECUTOR = make_manager()._inner_hookexec

MAX_SUBSTEPS = 1024  # run.adaptive: substeps one step may take before it gives up
FAR_FROM_MOTHER = 5.0  # a daughter placed further, in mother's radii √(A/π), is refused

_KINDS = {"c": "complex numbers", "U": "strings", "S": "bytes", "O": "Python objects",
          "V": "structured records", "b": "booleans", "M": "dates", "m": "time spans",
          "f": "real numbers", "i": "integers", "u": "integers"}


def _from_checks(exc: BaseException) -> bool:
    """Whether ``exc`` is the failure of a check of ``cellsheet.testing`` run inside a hook
    (its observers, ``check_rule``'s contract): that stays an ``AssertionError``."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return isinstance(exc, AssertionError) and tb is not None and \
        str(tb.tb_frame.f_globals.get("__name__", "")).startswith("cellsheet.testing")


def _what(value, exc: Exception | None = None) -> str:
    """A hook's result, described for a message."""
    if exc is not None:  # numpy's first sentence says why
        return f"a {type(value).__name__} that is no array ({str(exc).split('. ')[0]})"
    return (f"an array of {_KINDS.get(value.dtype.kind, str(value.dtype))} ({value.dtype}) "
            f"of shape {value.shape}")


_MASK = "a boolean mask of shape ({},)"  # what a division gate must return


class Simulation:
    """A configured run of one scene.

    ``rules`` are extra rule objects (custom plugins) registered beside the scene's rules.
    ``seed`` overrides the scene's seed. Randomness comes from one ``SeedSequence``: its first
    child draws the initial condition, its second drives the dynamics, so a resumed or
    re-run simulation with the same seed gives the same numbers.
    """

    def __init__(self, scene: Scene, rules: Iterable = (), *, seed: int | None = None,
                 registry: dict | None = None, observers: Iterable = ()):
        self.scene = scene
        self.seed = scene.run.seed if seed is None else int(seed)
        if not 0 <= self.seed < 2**63:  # what run.seed and --seed accept
            raise SceneError(f"seed must be in [0, 2^63), got {self.seed}", key="run.seed")
        self.threads = parallel.resolve(getattr(scene.run, "threads", 0))
        parallel.set_threads(self.threads)
        if getattr(scene.run, "reuse_memory", True):
            heap.keep_in_heap()  # before the initial sheet's arrays (cellsheet/heap.py)
        root = np.random.SeedSequence(self.seed)
        init_seq, dyn_seq = root.spawn(2)
        self.rng = np.random.default_rng(dyn_seq)
        self.dt = scene.run.dt
        self.step_index = 0
        self.profile: dict[str, float] = defaultdict(float)
        self._profiling = False
        self._substeps = 0  # substeps taken by the current step (run.adaptive's budget)
        self.tolerance = _stepping.Tolerance.of(scene.run)  # None: fixed steps of run.dt
        # increments that survive a rejected step (only steps that can be rejected keep them)
        self.noise = NoisePaths(self.rng, remember=bool(scene.run.adaptive
                                                        or self.tolerance is not None))
        self.controller: _stepping.PIController | None = None  # built at the first step
        # (dt, its mode): the scene's stability limit for adaptive steps, set by the runner
        # (cellsheet.stability.stability_cap; the scheduler does not analyse scenes)
        self.stability_limit: tuple[float, str] | None = None
        self.step_start = 0.0  # the time at which the step being integrated began
        self.step_stats: dict[str, list] = {"time": [], "dt": [], "error": [], "rejected": []}
        self.steps_taken = 0  # accepted steps (tolerance runs)
        self.steps_rejected = 0
        self._t = 0.0  # the clock of a tolerance run (fixed steps: step_index · dt)
        self.last_dt = self.dt  # the last accepted step (error estimates from history)
        self._on_tick = True  # a tolerance run's state lies on a tick of run.dt
        self._horizon: int | None = None  # the tick sim.run stops at
        self._error = None  # (position, velocity) error estimates of the current attempt
        self._drift_parts: dict[str, list] = {}  # hook -> [(rule, its result)] of a substep

        positions, height = initial_positions(scene, np.random.default_rng(init_seq))
        self.boundary = boundary_from_scene(scene, height)
        self._tracker = MeshTracker(self.boundary)  # the cells' mesh, kept across steps
        self.tissue = Tissue(positions)
        self._geometry: Geometry | None = None
        self._geometry_version = -1
        self._plan: RunPlan | None = None
        self._calls: dict = {}  # the plan's calls, timed copies while profiling
        self._gates: tuple = ()
        self._caller_reads: frozenset = frozenset()

        # -- rules of this scene, nothing more ------------------------------------------
        self.pm = make_manager()
        self.rules: dict[str, object] = {}
        registry = available_rules() if registry is None else registry
        # Registered in name order, so the order in which a scene lists its rules cannot change
        # which rule draws from the random stream first.
        for cfg in sorted(scene.active_rules(), key=lambda c: c.name):
            cls = resolve(registry, cfg.name, cfg.provider)
            if cls is None:
                raise PluginError(f"rule '{cfg.name}' is not installed")
            self._add(cls(cfg.params), cfg.name)
        for rule in list(rules) + list(observers):
            self._add(rule)
        self._replan()
        check_contracts(self.pm, self.dividing)
        check_pending(self.pm)
        self._check_tolerance()
        for rule in self.rules.values():
            for name, (shape, dtype, default) in getattr(rule, "columns", {}).items():
                self.tissue.add_column(name, shape, dtype, default)
        self._whole("cellsheet_setup", sim=self, tissue=self.tissue)
        restore_initial_state(self, scene)  # initial.kind = "run": the stored state of a frame
        self._finished = False
        self.substeps_taken = 0  # adaptive halvings so far
        self.stop_requested: str | None = None  # set by a signal handler; honoured between steps

    # -- construction -------------------------------------------------------------------
    def _check_tolerance(self) -> None:
        """run.tolerance needs an integrator that estimates its error, and sane bounds."""
        run = self.scene.run
        if not self.tolerance:
            return
        impls = self.pm.hook.cellsheet_integrate.get_hookimpls()
        plugin = impls[-1].plugin if impls else None
        if not getattr(plugin, "error_estimate", False):
            name = self.pm.get_name(plugin) if plugin is not None else "none"
            raise SceneError(f"adaptive steps need an integrator that estimates its local "
                             f"error; {name} does not (use semi_implicit_euler or "
                             f"stochastic_heun)",
                             key="run.tolerance")
        if run.adaptive:
            raise SceneError("run.adaptive (halving on the guard) and run.tolerance (steps "
                             "from an error estimate) exclude each other; a tolerance run "
                             "already retries a step the guard refuses", key="run.adaptive")
        if run.dt_max and run.dt_max < run.dt_min:
            raise SceneError(f"run.dt_max = {run.dt_max:g} hr is below run.dt_min = "
                             f"{run.dt_min:g} hr", key="run.dt_max")

    def _add(self, rule, name: str | None = None) -> None:
        name = name or getattr(rule, "name", "") or type(rule).__name__
        check_needs(rule, name)
        register(self.pm, rule, name)
        try:
            refuse_wrappers(self.pm, rule, name)
        except PluginError:
            self.pm.unregister(rule)
            raise
        self.rules[name] = rule
        self._plan = None  # what the run computes and calls is decided again

    def add_rule(self, rule) -> None:
        """Register a custom rule object after construction (before the first step)."""
        if self.step_index:
            raise PluginError("rules can only be added before the first step")
        self._add(rule)
        try:
            self._replan()
            check_contracts(self.pm, self.dividing)
            check_pending(self.pm)
        except PluginError:  # refused: the simulation stays as it was
            name = self.pm.get_name(rule)
            self.pm.unregister(rule)
            self.rules.pop(name, None)
            self._replan()
            raise
        for cname, (shape, dtype, default) in getattr(rule, "columns", {}).items():
            self.tissue.add_column(cname, shape, dtype, default)
        mine = [i for i in self.pm.hook.cellsheet_setup.get_hookimpls() if i.plugin is rule]
        if mine:  # its own set-up only: the others ran when the simulation was built
            self._exec_impls("cellsheet_setup", mine, dict(sim=self, tissue=self.tissue))

    # -- the plan ---------------------------------------------------------------------------
    @property
    def plan(self) -> RunPlan:
        """What this run computes and calls, decided from its rules (``cellsheet.plan``)."""
        if self._plan is None:
            self._replan()
        return self._plan

    def _replan(self) -> None:
        self._plan = make_plan(self.pm, self._caller_reads)
        self._activate()

    def _activate(self) -> None:
        """The calls a step makes: the plan's, or timed copies of them while profiling."""
        plan = self._plan
        if self._profiling:
            self._calls = {h: tuple(_profiling.timed(c, self.profile) for c in cs)
                           for h, cs in plan.calls.items()}
            self._gates = tuple(attrs.evolve(g, call=_profiling.timed(g.call, self.profile))
                                for g in plan.gates)
        else:
            self._calls, self._gates = plan.calls, plan.gates

    @property
    def profiling(self) -> bool:
        """Whether ``sim.profile`` also charges every hook implementation's own time to
        ``rule:NAME:HOOK`` (``cellsheet.profiling``)."""
        return self._profiling

    @profiling.setter
    def profiling(self, value: bool) -> None:
        self._profiling = bool(value)
        if self._plan is not None:
            self._activate()

    @property
    def dividing(self) -> bool:
        """Whether a rule takes part in division (a gate or the placement)."""
        return self.plan.dividing

    # -- state ----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """The clock (hr): step_index · dt on fixed steps, the accepted time on adaptive ones."""
        return self._t if self.tolerance else self.step_index * self.dt

    @property
    def wants_error(self) -> bool:
        """Whether the integrator should estimate its local error (``report_error``)."""
        return self.tolerance is not None

    def report_error(self, position, velocity) -> None:
        """Called by an integrator with ``error_estimate = True`` inside
        ``cellsheet_integrate``: the (N, 2) estimates of the step's local position and
        velocity errors (e.g. an embedded lower-order solution minus the solution)."""
        self._error = (np.asarray(position, dtype=np.float64),
                       np.asarray(velocity, dtype=np.float64))

    @property
    def geometry(self) -> Geometry:
        """The Voronoi geometry of the current state (built on first use, then cached)."""
        if self._geometry is None or self._geometry_version != self.tissue.version:
            self._geometry = Geometry(self.tissue.position.copy(), self.boundary,
                                      ids=self.tissue.ids.copy(), step=self.step_index,
                                      tracker=self._tracker)
            self._geometry_version = self.tissue.version
        return self._geometry

    def needs(self, phase_rules) -> frozenset:
        """The geometry products ``phase_rules`` need (``cellsheet.plan.needs_of``)."""
        return needs_of(phase_rules)

    def _sync_area(self, geo: Geometry) -> None:
        if "areas" in geo.__dict__:
            self.tissue["area"] = geo.areas

    # -- calling hooks: every call goes through pluggy's executor (cellsheet.plan) -----------
    def _exec_impls(self, hook: str, impls, kwargs: dict, firstresult: bool = False,
                    rule: str | None = None):
        """``impls`` of ``hook`` through ``pm._hookexec`` (what a ``HookCaller`` calls, so
        monitoring, tracing and wrappers apply); what they raise is named (``_failed``)."""
        try:
            return self.pm._hookexec(hook, impls, kwargs, firstresult)
        except CellsheetError:
            raise
        except Exception as exc:
            if _from_checks(exc):
                raise
            raise self._failed(rule, hook, exc) from exc

    @property
    def _direct(self) -> bool:
        """Whether a step may call the implementations itself: nothing watches pluggy's
        executor (no ``add_hookcall_monitoring``, no ``enable_tracing``) and nothing is
        profiled, so pluggy would make exactly the calls of ``Call.direct``."""
        return not self._profiling and self.pm._inner_hookexec is _PLUGGY_EXECUTOR

    def _exec(self, call, **kwargs):
        """One call of the plan; a per-rule call gives that rule's result or None."""
        direct = call.direct
        if direct is not None and not self._profiling and \
                self.pm._inner_hookexec is _PLUGGY_EXECUTOR:
            # what pluggy's executor does for implementations that are no wrappers, without
            # its bookkeeping: the functions in call order, the non-None results
            try:
                if len(direct) == 1:
                    fn, names = direct[0]
                    out = fn(*[kwargs[a] for a in names])
                    if call.firstresult or call.hook in PER_RULE:
                        return out
                    return [] if out is None else [out]
                results = []
                for fn, names in direct:
                    out = fn(*[kwargs[a] for a in names])
                    if out is not None:
                        if call.firstresult:
                            return out
                        results.append(out)
                return None if call.firstresult else results
            except CellsheetError:
                raise
            except Exception as exc:
                if _from_checks(exc):
                    raise
                raise self._failed(call.rule, call.hook, exc) from exc
        out = self._exec_impls(call.hook, call.impls, kwargs, call.firstresult, call.rule)
        if call.hook in PER_RULE:  # pluggy's list of non-None results, of one rule
            return out[0] if out else None
        return out

    def _whole(self, hook: str, **kwargs):
        """A whole hook (every implementation in one call): its result (firstresult hooks)
        or the list of results."""
        self.plan  # built if a rule was added since
        out = None
        for call in self._calls[hook]:
            out = self._exec(call, **kwargs)
        return out

    def _step_of(self, hook: str) -> int | None:
        """The step a hook call belongs to (the clock advances before division)."""
        if hook in ("cellsheet_setup", "cellsheet_finish"):
            return None
        if hook in ("cellsheet_division_gate", "cellsheet_division_place",
                    "cellsheet_divided", "cellsheet_removal", "cellsheet_mark",
                    "cellsheet_event", "cellsheet_observe"):
            return self.step_index
        return self.step_index + 1

    def _rule_label(self, name: str | None) -> str:
        if name is None:
            return "a rule"
        rule = self.pm.get_plugin(name)
        return f"rule '{name}'" + (f" ({rule_origin(rule)})" if rule is not None else "")

    def _where(self, hook: str) -> str:
        step = self._step_of(hook)
        return (f"{hook} " + ("at set-up" if hook == "cellsheet_setup" else
                              "at the end of the run" if step is None else f"at step {step}"))

    def _failed(self, name: str | None, hook: str, exc: BaseException) -> RuleError:
        """A rule's hook raised: one line naming the rule, where it comes from, the hook,
        the step and the exception."""
        text = str(exc).strip().splitlines()
        what = type(exc).__name__ + (f": {text[0]}" if text else "")
        if name is None:
            name = self._culprit(hook, exc)
        return RuleError(f"{self._rule_label(name)} failed in {self._where(hook)}: {what}",
                         rule=name, hook=hook, step=self._step_of(hook))

    def _bad(self, name: str, hook: str, got: str, expected: str) -> RuleError:
        """A rule's hook returned what the hook cannot take."""
        return RuleError(f"{self._rule_label(name)} returned {got} from {self._where(hook)}; "
                         f"expected {expected}", rule=name, hook=hook,
                         step=self._step_of(hook))

    def _culprit(self, hook: str, exc: BaseException) -> str | None:
        """Which implementation of ``hook`` an exception came from: the one whose code is on
        its traceback (several rules of one class: the one that is ``self`` there)."""
        codes: dict = {}
        for impl in getattr(self.pm.hook, hook).get_hookimpls():
            fn = getattr(impl.function, "__func__", impl.function)
            code = getattr(fn, "__code__", None)
            if code is not None:
                codes.setdefault(code, []).append(impl)
        tb = exc.__traceback__
        while tb is not None:
            impls = codes.get(tb.tb_frame.f_code)
            if impls:
                me = tb.tb_frame.f_locals.get("self")
                for impl in impls:
                    if len(impls) == 1 or self.pm.get_plugin(impl.plugin_name) is me:
                        return impl.plugin_name
            tb = tb.tb_next
        return None

    # -- the step ---------------------------------------------------------------------------
    def step(self) -> None:
        """Advance one time step through every phase (with ``run.tolerance``: one accepted
        adaptive step, ``_adaptive_step``)."""
        if self.threads > 1:  # the step's normals, drawn beside its serial parts
            self.noise.ahead(len(self.tissue))
        if self.tolerance is not None:
            self._adaptive_step()
            return
        self._substeps = 0
        self._substep(self.dt, 0, self.step_index * self.dt)
        self.step_index += 1
        self._after_step()

    def _after_step(self) -> None:
        """Phases 7 and 8 on the new state: division, the events, the observers."""
        if self.dividing:
            self._timed(self._divide, "division")
        if self.plan.removing or self.plan.marking:
            self._timed(self._events, "events")
        self._observe()

    # -- adaptive steps (run.tolerance; cellsheet.stepping) ---------------------------------
    def _ready_controller(self) -> _stepping.PIController:
        if self.controller is None:
            run = self.scene.run
            limit = self.stability_limit[0] if self.stability_limit else float("inf")
            top = min(run.dt_max or float("inf"), limit)
            if not np.isfinite(top):
                top = 100.0 * run.dt
            self.controller = _stepping.PIController(dt_min=run.dt_min,
                                                     dt_max=max(top, run.dt_min), h=run.dt)
        return self.controller

    def _next_event_tick(self) -> int:
        """The next tick of run.dt at which an observer with ``every`` is due, or the end of
        ``sim.run``."""
        tick = self.step_index + 1
        end = self._horizon if self._horizon is not None else 2**62
        everies = [e for e in (getattr(c.plugin, "every", None)
                               for c in self._calls["cellsheet_observe"]) if e]
        best = end
        for e in everies:
            best = min(best, (tick + e - 1) // e * e)
        return max(best, tick)

    def _adaptive_step(self) -> None:
        """Attempts from the controller's proposal until one is accepted: integrate (with an
        error estimate), advance, constrain, wrap, guard; the scaled error ≤ 1 accepts. A
        rejected attempt is undone (its random values kept: ``sim.noise``). The step lands
        exactly on the next tick where an observer is due. Then division and observers."""
        ctl = self._ready_controller()
        run = self.scene.run
        t0 = self._t
        end_tick = self._next_event_tick()
        t_end = end_tick * self.dt
        rejected = 0
        while True:
            h = ctl.propose()
            landing = t0 + 1.05 * h >= t_end  # land on the event, not just short of it
            if landing:
                h = t_end - t0
            elif t0 + 2.0 * h > t_end:  # two even steps to it, not a step and a sliver
                h = 0.5 * (t_end - t0)
            err, guard = self._attempt(h, t0)
            if guard is None and err <= 1.0:
                break
            rejected += 1
            self.steps_rejected += 1
            self.noise.reject()
            if h <= run.dt_min * (1.0 + 1e-9):
                if guard is not None:
                    raise self._unstable(guard, h, 0) from None
                raise NumericalInstabilityError(
                    f"run.tolerance cannot be met: the error estimate is {err:.3g} times the "
                    f"tolerance at run.dt_min = {run.dt_min:g} hr; loosen run.tolerance or "
                    f"lower run.dt_min", step=self.step_index + 1)
            if guard is not None:
                ctl.guarded(h)
            else:
                ctl.rejected(h, err)
            if rejected > MAX_SUBSTEPS:
                raise NumericalInstabilityError(
                    f"run.tolerance: {rejected} attempts of one step were rejected (down to "
                    f"dt = {h:.3g} hr); loosen run.tolerance", step=self.step_index + 1)
        self._t = t_end if landing else t0 + h
        self._on_tick = landing
        self.step_index = end_tick if landing else min(int(self._t / self.dt + 1e-9),
                                                       end_tick - 1)
        self.noise.accept(self._t)
        ctl.accepted(h, err)
        self.last_dt = h
        self.steps_taken += 1
        st = self.step_stats
        st["time"].append(self._t)
        st["dt"].append(h)
        st["error"].append(err)
        st["rejected"].append(rejected)
        self._after_step()

    def _attempt(self, h: float, t0: float):
        """One attempted step of ``h`` from ``t0``: (scaled error, the guard's error or None).
        A rejected attempt leaves the tissue as it was."""
        tissue, profile = self.tissue, self.profile
        clock = _time.perf_counter
        geo, dv, dm, t2 = self._phases_1_2()
        saved = tissue.snapshot()
        self._error = None
        before, t5 = self._update(dv, dm, h, t0, t2)
        if self._error is None:
            raise PluginError(f"the integrator reported no error estimate at step "
                              f"{self.step_index + 1} (sim.report_error); run.tolerance "
                              f"needs one")
        ex, ev = self._error
        dx = self.boundary.minimum_image(tissue.position - before)
        err = self.tolerance.norm(ex, ev, dx, saved["velocity"], tissue.velocity)
        guard = None
        try:
            self._guard(before, geo, h)
        except NumericalInstabilityError as exc:
            guard = exc
        if guard is not None or not err <= 1.0:
            self._undo(saved, geo)
        profile["wrap+guard"] += clock() - t5
        return err, guard

    def _timed(self, fn, phase: str, *args) -> None:
        """``fn(*args)``, its time under ``phase`` less what went to ``phase:geometry``."""
        profile, clock = self.profile, _time.perf_counter
        g0, t = profile[phase + ":geometry"], clock()
        fn(*args)
        profile[phase] += clock() - t - (profile[phase + ":geometry"] - g0)

    def _compute(self, geo: Geometry, names, phase: str) -> None:
        """Compute the products ``names`` of ``geo`` now, timed under ``phase``."""
        t = _time.perf_counter()
        for need in names:
            getattr(geo, need)
        self.profile[phase] += _time.perf_counter() - t

    def _substep(self, dt: float, depth: int, t0: float) -> None:
        """geometry -> drifts -> integrate -> advance -> constrain -> wrap -> guard.

        With ``run.adaptive`` a step that trips the guard is undone and redone as two steps of
        half the size (at most ``run.max_halvings`` times)."""
        tissue, profile = self.tissue, self.profile
        clock = _time.perf_counter
        self._substeps += 1
        geo, dv, dm, t2 = self._phases_1_2()
        adaptive = self.scene.run.adaptive and depth < self.scene.run.max_halvings
        saved = tissue.snapshot() if adaptive else None
        before, t5 = self._update(dv, dm, dt, t0, t2)
        try:
            self._guard(before, geo, dt)
        except NumericalInstabilityError as exc:
            if not adaptive or self._substeps + 2 > MAX_SUBSTEPS:
                raise self._unstable(exc, dt, depth) from None
            self._undo(saved, geo)
            profile["wrap+guard"] += clock() - t5
            self.substeps_taken += 1
            self.noise.reject()  # the halves bridge what the whole step drew
            self._substep(0.5 * dt, depth + 1, t0)
            self._substep(0.5 * dt, depth + 1, t0 + 0.5 * dt)
            return
        if adaptive or depth:
            self.noise.accept(t0 + dt)
        profile["wrap+guard"] += clock() - t5

    def _undo(self, saved: dict, geo: Geometry) -> None:
        """Put back the state of ``saved`` (a snapshot from before phase 3) and its
        geometry ``geo``: an attempt or substep is undone."""
        tissue = self.tissue
        for name, col in saved.items():
            tissue[name] = col
        tissue.touch()
        self._geometry, self._geometry_version = geo, tissue.version

    def _phases_1_2(self):
        """Geometry (the products the step's drifts need, areas synced) and the summed
        drifts: (geometry, dv, dm, the clock after the drifts)."""
        clock = _time.perf_counter
        geo = self.geometry
        self._compute(geo, self._step_needs, "geometry")
        self._sync_area(geo)
        t1 = clock()
        dv, dm = self._drifts(geo)
        t2 = clock()
        self.profile["drifts"] += t2 - t1
        return geo, dv, dm, t2

    def _update(self, dv, dm, dt: float, t0: float, t2: float):
        """Phases 3-6 but the guard: integrate, advance, constrain (each timed from ``t2``
        on), wrap; (positions before, the clock after)."""
        tissue, profile, clock = self.tissue, self.profile, _time.perf_counter
        before = tissue.position.copy()
        self.step_start = t0
        self._whole("cellsheet_integrate", sim=self, tissue=tissue, dv=dv, dm=dm, dt=dt)
        t3 = clock()
        self._whole("cellsheet_advance", sim=self, tissue=tissue, dt=dt)
        t4 = clock()
        self._whole("cellsheet_constrain", sim=self, tissue=tissue, dt=dt)
        t5 = clock()
        profile["integrate"] += t3 - t2
        profile["advance"] += t4 - t3
        profile["constrain"] += t5 - t4
        self.boundary.wrap(tissue.position)
        tissue.touch()
        return before, t5

    def _drifts(self, geo: Geometry):
        """Phase 2: the summed drifts ``(dv, dm)`` on ``geo``. ``dm`` is None when the run
        does not integrate motility and the integrator takes None (``motility_optional``),
        zeros when it does not take it."""
        n = len(self.tissue)
        dv = self._summed("cellsheet_velocity_drift", n, geo)
        if self.plan.integrates_motility:
            dm = self._summed("cellsheet_motility_drift", n, geo)
        else:  # nothing reads motility outside its own equation: it is not integrated
            dm = None if self.plan.dm_optional else np.zeros((n, 2))
        return dv, dm

    def _summed(self, hookname: str, n: int, geo: Geometry) -> np.ndarray:
        fused = self.plan.fused.get(hookname)
        if fused is not None and self._direct:  # the rules' drifts summed in one pass
            names, fn = fused
            try:
                total = fn(self, self.tissue, geo)
            except CellsheetError:
                raise
            except Exception as exc:
                raise self._failed(None, hookname, exc) from exc
            self._drift_parts[hookname] = [(names, total)]
            return total
        total = np.zeros((n, 2))
        parts = self._drift_parts[hookname] = []  # kept to name a rule when the guard trips
        for call in self._calls[hookname]:
            out = self._exec(call, sim=self, tissue=self.tissue, geometry=geo)
            if len(self.tissue) != n:  # O(1); rows that move in place are drifts_at's check
                raise RuleError(f"{self._rule_label(call.rule)} changed the tissue from {n} to "
                                f"{len(self.tissue)} cells in {self._where(hookname)}; a "
                                f"drift hook must not add or remove cells", rule=call.rule,
                                hook=hookname, step=self._step_of(hookname))
            if out is not None:
                try:
                    arr = np.asarray(out)
                except Exception as exc:  # ragged lists and the like
                    raise self._bad(call.rule, hookname, _what(out, exc),
                                    f"None or a ({n}, 2) array of real numbers") from None
                # O(1): the dtype and the shape; finiteness is the guard's (named there)
                if arr.shape != (n, 2) or arr.dtype.kind not in "fiu":
                    raise self._bad(call.rule, hookname, _what(arr),
                                    f"None or a ({n}, 2) array of real numbers")
                total += arr
                parts.append((call.rule, arr))
        return total

    def drifts_at(self, position, velocity=None, motility=None):
        """The summed drifts ``(dv, dm)`` at a trial state, the tissue left as it was: the
        predictor API of integrators that read the drifts again inside a step
        (``stochastic_heun``).

        ``position`` (wrapped into the strip here), ``velocity`` and ``motility`` (None: the
        current values) replace the tissue's for the evaluation: its Voronoi geometry is
        built, the products the drift rules need are computed and the areas synced, as in
        phase 1, and the drifts are summed as in phase 2 (``dm`` as in the step: None or
        zeros when motility is not integrated). Nothing is advanced: processes such as the
        OU noise keep their values. Afterwards position, velocity, motility and area are the
        values from before the call."""
        tissue = self.tissue
        n, ids = len(tissue), tissue.ids.copy()
        saved = {k: tissue[k].copy() for k in ("position", "velocity", "motility", "area")}
        tissue.position = position
        self.boundary.wrap(tissue.position)
        if velocity is not None:
            tissue.velocity = velocity
        if motility is not None:
            tissue.motility = motility
        try:
            geo = self.geometry
            for need in self.plan.step_needs:
                getattr(geo, need)
            self._sync_area(geo)
            drifts = self._drifts(geo)
            if len(tissue) != n or not np.array_equal(tissue.ids, ids):
                raise PluginError(
                    f"the tissue changed from {n} to {len(tissue)} cells (or its rows moved) "
                    f"while the drifts were evaluated at a trial state at step "
                    f"{self.step_index + 1}; a drift hook must not add or remove cells")
        finally:
            if len(tissue) == n:
                for k, col in saved.items():
                    tissue[k] = col
        return drifts

    def _unstable(self, exc: NumericalInstabilityError, dt: float, depth: int
                  ) -> NumericalInstabilityError:
        """The guard's error as it stands: with ``run.adaptive``, how far the step was
        halved and why it gave up; for a non-finite value, the drift rule that returned one
        for the cell (checked only now, per rule: the guard checked the sum)."""
        cause = getattr(exc, "cause", None)
        if cause is None:
            return exc
        parts = [cause]
        run = self.scene.run
        if run.adaptive:
            if depth >= run.max_halvings:
                parts.append(f"run.adaptive halved this step {depth} times (run.max_halvings) "
                             f"down to dt = {dt:.3g} hr and it still failed: reduce run.dt")
            else:
                parts.append(f"run.adaptive gave up: this step took {self._substeps} "
                             f"substeps (its budget is {MAX_SUBSTEPS}), halved {depth} times "
                             f"down to dt = {dt:.3g} hr: reduce run.dt")
        elif exc.hint:
            parts.append(exc.hint)
        if exc.column and exc.cell is not None:
            parts.append(self._non_finite_source(exc.cell))
        return NumericalInstabilityError("; ".join(p for p in parts if p), step=exc.step,
                                         cell=exc.cell)

    def _non_finite_source(self, cell: int) -> str:
        rows = np.flatnonzero(self.tissue.ids == cell)
        if not len(rows):
            return ""
        row, named = int(rows[0]), []
        for hook, parts in self._drift_parts.items():
            for name, arr in parts:
                if row < len(arr) and not np.isfinite(arr[row]).all():
                    if isinstance(name, tuple):  # a fused sum (plan.fused_drift)
                        named.append(f"the drifts of rules {', '.join(name)} (summed in one "
                                     f"pass; --profile calls them one by one) were "
                                     f"{arr[row].tolist()} for it in {hook}")
                        continue
                    named.append(f"{self._rule_label(name)} returned {arr[row].tolist()} for "
                                 f"it from {hook}")
        if named:
            return ", ".join(named)
        others = [f"{h[10:]} ({', '.join(providers(self.pm, h))})" for h in
                  ("cellsheet_integrate", "cellsheet_advance", "cellsheet_constrain")
                  if providers(self.pm, h)]
        return ("every drift was finite for it, so it came from " + ", ".join(others) +
                " or a division hook of the step before")

    def _guard(self, before: np.ndarray, geo: Geometry, dt: float) -> None:
        """Fail clearly (step, cell, cause) on non-finite state or a jump larger than a
        fraction of the smallest cell's radius."""
        local = None
        if len(self.tissue) and "areas" in geo.__dict__:
            # each cell against the smallest cell it touches: a jump that is large for the
            # cells around it, not for the smallest cell anywhere in the sheet
            local = np.maximum(geo.areas, 0.0)
            if "neighbours" in geo.__dict__:
                nb = geo.neighbours
                start = geo.neighbour_chunks if parallel.use(len(local)) else ()
                local = (kernels.smallest_around_parallel(local, nb.i, nb.j, start)
                         if len(start) else kernels.smallest_around(local, nb.i, nb.j))
        check_step(self.tissue, before, self.boundary.height, local,
                   self.scene.run.max_step_fraction, self.step_index + 1, dt,
                   getattr(self.boundary, "width", 0.0))

    def _divide(self) -> None:
        """Gates (in the order the plan fixed, stopping when none pass), placement,
        bookkeeping."""
        tissue = self.tissue
        mask = np.ones(len(tissue), dtype=bool)
        candidates = np.arange(len(tissue))
        geo = None
        for gate in self._gates:
            if gate.wants_geometry and geo is None:
                geo = self.geometry
            if gate.needs:
                self._compute(geo, gate.needs, "division:geometry")
            name = gate.call.rule
            allowed = self._exec(gate.call, sim=self, tissue=tissue, geometry=geo,
                                 candidates=candidates)
            try:
                arr = np.asarray(allowed)
            except Exception as exc:
                raise self._bad(name, "cellsheet_division_gate",
                                _what(allowed, exc), _MASK.format(len(tissue))) from None
            if arr.shape != mask.shape:
                raise self._bad(name, "cellsheet_division_gate",
                                f"a gate of shape {arr.shape}", _MASK.format(len(tissue)))
            if arr.dtype.kind not in "biu":  # strings would all read as true
                raise self._bad(name, "cellsheet_division_gate", _what(arr),
                                _MASK.format(len(tissue)))
            mask &= arr if arr.dtype.kind == "b" else arr.astype(bool)
            candidates = mask.nonzero()[0]
            if not len(candidates):
                return
        mothers = candidates
        geo = self.geometry
        self._compute(geo, self.plan.place_needs, "division:geometry")
        daughters_at = self._whole("cellsheet_division_place", sim=self, tissue=tissue,
                                   geometry=geo, mothers=mothers)
        daughters_at = self._checked_daughters(daughters_at, mothers, geo)
        self.boundary.wrap(daughters_at)
        daughters = tissue.divide(mothers, daughters_at, self.time)
        self._whole("cellsheet_divided", sim=self, tissue=tissue, mothers=mothers,
                    daughters=daughters)
        self.emit("division", tissue.ids[daughters], tissue.ids[mothers])

    def _checked_daughters(self, out, mothers: np.ndarray, geo: Geometry) -> np.ndarray:
        """The placement's result as (k, 2) positions, or a ``RuleError`` naming what is
        wrong: no result, not real numbers, the wrong size, not finite, or a daughter further
        than FAR_FROM_MOTHER radii from its mother (when the mother's area is known)."""
        hook, k = "cellsheet_division_place", len(mothers)
        name = (providers(self.pm, hook) or [None])[0]
        expected = f"finite ({k}, 2) daughter positions, one per mother"
        try:
            arr = None if out is None else np.asarray(out)
        except Exception as exc:
            raise self._bad(name, hook, _what(out, exc), expected) from None
        if arr is None or arr.dtype.kind not in "fiu" or arr.size != 2 * k:
            raise self._bad(name, hook, "None" if arr is None else _what(arr), expected)
        pos = np.asarray(out, dtype=np.float64).reshape(k, 2)
        tissue = self.tissue
        finite = np.isfinite(pos).all(axis=1)
        if not finite.all():
            j = int(np.flatnonzero(~finite)[0])
            raise self._bad(name, hook, f"{pos[j].tolist()} for the daughter of cell "
                            f"{int(tissue.ids[mothers[j]])}", expected)
        d = self.boundary.minimum_image(pos - tissue.position[mothers])
        area = geo.areas[mothers] if "areas" in geo.__dict__ else tissue["area"][mothers]
        reach = FAR_FROM_MOTHER * np.sqrt(np.maximum(area, 0.0) / np.pi)
        far = np.hypot(d[:, 0], d[:, 1]) > reach  # False where the area is not known (NaN)
        if far.any():
            j = int(np.flatnonzero(far)[0])
            raise self._bad(name, hook, f"a daughter {float(np.hypot(*d[j])):.3g} µm from its "
                            f"mother, cell {int(tissue.ids[mothers[j]])}, at {pos[j].tolist()}",
                            f"daughters within {FAR_FROM_MOTHER:g} x the mother's radius "
                            f"√(A/π) = {float(reach[j]) / FAR_FROM_MOTHER:.3g} µm of it")
        return pos

    # -- events: removal, marking (after division, before the observers) --------------------
    def emit(self, kind: str, ids, others=None) -> None:
        """Report an event of the cells ``ids`` at this step to every ``cellsheet_event``
        implementation (the output file logs it): ``kind`` a short name (at most 16 ASCII
        characters), ``others`` one id per cell (the mothers of a division) or None (-1)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if not len(ids):
            return
        others = (np.full(len(ids), -1, dtype=np.int64) if others is None else
                  np.asarray(others, dtype=np.int64).reshape(-1))
        if len(others) != len(ids) or not (0 < len(kind) <= 16 and kind.isascii()):
            raise PluginError(f"sim.emit({kind!r}, ...) at step {self.step_index}: the kind "
                              f"must be 1 to 16 ASCII characters and others one id per cell")
        self._whole("cellsheet_event", sim=self, kind=kind, ids=ids, others=others)

    def _events(self) -> None:
        """Removal (masks OR-ed, the cells removed together), then marking, each on the
        geometry of the state it sees."""
        tissue = self.tissue
        if self.plan.removing:
            geo, n, version = self.geometry, len(tissue), tissue.version
            self._compute(geo, self.plan.event_needs, "events:geometry")
            mask = np.zeros(n, dtype=bool)
            expected = f"None or a boolean mask of shape ({n},)"
            for call in self._calls["cellsheet_removal"]:
                out = self._exec(call, sim=self, tissue=tissue, geometry=geo)
                if len(tissue) != n or tissue.version != version:
                    raise RuleError(f"{self._rule_label(call.rule)} changed the tissue in "
                                    f"{self._where(call.hook)}; a removal hook returns a mask, "
                                    f"the scheduler removes the cells", rule=call.rule,
                                    hook=call.hook, step=self._step_of(call.hook))
                if out is None:
                    continue
                try:
                    arr = np.asarray(out)
                except Exception as exc:
                    raise self._bad(call.rule, call.hook, _what(out, exc), expected) from None
                if arr.shape != (n,) or arr.dtype.kind not in "biu":
                    raise self._bad(call.rule, call.hook, _what(arr), expected)
                mask |= arr.astype(bool)
            if mask.any():
                rows = np.flatnonzero(mask)
                gone = tissue.ids[rows].copy()
                tissue.remove(rows)
                self.emit("removal", gone)
        if self.plan.marking:
            geo, n, version = self.geometry, len(tissue), tissue.version
            self._compute(geo, self.plan.event_needs, "events:geometry")
            self._whole("cellsheet_mark", sim=self, tissue=tissue, geometry=geo)
            if len(tissue) != n or tissue.version != version:
                raise RuleError(f"{self._rule_label(None)} changed the positions or the cells "
                                f"in {self._where('cellsheet_mark')}; marking changes a "
                                f"rule's own columns only", hook="cellsheet_mark",
                                step=self._step_of("cellsheet_mark"))

    # -- observers --------------------------------------------------------------------------
    def _due_observers(self, final: bool = False):
        due = []
        on_tick = self._on_tick  # an adaptive step between ticks: only observers of every step
        for call in self._calls["cellsheet_observe"]:
            every = getattr(call.plugin, "every", None)
            if final or not every or (on_tick and self.step_index % every == 0):
                due.append(call)
        return due

    def _observe(self, final: bool = False, only_undue: bool = False) -> None:
        due = self._due_observers(final)
        if only_undue:
            regular = {call.rule for call in self._due_observers()}
            due = [call for call in due if call.rule not in regular]
        if not due:
            return  # observers that are not due cost nothing, not even a geometry
        self._timed(self._observe_due, "observe", due)

    def _observe_due(self, due) -> None:
        geo = self.geometry
        self._compute(geo, self.needs(call.plugin for call in due), "observe:geometry")
        self._sync_area(geo)
        for call in due:
            self._exec(call, sim=self, tissue=self.tissue, geometry=geo)

    # -- what this run computes and calls ---------------------------------------------------
    @property
    def reads(self) -> frozenset:
        """Tissue state the caller reads from Python, outside any rule: set
        ``sim.reads = {"motility"}`` before the first step to keep motility integrated in a
        run where no rule reads it (e.g. to test a motility rule on its own)."""
        return self._caller_reads

    @reads.setter
    def reads(self, value) -> None:
        if self.step_index:
            raise PluginError("sim.reads can only be set before the first step")
        self._caller_reads = frozenset(value)
        self._replan()

    @property
    def motility_readers(self) -> tuple[str, ...]:
        """Rules that may read motility outside the motility equation: active rules that
        provide one of ``MOTILITY_CONSUMERS`` and list ``"motility"`` in their ``reads`` or
        declare no ``reads`` at all (and ``"sim.reads"`` when the caller asked for it)."""
        return self.plan.motility_readers

    @property
    def integrates_motility(self) -> bool:
        """Whether this run integrates the motility equation. When no rule reads motility
        outside it (``motility_readers`` is empty, e.g. κ = 0 without output), the motility
        drifts are not called, their geometry products are not computed, and the integrator
        gets ``dm=None`` (zeros for an integrator without ``motility_optional``), so
        motility keeps its values; ``advance``, ``constrain`` and ``divided`` still run, so
        the random stream and the positions are those of the integrated run."""
        return self.plan.integrates_motility

    @property
    def _step_needs(self) -> set[str]:
        """Products the drift rules called this run read every step (observers ask on their
        own steps; the motility drifts count only when motility is integrated)."""
        return self.plan.step_needs

    # -- running ----------------------------------------------------------------------------
    def run(self, steps: int | None = None, progress: bool = False) -> "Simulation":
        """Run ``steps`` steps (default: the scene's), observing at step 0 and at the end."""
        steps = self.scene.run.steps if steps is None else int(steps)
        parallel.set_threads(self.threads)  # another simulation may have set its own
        bar = None
        if progress:
            from tqdm import tqdm

            import shutil

            width = shutil.get_terminal_size((100, 20)).columns or 100  # 0 on a bare pty
            bar = tqdm(total=steps, unit="step", ncols=min(width, 120), leave=True,
                       mininterval=0.5)
        try:
            if self.step_index == 0:
                self._observe(final=True)
            last = self.step_index + steps
            self._horizon = last  # an adaptive step lands on it
            while self.step_index < last:
                self.step()
                if self.stop_requested:
                    raise Interrupted(self.stop_requested, self.step_index)
                if bar is not None:
                    bar.update(1)
                    if self.step_index % 20 == 0:
                        bar.set_postfix(cells=len(self.tissue), t=f"{self.time:.1f}h",
                                        refresh=False)
            if steps:  # the last state is always observed, once
                self._observe(final=True, only_undue=True)
        finally:
            self._horizon = None
            if bar is not None:
                bar.close()
        return self

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            self._whole("cellsheet_finish", sim=self)
            heap.release()  # the freed heap back to the kernel (run.reuse_memory kept it)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.finish()

    # -- provenance and checkpoints ---------------------------------------------------------
    def rule_versions(self) -> dict[str, str]:
        return {name: rule_version(rule) for name, rule in self.rules.items()}

    def state_dict(self) -> dict:
        """Everything needed to continue bit-identically: tissue, clock, random stream."""
        state = {"step": self.step_index, "next_id": self.tissue.next_id,
                 "rng": self.rng.bit_generator.state, "tissue": self.tissue.snapshot()}
        if self.tolerance is not None:  # the clock, the controller and the noise's knots
            ctl = self.controller
            state["adaptive"] = {
                "time": self._t, "on_tick": self._on_tick, "steps_taken": self.steps_taken,
                "last_dt": self.last_dt,
                "steps_rejected": self.steps_rejected,
                "controller": None if ctl is None else ctl.state(),
                "stability_limit": None if self.stability_limit is None
                else list(self.stability_limit),
                "noise": self.noise.state()}
        return state

    def load_state(self, state: dict) -> None:
        snap = state["tissue"]
        old = self.tissue
        tissue = Tissue(snap["position"])
        for name, col in snap.items():
            tissue.add_column(name, col.shape[1:], col.dtype, old._defaults.get(name, 0))
            tissue[name] = col
        tissue._next_id = int(state["next_id"])
        self.tissue = tissue
        self.step_index = int(state["step"])
        self.rng.bit_generator.state = state["rng"]
        adaptive = state.get("adaptive")
        if adaptive is not None and self.tolerance is not None:
            self._t = float(adaptive["time"])
            self._on_tick = bool(adaptive["on_tick"])
            self.last_dt = float(adaptive["last_dt"])
            self.steps_taken = int(adaptive["steps_taken"])
            self.steps_rejected = int(adaptive["steps_rejected"])
            if adaptive.get("stability_limit") is not None:
                lim, what = adaptive["stability_limit"]
                self.stability_limit = (float(lim), str(what))
            self.controller = None
            if adaptive.get("controller") is not None:
                self._ready_controller().load(adaptive["controller"])
            self.noise.load(adaptive.get("noise"))
        elif self.tolerance is not None:  # a fixed-step state (a frame, an old checkpoint)
            self._t = self.step_index * self.dt
            self._on_tick = True
            self.noise.load(None)
        for col in self.step_stats.values():
            col.clear()
        self._geometry = None
        self._tracker = MeshTracker(self.boundary)  # the kept mesh was of another state

    # -- profile ----------------------------------------------------------------------------
    def profile_report(self, steps: int | None = None) -> str:
        """``sim.profile`` as two tables (``cellsheet.profiling.report``): seconds per phase,
        then per rule and hook (those exist only while ``sim.profiling`` is true)."""
        adaptive = None
        if self.tolerance is not None:
            st = self.step_stats
            adaptive = dict(dt=st["dt"], error=st["error"], rejected=st["rejected"],
                            taken=self.steps_taken, rejections=self.steps_rejected,
                            limit=self.stability_limit)
        return _profiling.report(self.profile, self.rules, self.pm, self.motility_readers, steps,
                                 adaptive)
