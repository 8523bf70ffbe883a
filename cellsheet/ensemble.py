"""Ensembles: every (condition × seed) of a scene as one task on a Dask cluster.

A *condition* is one combination of the ``--sweep`` values (the Cartesian product of all
sweeps; one condition without sweeps). Run k of every condition uses seed k, spawned from one
``numpy.random.SeedSequence`` whose root is the scene's ``run.seed``: seed_k is the first 63
bits of ``SeedSequence(root).spawn(runs)[k].generate_state(1, uint64)``. The seeds depend on
nothing else (not on the number of workers, the order tasks finish, the number of runs), so
an ensemble gives the same files however it is scheduled, and conditions are paired: run k
starts from the same initial sheet under every condition.

Each task writes one HDF5 file ``DIR/c{condition}_r{run}.h5`` with the FrameWriter and
Checkpointer of ``cellsheet run``. ``DIR/index.json`` lists the conditions, and for every run
its seed, file and status; it is rewritten as runs finish. While a run goes, a thread of its
task writes the step it has reached to ``DIR/.progress/c{condition}_r{run}.json`` about once a
second (the simulation and its file are not touched); the progress bar sums those steps over
all runs and gives the ETA. Running the same command again
skips finished runs (their file holds the last step), continues partial files that hold a
checkpoint (``cellsheet.runner.resume_run``: bit-identical) and redoes the others.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import os
import time
import tomllib
import uuid
from pathlib import Path

import attrs
import numpy as np

from .errors import CellsheetError, EnsembleError, OutputError, SceneError

INDEX = "index.json"
PROGRESS = ".progress"  # DIR/.progress/<run>.json: {"step": ..., "steps": ...} of a running task
PROGRESS_INTERVAL = 1.0  # seconds between two progress reports of a run
MAX_RUNS = 100_000  # runs (conditions x seeds) in one ensemble
FORBIDDEN_SWEEPS = {"run.seed": "seeds come from --runs (run k gets seed k of the ensemble)",
                    "output.path": "each run writes its own file in the ensemble directory"}


@attrs.frozen
class Condition:
    index: int
    set: tuple  # ("dotted.key=value", ...) as given to --sweep
    values: dict  # dotted.key -> parsed value
    label: str


@attrs.frozen
class Task:
    condition: int
    run: int
    seed: int
    file: str  # name inside the ensemble directory
    overrides: tuple  # every --set of this run, in order
    steps: int


@attrs.frozen
class Plan:
    scene: str  # absolute path of the scene file
    out: Path
    n_runs: int
    base: tuple  # --set (and --steps) shared by every condition
    sweeps: tuple  # ((key, (raw values...)), ...)
    root_seed: int
    conditions: tuple
    tasks: tuple

    def path(self, task: Task) -> Path:
        return self.out / task.file


def run_seeds(root_seed: int, runs: int) -> list[int]:
    """The seed of each run: child k of SeedSequence(root_seed), as a non-negative int64."""
    children = np.random.SeedSequence(int(root_seed)).spawn(int(runs))
    return [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]


def parse_sweep(text: str) -> tuple[str, tuple[str, ...]]:
    """``"dotted.key=v1,v2"`` -> (key, ("v1", "v2")) (the values stay TOML text)."""
    from .scene import parse_override

    if "=" not in text:
        raise SceneError(f"--sweep expects dotted.key=v1,v2,..., got {text!r}")
    key, raw = text.split("=", 1)
    parse_override(f"{key}=0")  # the key's syntax
    key = key.strip()
    if key in FORBIDDEN_SWEEPS:
        raise SceneError(f"cannot sweep {key}: {FORBIDDEN_SWEEPS[key]}", key=key,
                         source="--sweep")
    values = tuple(v.strip() for v in raw.split(","))
    if not values or any(v == "" for v in values):
        raise SceneError(f"empty value in {raw!r}", key=key, source="--sweep")
    if len(set(values)) != len(values):
        raise SceneError(f"a value is repeated in {raw!r}", key=key, source="--sweep")
    return key, values


def _label(values: dict, fixed: dict, scene_path: Path) -> str:
    """``R_d=4.8`` from the swept values, then the rule parameters --set for every condition;
    the scene file's name when there are neither."""
    items = {**values, **{k: v for k, v in fixed.items() if k not in values}}
    if not items:
        return scene_path.stem
    return ", ".join(f"{k.rsplit('.', 1)[-1]}={_fmt(v)}" for k, v in items.items())


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def plan_ensemble(scene, out, *, runs: int = 10, sweeps=(), overrides=(), steps=None) -> Plan:
    """Validate the scene under every condition and list the runs (nothing is run)."""
    from .scene import load_scene, parse_override, scene_file

    scene_path = scene_file(scene).resolve()  # cellsheet:NAME: a packaged scene
    if runs < 1:
        raise SceneError("--runs must be >= 1")
    if runs > MAX_RUNS:  # before a seed is spawned: a billion would exhaust the memory
        raise SceneError(f"--runs {runs} is more runs than one ensemble holds (at most "
                         f"{MAX_RUNS}, each one an output file)")
    out_path = Path(out)
    if out_path.exists() and not out_path.is_dir():
        raise EnsembleError(f"the ensemble directory {out_path} is a file; give a directory")
    base = list(overrides)
    if steps is not None:
        if steps < 0:
            raise SceneError("--steps must be >= 0")
        base.append(f"run.steps={int(steps)}")
    for text in base:
        key = ".".join(parse_override(text)[0])
        if key in FORBIDDEN_SWEEPS:
            raise SceneError(f"cannot be set in an ensemble: {FORBIDDEN_SWEEPS[key]}",
                             key=key, source="--set")
    parsed = [parse_sweep(s) for s in sweeps]
    keys = [k for k, _ in parsed]
    dup = {k for k in keys if keys.count(k) > 1}
    if dup:
        raise SceneError(f"--sweep: {sorted(dup)[0]} is swept twice")
    fixed = {}
    for text in base:
        path, value = parse_override(text)
        if path[0] == "rules":
            fixed[".".join(path)] = value
    root = load_scene(scene_path, base)
    root_seed = root.run.seed
    seeds = run_seeds(root_seed, runs)
    total = runs * math.prod(len(vals) for _, vals in parsed)
    if total > MAX_RUNS:
        raise SceneError(f"--runs {runs} under {total // runs} conditions makes {total} runs; "
                         f"at most {MAX_RUNS} in one ensemble")
    combos = list(itertools.product(*[[(k, v) for v in vals] for k, vals in parsed]))
    w_c = max(2, len(str(len(combos) - 1)))
    w_r = max(2, len(str(runs - 1)))
    out = Path(out).resolve()
    conditions, tasks = [], []
    for ci, combo in enumerate(combos):
        cset = tuple(f"{k}={v}" for k, v in combo)
        values = {k: parse_override(f"{k}={v}")[1] for k, v in combo}
        try:
            sc = load_scene(scene_path, base + list(cset))  # validates the condition
        except SceneError as exc:
            if exc.key is not None and any(exc.key == k or exc.key.startswith(k + ".")
                                           for k in keys) and exc.source == "--set":
                raise SceneError(exc.args[0].split(": ", 1)[-1], key=exc.key,
                                 source="--sweep") from None
            raise
        conditions.append(Condition(ci, cset, values, _label(values, fixed, scene_path)))
        for ri, seed in enumerate(seeds):
            name = f"c{ci:0{w_c}d}_r{ri:0{w_r}d}.h5"
            tasks.append(Task(ci, ri, seed, name,
                              tuple(base) + cset + (f"run.seed={seed}", 'output.path=""'),
                              int(sc.run.steps)))
    return Plan(str(scene_path), out, runs, tuple(base), tuple(parsed), root_seed,
                tuple(conditions), tuple(tasks))


