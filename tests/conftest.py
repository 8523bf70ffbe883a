"""Shared helpers for the physics and invariant tests, and how the suite is run.

``make_scene`` / ``make_sim`` build a small Scene through ``cellsheet.scene_from_dict`` (the
same validation path as a TOML file) with exactly the rules asked for, on a small hexagonal
sheet (8 x 8 by default).  The geometry helpers compare configurations under the symmetries of
the periodic strip (minimum image in y).

Running the suite: ``pytest`` distributes the test files over one pytest-xdist worker per core
(``pytest_cmdline_main`` below), and compiles the numba kernels once, before the workers start
(``pytest_sessionstart``).
"""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from cellsheet import Boundary, Simulation, Tissue, scene_from_dict
from cellsheet.initial import hexagonal_sheet

# Settings for this suite's property tests, applied per test (``@PROPERTY``) so that other
# test modules keep Hypothesis' own defaults. Modest and reproducible by default;
# CELLSHEET_PROPERTY_EXAMPLES=400 for a long, randomised bug hunt.
_EXAMPLES = int(os.environ.get("CELLSHEET_PROPERTY_EXAMPLES", "0"))
PROPERTY = settings(max_examples=_EXAMPLES or 25, deadline=None, derandomize=not _EXAMPLES,
                    database=None, suppress_health_check=[HealthCheck.too_slow])

# The built-in rules by role; FULL is the reference model of examples/hexanematic.toml.
DYNAMICS = ["euler_maruyama", "velocity_damping", "propulsion", "pair_potential", "wall",
            "motility_decay", "alignment", "front_bias"]
NOISE = ["ou_noise"]
DIVISION = ["division", "division_timer", "area_gate", "velocity_gate", "shape_gate"]
FULL = DYNAMICS + NOISE + DIVISION

MEAN_AREA = 7.1  # the default lattice cell area of InitialConfig


def rules_table(rules, params=None) -> dict:
    """``rules``: list of names or dict name -> params; ``params`` overrides name -> dict."""
    table = {name: {} for name in rules} if not isinstance(rules, dict) else \
        {k: dict(v) for k, v in rules.items()}
    for name, p in (params or {}).items():
        table.setdefault(name, {}).update(p)
    return table


def make_scene(rules=DYNAMICS, *, params=None, columns=8, rows=8, jitter=0.05, seed=1,
               dt=0.01, steps=10, initial=None, domain=None, boundary=None, registry=None):
    data = {
        "run": {"seed": seed, "dt": dt, "steps": steps},
        "initial": {"kind": "hexagonal", "columns": columns, "rows": rows, "jitter": jitter,
                    **(initial or {})},
        "domain": dict(domain or {}),
        "boundary": dict(boundary or {}),
        "rules": rules_table(rules, params),
    }
    return scene_from_dict(data, registry=registry)


def make_sim(rules=DYNAMICS, *, registry=None, sim_seed=None, extra_rules=(), **kw):
    scene = make_scene(rules, registry=registry, **kw)
    return Simulation(scene, rules=list(extra_rules), registry=registry, seed=sim_seed)


def lattice(columns=8, rows=8, mean_area=MEAN_AREA, x_start=2.0, jitter=0.0, seed=0):
    """Positions and strip height of the hexagonal sheet (exactly the scene's construction)."""
    return hexagonal_sheet(columns, rows, mean_area, x_start, jitter,
                           np.random.default_rng(seed))


def mirror(p: np.ndarray, height: float) -> np.ndarray:
    """y -> L_y - y (mod L_y)."""
    q = np.array(p, dtype=float, copy=True)
    q[..., 1] = np.mod(height - q[..., 1], height)
    return q


def mirror_symmetric_sheet(seed, jitter=0.08, columns=8, rows=8):
    """A jittered sheet made mirror symmetric: the cells with 0.3 < y < L_y/2 - 0.3 and their
    mirror images (no cell on the mirror lines y = 0, L_y/2; no lattice coincidences)."""
    pts, H = lattice(columns, rows, jitter=jitter, seed=seed)
    half = pts[(pts[:, 1] > 0.3) & (pts[:, 1] < H / 2 - 0.3)]
    return np.concatenate([half, mirror(half, H)]), H


def min_image(d: np.ndarray, height: float) -> np.ndarray:
    """Separation vectors with y brought to the minimum image."""
    d = np.array(d, dtype=float, copy=True)
    d[..., 1] -= height * np.round(d[..., 1] / height)
    return d