# -- the state of one run's file ---------------------------------------------------------------
def _comparable(scene: dict) -> dict:
    out = json.loads(json.dumps(scene))
    out.get("output", {}).pop("path", None)
    out.get("run", {}).pop("threads", None)  # changes no number (cellsheet.parallel)
    return out


def planned_scene(plan: Plan, task: Task) -> dict:
    from .scene import load_scene, scene_to_toml

    return tomllib.loads(scene_to_toml(load_scene(plan.scene, task.overrides)))


def inspect_run(plan: Plan, task: Task, scene: dict | None = None, *, ours: bool = False
                ) -> str:
    """``"new"`` (no file), ``"done"`` (the file holds the last step), ``"resume"`` (partial,
    with a trustworthy checkpoint), ``"redo"`` (partial without one). A file this ensemble
    did not write (another run, or not a cellsheet file at all, unless ``ours``: the
    ensemble's index lists it as unfinished) is an ``OutputError``, as is a file whose
    writer is still running."""
    import h5py

    from .io.checkpoint import TornCheckpoint, read_checkpoint
    from .io.integrity import truncation
    from .io.lock import FileLock

    path = plan.path(task)
    if not path.exists():
        return "new"
    if not path.is_file():
        raise OutputError(f"{path} is not a file; remove it or use another -o DIR")
    with FileLock(path):  # refuses a file that a live writer holds
        pass
    foreign = OutputError(f"{path} was not written by this ensemble (not a cellsheet output "
                          "file); move it away, or use --overwrite to replace it")
    try:
        if truncation(path):  # HDF5's SWMR reader would hang on it
            raise OSError(truncation(path))
        with h5py.File(path, "r", libver="latest", swmr=True) as h5:
            stored = tomllib.loads(h5.attrs["scene"])
            seed = int(h5.attrs["seed"])
            from .io.frame_index import indexed_frames

            steps = h5["frames/step"][:indexed_frames(h5)]
            try:
                state = read_checkpoint(h5)
            except TornCheckpoint:
                state = None
    except (OSError, KeyError, ValueError, TypeError, AttributeError, tomllib.TOMLDecodeError):
        if ours:
            return "redo"
        raise foreign from None
    scene = planned_scene(plan, task) if scene is None else scene
    if seed != task.seed or _comparable(stored) != _comparable(scene):
        raise OutputError(f"{path} holds a different run than this ensemble (scene or seed "
                          "differ); use another -o DIR, or --overwrite to redo every run")
    if len(steps) and int(steps[-1]) == task.steps:
        return "done"
    if state is not None and int(state["step"]) < task.steps:
        return "resume"
    return "redo"


# -- one task (runs on a worker) ---------------------------------------------------------------
def progress_path(plan: Plan, task: Task) -> Path:
    """Where the task of ``task`` reports the step it has reached while it runs."""
    return plan.out / PROGRESS / f"{Path(task.file).stem}.json"


def read_progress(path) -> int | None:
    """The step a running task last reported, or None (no report yet, or unreadable)."""
    try:
        return int(json.loads(Path(path).read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


class ProgressReporter:
    """A thread that writes ``{"step": sim.step_index, "steps": N}`` to ``path`` every
    ``interval`` seconds (atomically: a temporary file, then a rename), once at the start
    and once at the end. It only reads the step counter, so the run, its numbers and its
    file are the same with or without it; a report that cannot be written is skipped."""

    def __init__(self, path, sim, steps: int, interval: float | None = None):
        import threading

        self.path, self.sim, self.steps = Path(path), sim, int(steps)
        self.interval = PROGRESS_INTERVAL if interval is None else float(interval)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True,
                                        name=f"cellsheet-progress-{self.path.stem}")

    def write(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"step": int(self.sim.step_index), "steps": self.steps}))
            os.replace(tmp, self.path)
        except OSError:
            pass  # progress is a convenience: never a reason for a run to fail

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            self.write()

    def __enter__(self):
        self.write()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.write()


def worker_threads(sim) -> None:
    """A run whose scene asks for every core (``run.threads = 0``) takes, on a Dask worker,
    as many kernel threads as the worker has task threads (one, on the LocalCluster of one
    process per core): otherwise every member of a sheet above ``parallel.MIN_CELLS`` would
    start a thread per core on each core. The numbers do not depend on it."""
    if sim.scene.run.threads != 0:
        return
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):  # not on a Dask worker
        return
    state = getattr(worker, "state", worker)
    n = int(getattr(state, "nthreads", 0) or getattr(worker, "nthreads", 0) or 0)
    if n > 0:
        sim.threads = min(n, sim.threads)