def match_points(a: np.ndarray, b: np.ndarray, height: float, tol: float = 1e-9) -> np.ndarray:
    """perm with a[i] == b[perm[i]] (periodic in y); asserts it is a bijection within tol."""
    d = min_image(a[:, None, :] - b[None, :, :], height)
    dist = np.hypot(d[..., 0], d[..., 1])
    perm = dist.argmin(axis=1)
    assert dist[np.arange(len(a)), perm].max() <= tol, "point sets do not match"
    assert len(np.unique(perm)) == len(perm), "matching is not one-to-one"
    return perm


def same_bits(got, want) -> bool:
    """Equal to the last bit, the sign of a zero included (a nan's sign means nothing)."""
    got, want = np.asarray(got), np.asarray(want)
    real = ~np.isnan(want)
    return (np.array_equal(got, want, equal_nan=True)
            and np.array_equal(np.signbit(got[real]), np.signbit(want[real])))


def fake_sim(rng=None, x_min=0.0, height=20.0, time=0.0, dt=0.01):
    """The attributes of Simulation that rules read, without running anything."""
    from cellsheet.noise import NoisePaths

    rng = rng if rng is not None else np.random.default_rng(0)
    return SimpleNamespace(rng=rng, boundary=Boundary(height=height, x_min=x_min), time=time,
                           dt=dt, step_start=time, noise=NoisePaths(rng), tolerance=None)


def tissue_at(positions, **columns) -> Tissue:
    t = Tissue(np.asarray(positions, dtype=float))
    for name, value in columns.items():
        value = np.asarray(value, dtype=float)
        t.add_column(name, value.shape[1:], np.float64, 0.0)
        t[name] = value
    return t


# -- how the suite runs ---------------------------------------------------------------------
@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """Without -n: one xdist worker per core, each taking whole test files.

    Why: most of the suite's time is simulation and figure drawing in one process, and the
    machines it runs on have 2 cores. The tests are safe to run side by side: every file they
    write is under pytest's tmp_path (a directory per worker), Dask clusters take free ports
    (``dashboard_address=":0"``), the subprocesses they start are their own. Whole files per
    worker (``--dist loadfile``) because many files build an expensive module-scoped fixture
    (a run, an ensemble, a study) that several of their tests read: split over two workers it
    would be built twice. Which worker runs a file changes no outcome: no test reads what
    another file's tests wrote or changed, and the order within a file is kept.

    This is a hook and not ``-n`` in pyproject's addopts so that ``-p no:xdist`` still works
    (an ``-n`` there is an unknown option without the plugin); ``-n 0`` runs one process, and
    ``-n N`` / ``--dist`` given on the command line are kept.
    """
    opt = config.option
    if getattr(opt, "numprocesses", 0) is not None:  # -n given, or xdist not loaded
        return
    if hasattr(config, "workerinput") or "PYTEST_XDIST_WORKER" in os.environ:
        return  # a worker (xdist sets its -n to None): it runs tests, it starts no workers
    if config.getoption("usepdb", False) or config.getoption("collectonly", False):
        return
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        cores = os.cpu_count() or 1
    if cores < 2:
        return
    opt.numprocesses = cores
    if opt.dist == "no":
        opt.dist = "loadfile"
    opt.tx = ["popen"] * cores


def pytest_sessionstart(session):
    """Before xdist starts its workers: compile every numba kernel once into numba's on-disk
    cache (``cache=True``; the ``__pycache__`` directories beside the sources, also in a fresh
    clone), so that the workers, the command lines and the Dask workers the tests start load
    the kernels instead of each compiling them again (≈ 40 s of CPU on a cold cache, ≈ 2 s
    to load). Only in the process that distributes the tests; a one-process run compiles on
    first use as before. (This runs before xdist's own sessionstart, which starts the workers,
    and before pytest's clock starts: the time pytest reports leaves it out, the wall time of
    the command does not.)"""
    config = session.config
    if hasattr(config, "workerinput") or getattr(config.option, "dist", "no") == "no":
        return
    if config.getoption("collectonly", False):
        return
    compile_kernels()


def compile_kernels() -> None:
    """A short run of the reference scene with divisions: it calls every compiled kernel of
    the engine and of the built-in rules with the argument types the suite uses."""
    import cellsheet

    scene = Path(__file__).resolve().parents[1] / "examples" / "hexanematic.toml"
    overrides = ["initial.columns=10", "initial.rows=10", "run.steps=60",
                 "rules.area_gate.R_d=3.0", "rules.division_timer.initial_max=0.5",
                 "rules.division_timer.mean_cycle=0.5"]
    try:
        cellsheet.Simulation(cellsheet.load_scene(scene, overrides)).run()
    except Exception:  # noqa: BLE001 - the tests that run the engine report it, one by one
        pass