def run_task(spec: dict) -> dict:
    """Run (or continue) one run of an ensemble; never raises for a failed run.
    ``spec["progress"]`` (optional): the file its ``ProgressReporter`` writes."""
    import contextlib

    from .runner import prepare_run, resume_run
    from .scene import load_scene

    start = time.perf_counter()
    path = Path(spec["path"])
    out = {"file": path.name, "status": "failed", "step": None, "cells": None, "error": None,
           "worker": f"{os.uname().nodename}:{os.getpid()}"}
    try:
        if spec["mode"] == "resume":
            run = resume_run(path, steps=spec["steps"])
        else:
            scene = load_scene(spec["scene"], spec["overrides"])
            run = prepare_run(scene, output=path, overwrite=True)
        worker_threads(run.sim)  # new or resumed
        report = ProgressReporter(spec["progress"], run.sim, spec["steps"]) \
            if spec.get("progress") else contextlib.nullcontext()
        with report:
            summary = run.execute(figure=False)
        out.update(status="done", step=summary.step, cells=summary.cells)
    except CellsheetError as exc:
        out["error"] = str(exc)
    except Exception as exc:  # a bug: reported in the index, the ensemble goes on
        out["error"] = f"internal error: {type(exc).__name__}: {exc}"
    out["seconds"] = round(time.perf_counter() - start, 3)
    return out


# -- the index -------------------------------------------------------------------------------
def _index(plan: Plan, status: dict) -> dict:
    from ._version import __version__

    return {
        "cellsheet_version": __version__,
        "scene": plan.scene,
        "set": list(plan.base),
        "sweeps": [{"key": k, "values": list(v)} for k, v in plan.sweeps],
        "n_runs": plan.n_runs,
        "root_seed": plan.root_seed,
        "conditions": [{"index": c.index, "label": c.label, "set": list(c.set),
                        "values": c.values} for c in plan.conditions],
        "runs": [{"condition": t.condition, "run": t.run, "seed": t.seed, "file": t.file,
                  "steps": t.steps, **status[t.file]} for t in plan.tasks],
    }


_TASK_KEYS = ("condition", "run", "seed", "file", "steps")


def _make_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        what = "is a file; give a directory" if out.is_file() else \
            f"cannot be created: {exc.strerror or exc}"
        raise EnsembleError(f"the ensemble directory {out} {what}") from None


def write_index(plan: Plan, status: dict) -> Path:
    _make_dir(plan.out)
    path = plan.out / INDEX
    tmp = path.with_name(f".{INDEX}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(_index(plan, status), indent=1, ensure_ascii=False) + "\n")
    os.replace(tmp, path)
    return path


def read_index(directory) -> dict:
    path = Path(directory) / INDEX
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise OutputError(f"cannot read {path}: {exc}") from None


# -- running ---------------------------------------------------------------------------------
def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class _Cluster:
    """A Dask client: on an existing scheduler, or on a LocalCluster of processes."""

    def __init__(self, scheduler: str | None, workers: int | None, tasks: int):
        from dask.distributed import Client, LocalCluster

        self.cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise EnsembleError(f"cannot connect to the Dask scheduler at {scheduler}: "
                                    f"{exc}") from None
        else:
            n = max(1, min(workers or default_workers(), tasks))
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=":0", silence_logs=logging.ERROR)
            self.client = Client(self.cluster)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


@attrs.frozen
class EnsembleResult:
    status: dict  # file -> its entry in index.json (without the task's own keys)
    ran: tuple  # files run (or continued) by this call
    skipped: tuple  # files that were already finished

    @property
    def failed(self) -> list[tuple[str, str]]:
        """[(file, error)] of runs that did not finish."""
        return [(f, s.get("error") or s["status"]) for f, s in self.status.items()
                if s["status"] != "done"]


def _checkpoint_step(path: Path) -> int:
    """The step a partial run's file will be resumed from (0 if it cannot be read)."""
    import h5py

    from .io.checkpoint import read_checkpoint

    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as h5:
            state = read_checkpoint(h5, verify=False)
        return int(state["step"]) if state else 0
    except (OSError, KeyError, ValueError, TypeError, CellsheetError):
        return 0


def run_ensemble(plan: Plan, *, client=None, scheduler: str | None = None,
                 workers: int | None = None, overwrite: bool = False, progress: bool = False
                 ) -> EnsembleResult:
    """Run every unfinished run of ``plan``.

    ``client``: an existing ``dask.distributed.Client`` (else one is made: on ``scheduler``,
    or a LocalCluster of ``workers`` processes, default one per core)."""
    from tqdm import tqdm

    _make_dir(plan.out)
    previous = {}
    if (plan.out / INDEX).exists():
        try:
            previous = {r["file"]: r for r in read_index(plan.out).get("runs", [])}
        except (OutputError, AttributeError, KeyError, TypeError):
            previous = {}
    status, todo = {}, []
    for task in plan.tasks:
        state = "redo" if overwrite and plan.path(task).exists() else \
            inspect_run(plan, task, ours=task.file in previous)
        if state == "done":
            old = previous.get(task.file, {})
            keep = old.get("status") == "done" and old.get("seed") == task.seed
            status[task.file] = {k: v for k, v in old.items() if k not in _TASK_KEYS} if keep \
                else {"status": "done", "step": task.steps, "error": None}
        else:
            status[task.file] = {"status": "pending", "step": None, "error": None}
            todo.append((task, "resume" if state == "resume" else "new"))
    write_index(plan, status)
    import shutil

    # progress in steps, summed over the runs of this call (from where each one starts)
    first = {t.file: _checkpoint_step(plan.path(t)) if mode == "resume" else 0
             for t, mode in todo}
    reached = dict(first)
    width = shutil.get_terminal_size((100, 20)).columns or 100  # 0 on a bare pty
    bar = tqdm(total=sum(t.steps - first[t.file] for t, _ in todo), unit="step", desc="steps",
               disable=not progress, ncols=min(width, 120), mininterval=0.5, smoothing=0.1)
    finished = 0

    def show() -> None:
        bar.update(sum(reached[f] - first[f] for f in reached) - bar.n)
        bar.set_postfix_str(f"runs {finished}/{len(todo)} done" + (
            f", {len(plan.tasks) - len(todo)} before" if len(todo) < len(plan.tasks) else ""))

    own = None
    try:
        if todo:
            if client is None:
                own = _Cluster(scheduler, workers, len(todo))
                client = own.client
            from dask.distributed import wait

            futures = {}
            for task, mode in todo:
                report = progress_path(plan, task)
                report.unlink(missing_ok=True)  # a report left by an earlier call
                spec = {"path": str(plan.path(task)), "scene": plan.scene,
                        "overrides": list(task.overrides), "steps": task.steps, "mode": mode,
                        "progress": str(report) if progress else None}
                fut = client.submit(run_task, spec, pure=False,
                                    key=f"cellsheet-{Path(task.file).stem}-{uuid.uuid4().hex}")
                futures[fut] = task
                status[task.file]["status"] = "running" if mode == "new" else "resuming"
            write_index(plan, status)
            pending = dict(futures)
            show()
            while pending:
                try:  # the finished ones, or after a second the reports of the others
                    wait(list(pending), timeout=PROGRESS_INTERVAL, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    pass
                for fut in [f for f in pending if f.done()]:
                    task = pending.pop(fut)
                    try:
                        result = fut.result()
                    except Exception as exc:  # the worker died, or Dask gave up on the task
                        result = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
                    result.pop("file", None)
                    if result.get("status") == "done" and \
                            status[task.file]["status"] == "resuming":
                        result["resumed"] = True
                    status[task.file] = result
                    write_index(plan, status)
                    finished += 1
                    if result.get("status") == "done":
                        reached[task.file] = task.steps
                    else:  # a failed run will not take its remaining steps
                        bar.total -= task.steps - reached[task.file]
                    progress_path(plan, task).unlink(missing_ok=True)
                if progress:
                    for task in pending.values():
                        step = read_progress(progress_path(plan, task))
                        if step is not None:
                            reached[task.file] = min(max(reached[task.file], step), task.steps)
                show()
    except BaseException:
        for entry in status.values():
            if entry["status"] in ("running", "resuming"):
                entry["status"] = "interrupted"
        write_index(plan, status)
        raise
    finally:
        bar.close()
        if own is not None:
            own.close()
        try:
            (plan.out / PROGRESS).rmdir()  # only when no report is left in it
        except OSError:
            pass
    ran = tuple(t.file for t, _ in todo)
    return EnsembleResult(status, ran, tuple(t.file for t in plan.tasks if t.file not in ran))
