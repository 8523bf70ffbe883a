"""The parallel kernels give the serial kernels' numbers to the last bit, whatever the thread
count, and a run is the same at 1, 2 and every thread (``cellsheet.parallel``)."""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import time

import attrs

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import cellsheet
from cellsheet import Boundary, parallel
from cellsheet.errors import SceneError
from cellsheet.geometry import (Geometry, delaunay_kernels, ghost_kernels, seam_kernels,
                                voronoi_kernels)
from cellsheet.geometry.tracking import MeshTracker
from cellsheet_rules import fused
from cellsheet_rules import kernels as rule_kernels

from conftest import PROPERTY, lattice, make_scene

seeds = st.integers(0, 2**32 - 1)
chunks = st.integers(1, 64)  # small chunks: many of them, runs cut at every place


@contextlib.contextmanager
def threaded(chunk):
    """Parallel kernels on for every sheet, in chunks of ``chunk``, on every thread numba
    offers; restored after."""
    saved = parallel.MIN_CELLS, parallel.CHUNK, parallel.threads()
    parallel.MIN_CELLS, parallel.CHUNK = 0, chunk
    parallel.set_threads(parallel.available())
    try:
        yield
    finally:
        parallel.MIN_CELLS, parallel.CHUNK = saved[:2]
        parallel.set_threads(saved[2])


def same_outputs(want, got):
    """Every output of a parallel twin equals its serial kernel's, to the last bit and in
    its dtype."""
    for w, g in zip(want, got, strict=True):
        np.testing.assert_array_equal(g, w)
        assert np.asarray(g).dtype == np.asarray(w).dtype


def _state_hash(sim) -> str:
    h = hashlib.sha256()
    h.update(np.int64(sim.step_index).tobytes())
    h.update(np.float64(sim.time).tobytes())
    for name in sorted(sim.tissue.columns):
        h.update(name.encode())
        h.update(np.ascontiguousarray(sim.tissue[name]).tobytes())
    return h.hexdigest()


def _geometry(seed, columns=9, rows=12):
    pts, height = lattice(columns, rows, jitter=0.15, seed=seed)
    b = Boundary(height=height)
    geo = Geometry(pts, b, tracker=MeshTracker(b))
    geo.areas
    return geo


# -- a whole run ------------------------------------------------------------------------------
def test_a_run_is_the_same_at_every_thread_count(monkeypatch):
    """The reference scene on a sheet with divisions, the parallel kernels taken at any size:
    the same state, bit for bit, at 1, 2 and every thread numba offers."""
    monkeypatch.setattr(parallel, "MIN_CELLS", 0)
    calls = []
    real = voronoi_kernels.voronoi_cells_parallel

    def counted(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(voronoi_kernels, "voronoi_cells_parallel", counted)
    fused_calls = []
    for name in ("velocity_pass_parallel", "motility_pass_parallel"):
        def fused_counted(*args, _real=getattr(fused, name), _name=name):
            fused_calls.append(_name)
            return _real(*args)
        monkeypatch.setattr(fused, name, fused_counted)
    counts = sorted({1, 2, parallel.available()})
    if parallel.available() < 2:
        pytest.skip("numba offers one thread here")
    hashes = {}
    before = parallel.threads()
    try:
        for n in counts:
            scene = cellsheet.load_scene(
                "examples/hexanematic.toml",
                ["initial.columns=10", "initial.rows=12", "output.path=''",
                 "rules.area_gate.R_d=3.0", "rules.division_timer.initial_max=0.05",
                 f"run.threads={n}"])
            sim = cellsheet.Simulation(scene)
            assert set(sim.plan.fused) == {"cellsheet_velocity_drift",
                                           "cellsheet_motility_drift"}
            calls.clear()
            fused_calls.clear()
            sim.run(12)
            assert bool(calls) == (n > 1)  # the parallel pass ran exactly when threaded
            assert set(fused_calls) == ({"velocity_pass_parallel", "motility_pass_parallel"}
                                        if n > 1 else set())  # and the fused drifts' twins
            assert len(sim.tissue) > 10 * 12  # cells divided (the mesh changed its shape)
            # the noise drawn ahead on a spare thread from the second step on, division
            # drawing from the same stream between the steps (NoisePaths.ahead)
            assert sim.noise.drawn_ahead == (11 if n > 1 else 0)
            hashes[n] = _state_hash(sim)
    finally:
        parallel.set_threads(before)
    assert len(set(hashes.values())) == 1, hashes


def test_threads_setting(monkeypatch):
    scene = make_scene(steps=1)
    assert scene.run.threads == 0
    sim = cellsheet.Simulation(scene)
    assert sim.threads == parallel.available() == parallel.threads()
    one = cellsheet.Simulation(attrs.evolve(scene, run=attrs.evolve(scene.run, threads=1)))
    assert one.threads == 1 == parallel.threads()
    sim.run(0)  # a run applies its own count again
    assert parallel.threads() == sim.threads
    with pytest.raises(SceneError, match=r"run\.threads = 9999.*at most"):
        parallel.resolve(9999)
    with pytest.raises(SceneError, match="run.threads"):
        cellsheet.load_scene("examples/hexanematic.toml", ["run.threads=-1"])


# -- each parallel kernel against its serial twin ---------------------------------------------
@PROPERTY
@given(seed=seeds, chunk=chunks, parts=st.integers(1, 5))
def test_per_cell_pass(seed, chunk, parts):
    geo = _geometry(seed)
    t = geo._mesh
    args = (t.points, t.triangles, t.neighbours, t.circumcentres, geo.n, t.frame[0],
            t.frame[1])
    want = voronoi_kernels.voronoi_cells(*args)
    got = voronoi_kernels.voronoi_cells_parallel(*args, chunk, parts)
    same_outputs(want, got)
    # a cell with an open star and a lost cell are reported as the serial pass reports them
    n = geo.n + 5  # the first ghosts count as cells: their stars reach the hull
    args = (t.points, t.triangles, t.neighbours, t.circumcentres, n, t.frame[0], t.frame[1])
    want = voronoi_kernels.voronoi_cells(*args)
    got = voronoi_kernels.voronoi_cells_parallel(*args, chunk, parts)
    same_outputs(want, got)


@PROPERTY
@given(seed=seeds, chunk=chunks)
def test_contacts_centroids_front_bias(seed, chunk):
    geo = _geometry(seed)
    t, e, n = geo._mesh, geo._edges, geo.n
    shortest = float(np.quantile(e.length[np.isfinite(e.length)], 0.2))  # drops some edges
    same_outputs(voronoi_kernels.contacts(e.src, e.dst, e.length, t.owner, t.points, n,
                                          shortest),
                 voronoi_kernels.contacts_parallel(e.src, e.dst, e.length, t.owner, t.points,
                                                   n, shortest, chunk))
    c = geo._cells
    np.testing.assert_array_equal(
        voronoi_kernels.centroids_parallel(geo.positions, c.moments, c.areas),
        voronoi_kernels.centroids(geo.positions, c.moments, c.areas))
    args = (e.src, e.dst, e.length, t.ghost_index, geo.ghosts.front, t.points,
            geo.centroids, n, shortest)
    start = voronoi_kernels.run_starts(e.src, chunk)
    want = voronoi_kernels.front_bias(*args)
    assert np.any(want != 0.0)
    np.testing.assert_array_equal(voronoi_kernels.front_bias_parallel(*args, start), want)


@PROPERTY
@given(seed=seeds, chunk=chunks)
def test_circumcentres(seed, chunk):
    geo = _geometry(seed)
    t = geo._mesh
    rng = np.random.default_rng(seed)
    m = len(t.triangles)
    kept = rng.integers(0, m + 1)  # some triangles keep an old circumcentre
    cc_old = rng.normal(size=(kept, 2))
    rad_old = rng.random(kept)
    changed = rng.random(m) < 0.5
    want = delaunay_kernels.refresh_circumcentres(t.points, t.triangles, cc_old, rad_old,
                                                  changed)
    got = delaunay_kernels.refresh_circumcentres_parallel(t.points, t.triangles, cc_old,
                                                          rad_old, changed, chunk)
    same_outputs(want, got)


def _grouped_edges(rng, n, per_cell):
    deg = rng.integers(0, per_cell + 1, n)
    deg[rng.integers(0, n)] = 3 * per_cell  # one run longer than small chunks
    i = np.repeat(np.arange(n), deg)
    j = rng.integers(0, n, len(i))
    return i, j


def test_run_starts_cut_between_cells():
    i = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2, 2, 5, 5])
    np.testing.assert_array_equal(voronoi_kernels.run_starts(i, 4), [0, 5, 10, 12])
    np.testing.assert_array_equal(voronoi_kernels.run_starts(i, 2), [0, 3, 5, 10, 10, 10, 12])
    assert len(voronoi_kernels.run_starts(i[::-1].copy(), 4)) == 0  # not grouped
    np.testing.assert_array_equal(voronoi_kernels.run_starts(i[:0], 4), [0])


@PROPERTY
@given(seed=seeds, n=st.integers(0, 60), chunk=chunks, shuffled=st.booleans())
def test_run_starts_parallel(seed, n, chunk, shuffled):
    rng = np.random.default_rng(seed)
    i, _ = _grouped_edges(rng, max(n, 1), 7)
    i = i[:n * 4]  # some lists end inside a run, some are empty
    if shuffled and len(i) > 1:
        k = rng.integers(1, len(i))
        i[k - 1], i[k] = i[k] + 1, i[k - 1]  # one descent somewhere
    np.testing.assert_array_equal(voronoi_kernels.run_starts_parallel(i, chunk),
                                  voronoi_kernels.run_starts(i, chunk))


@PROPERTY
@given(seed=seeds, n=st.integers(0, 40), m=st.integers(0, 120), parts=st.integers(1, 6))
def test_corner_lists(seed, n, m, parts):
    """Each cell's corners in triangle order, their offsets and the first cell in no
    triangle, however the cells are cut among the threads (some ranges empty, some corners
    not cells)."""
    tris = np.random.default_rng(seed).integers(0, n + 5, (m, 3))
    same_outputs(voronoi_kernels.corner_lists(tris, n),
                 voronoi_kernels.corner_lists_parallel(tris, n, parts))


@PROPERTY
@given(seed=seeds, chunk=chunks, parallel_path=st.booleans())
def test_edges_come_grouped_by_cell(seed, chunk, parallel_path):
    """What ``grouped_starts`` relies on without checking: the per-cell pass's edges and the
    contacts drawn from them come grouped by cell (i non-decreasing), on either path."""
    pts, height = lattice(9, 12, jitter=0.15, seed=seed)
    b = Boundary(height=height)
    with threaded(chunk) if parallel_path else contextlib.nullcontext():
        geo = Geometry(pts, b, tracker=MeshTracker(b))
        src, i = geo._edges.src, geo.neighbours.i
    assert np.all(np.diff(src) >= 0) and np.all(np.diff(i) >= 0)
    assert len(np.unique(i)) == geo.n  # every cell has a contact, each in one run


@PROPERTY
@given(seed=seeds, n=st.integers(0, 60), chunk=chunks)
def test_grouped_starts(seed, n, chunk):
    """On a list grouped by cell (the per-cell pass's and the contacts' edges), the chunk
    starts without the grouping check are ``run_starts``'."""
    i, _ = _grouped_edges(np.random.default_rng(seed), max(n, 1), 7)
    i = i[:n * 4]
    np.testing.assert_array_equal(voronoi_kernels.grouped_starts(i, chunk),
                                  voronoi_kernels.run_starts(i, chunk))


@PROPERTY
@given(seed=seeds, chunk=chunks, alpha=st.floats(1.0, 12.0))
def test_alpha_boundary(seed, chunk, alpha):
    """The alpha complex's boundary sides (in the serial kernel's rows) and covered points
    of a cells' mesh, whatever the chunks; at small alpha many points are lone."""
    mesh = _geometry(seed).ghosts.mesh
    args = (mesh.triangles, mesh.neighbours, mesh.circumcentres[1], alpha, len(mesh.points),
            mesh.frame[0])
    same_outputs(ghost_kernels.alpha_boundary(*args),
                 ghost_kernels.alpha_boundary_parallel(*args, chunk))


@PROPERTY
@given(seed=seeds, n=st.integers(0, 5000), threads=st.integers(2, 5))
def test_exp_in_threads(seed, n, threads):
    """numpy's exp in pieces on Python threads: one call's numbers, wherever the cuts fall
    (the pair force's gaussian on the parallel path)."""
    rng = np.random.default_rng(seed)
    # the pair force's arguments -(r/a)^2, down to where exp underflows, and some extremes
    x = np.where(rng.random(n) < 0.5, rng.normal(0.0, 30.0, n), -rng.uniform(0.0, 800.0, n))
    x[::97] = -np.inf
    x[5::211] = np.nan
    want = np.exp(x)
    saved = parallel.threads(), parallel.CHUNK
    parallel.set_threads(threads)
    parallel.CHUNK = 7
    try:
        got = parallel.exp_inplace(x)
    finally:
        parallel.set_threads(saved[0])
        parallel.CHUNK = saved[1]
    assert got is x
    np.testing.assert_array_equal(got, want)


def test_exp_in_threads_when_no_thread_can_start():
    """A pool that takes no more work (the interpreter shutting down) leaves each piece to
    the caller: one call's numbers, and no piece taken twice."""
    x = -np.linspace(0.0, 50.0, 4 * parallel.CHUNK + 7)
    want = np.exp(x)
    saved = parallel.threads()
    parallel.set_threads(2)
    try:
        parallel.exp_inplace(x.copy())
        parallel._pool.shutdown()
        np.testing.assert_array_equal(parallel.exp_inplace(x.copy()), want)
    finally:
        parallel._forget_pool()
        parallel.set_threads(saved)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork here")
def test_exp_in_threads_after_a_fork():
    """A forked child (a process pool's worker) has none of its parent's pool threads: its
    exp in pieces and its spare thread (``parallel.ahead``) are its own instead of waiting
    forever on the parent's."""
    x = -np.linspace(0.0, 50.0, 4 * parallel.CHUNK + 7)  # long enough to be cut in pieces
    want = np.exp(x)
    saved = parallel.threads()
    parallel.set_threads(2)
    try:
        # the parent's pool with all its threads (a long first piece keeps the first busy
        # while the second piece is handed out), then waiting idle, as between two steps
        parallel.exp_inplace(-np.linspace(0.0, 50.0, 2_000_000))
        assert parallel.ahead(sum, [1, 2]).result() == 3  # and the spare thread (ahead)
        time.sleep(0.2)
        read, write = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: at most 20 s, then it is killed
            signal.alarm(20)
            ok = (np.array_equal(parallel.exp_inplace(x.copy()), want)
                  and parallel.ahead(sum, [3, 4]).result() == 7)
            os.write(write, b"1" if ok else b"0")
            os._exit(0)
        os.close(write)
        _, status = os.waitpid(pid, 0)
        answer = os.read(read, 1)
        os.close(read)
    finally:
        parallel.set_threads(saved)
    assert os.WIFEXITED(status) and answer == b"1"


@PROPERTY
@given(seed=seeds, n=st.integers(1, 60), chunk=chunks)
def test_edge_sums(seed, n, chunk):
    rng = np.random.default_rng(seed)
    i, j = _grouped_edges(rng, n, 7)
    start = voronoi_kernels.run_starts(i, chunk)
    values = rng.normal(size=(n, 2))
    np.testing.assert_array_equal(voronoi_kernels.sum_differences_parallel(i, j, values, n,
                                                                           start),
                                  voronoi_kernels.sum_differences(i, j, values, n))
    area = rng.uniform(0.0, 10.0, n)
    if n > 2:
        area[rng.integers(0, n)] = np.nan
    np.testing.assert_array_equal(voronoi_kernels.smallest_around_parallel(area, i, j, start),
                                  voronoi_kernels.smallest_around(area, i, j))


@PROPERTY
@given(seed=seeds, n=st.integers(1, 60), chunk=chunks, grouped=st.booleans())
def test_pair_force(seed, n, chunk, grouped):
    """pair_force_sum on the parallel path (and its fall-back to the serial loops when the
    edges are not grouped by cell) gives the serial numbers."""
    rng = np.random.default_rng(seed)
    i, _ = _grouped_edges(rng, n, 7)
    if not grouped:
        i = rng.permutation(i)
    sep = rng.normal(0.0, 3.0, (len(i), 2))
    sep[rng.random(len(i)) < 0.05] = 0.0  # r = 0 edges
    areas = rng.uniform(-1.0, 20.0, n)
    a_cell = np.sqrt(np.maximum(areas, 0.0) / np.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        r, a, arg = rule_kernels._pair_exponent(i, sep, a_cell)
        want = rule_kernels._pair_sum(i, sep, r, a, np.exp(arg), 2 * 2.5, 2 * 0.7, 0.3, n)
        for w, g in zip((r, a, arg), rule_kernels._pair_exponent_parallel(i, sep, a_cell,
                                                                           chunk)):
            np.testing.assert_array_equal(g, w)
        with threaded(chunk):
            got = rule_kernels.pair_force_sum(i, sep, areas, 2.5, 0.7, 0.3, n)
        np.testing.assert_array_equal(got, want)


@PROPERTY
@given(seed=seeds, chunk=chunks, shake=st.floats(0.02, 0.3), still=st.integers(0, 24))
def test_flip_repair(seed, chunk, shake, still):
    """The points of a Delaunay mesh moved (by up to ``shake`` lattice spacings: a few flips
    to many, folds at the larger ones), all but the last ``still``, which are fixed points
    as the kept mesh's anchors are: the parallel repair flips the same edges in the same
    order, so mesh, adjacency and count are the serial repair's."""
    from cellsheet.geometry.triangulation import delaunay_adjacency

    rng = np.random.default_rng(seed)
    pts, _ = lattice(8, 8, jitter=0.1, seed=seed)
    tris, nbr = delaunay_adjacency(pts)
    moved = pts + rng.normal(0.0, shake * np.sqrt(7.1), pts.shape)
    fixed = len(pts) - still
    moved[fixed:] = pts[fixed:]
    m = len(tris)
    a_t, a_n = tris.copy(), nbr.copy()
    b_t, b_n = tris.copy(), nbr.copy()
    want = delaunay_kernels.repair(moved, a_t, a_n, m, 50 * m + 100, fixed)
    got = delaunay_kernels.repair_parallel(moved, b_t, b_n, m, 50 * m + 100, chunk, fixed)
    assert got == want
    np.testing.assert_array_equal(b_t, a_t)
    np.testing.assert_array_equal(b_n, a_n)


@PROPERTY
@given(seed=seeds, n=st.integers(1, 80), chunk=chunks, bad=st.sampled_from(
    ["none", "position", "velocity", "motility", "jumps", "zero_area"]))
def test_guard_scan(seed, n, chunk, bad):
    """The step guard's parallel scan reports the cell the serial scan reports: the first
    non-finite one per column in column order, else the first of the largest jump ratio."""
    from cellsheet import guard

    rng = np.random.default_rng(seed)
    before = rng.uniform(0.0, 20.0, (n, 2))
    position = before + rng.normal(0.0, 0.05, (n, 2))
    velocity, motility = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
    area = rng.uniform(1.0, 10.0, n)
    which = rng.integers(0, n, 3)
    if bad in ("position", "velocity", "motility"):
        arr = {"position": position, "velocity": velocity, "motility": motility}[bad]
        arr[which, rng.integers(0, 2)] = np.nan
        velocity[rng.integers(0, n)] = np.inf  # a later column too: the order decides
    elif bad == "jumps":
        position[which] += 3.0  # equal ratios where the areas are equal: the first wins
        area[which] = 2.0
    elif bad == "zero_area":
        area[which[0]] = 0.0
    args = (position, velocity, motility, before, 20.0, 0.0, area, 0.5)
    want = guard._scan(*args)
    assert guard._scan_parallel(*args, chunk) == want
    no_area = args[:6] + (np.empty(0),) + args[7:]
    assert guard._scan_parallel(*no_area, chunk) == guard._scan(*no_area)


@PROPERTY
@given(seed=seeds, n=st.integers(0, 60))
def test_ou_noise(seed, n):
    rng = np.random.default_rng(seed)
    areas = rng.uniform(-2.0, 40.0, n)
    areas[rng.random(n) < 0.1] = 0.0
    eta = rng.normal(size=(n, 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        np.testing.assert_array_equal(rule_kernels.ou_drift_parallel(areas, eta, 2.7, 0.13),
                                      rule_kernels.ou_drift(areas, eta, 2.7, 0.13))
    xi = rng.normal(size=(n, 2))
    a, b = eta.copy(), eta.copy()
    rule_kernels.ou_advance(a, xi, 0.01, 0.1, 1.3)
    rule_kernels.ou_advance_parallel(b, xi, 0.01, 0.1, 1.3)
    np.testing.assert_array_equal(b, a)


@PROPERTY
@given(seed=seeds, n=st.integers(1, 60), chunk=chunks, order=st.permutations(range(4)),
       used=st.integers(1, 4))
def test_fused_drift_passes(seed, n, chunk, order, used):
    """The fused drifts' parallel twins (pair exponent, velocity and motility passes) give the
    serial numbers for any subset of the terms in any order, edge runs cut everywhere."""
    rng = np.random.default_rng(seed)
    i, j = _grouped_edges(rng, n, 7)
    start = voronoi_kernels.run_starts(i, chunk)
    codes = np.array(order[:used], dtype=np.int64)
    sep = rng.normal(0.0, 3.0, (len(i), 2))
    sep[rng.random(len(i)) < 0.05] = 0.0  # r = 0 edges
    areas = rng.uniform(-1.0, 20.0, n)
    areas[rng.random(n) < 0.1] = np.nan
    velocity, motility, position, eta, front = (rng.normal(size=(n, 2)) for _ in range(5))
    with np.errstate(divide="ignore", invalid="ignore"):
        serial = fused.pair_exponent(i, sep, areas)
        for w, g in zip(serial, fused.pair_exponent_parallel(i, sep, areas, chunk)):
            np.testing.assert_array_equal(g, w)
        r, a, arg = serial
        gauss = np.exp(arg)
        v_args = (codes, n, velocity, motility, position, -0.5, -1.3, 0.4, 0.2, 2.6, i, sep, r,
                  a, gauss, 5.0, 1.4, 0.3)
        np.testing.assert_array_equal(fused.velocity_pass_parallel(*v_args, start),
                                      fused.velocity_pass(*v_args))
        m_args = (codes, n, motility, areas, eta, 2.7, 0.13, -0.9, 0.6, front, i, j, 0.35)
        np.testing.assert_array_equal(fused.motility_pass_parallel(*m_args, start),
                                      fused.motility_pass(*m_args))


@PROPERTY
@given(seed=seeds, n=st.integers(0, 60), with_motility=st.booleans(), chunk=chunks)
def test_copies_and_updates(seed, n, with_motility, chunk):
    """The mesh copy with room for the ghosts and the semi-implicit update: the serial
    kernels' arrays to the last bit."""
    rng = np.random.default_rng(seed)
    points, gext = rng.normal(size=(n, 2)), rng.normal(size=(n // 3, 2))
    source, gsrc = rng.integers(-1, n + 1, n), rng.integers(0, n + 1, n // 3)
    tris, nbr = rng.integers(-1, n + 1, (2 * n, 3)), rng.integers(-1, 2 * n, (2 * n, 3))
    for w, g in zip(voronoi_kernels.with_points(points, source, gext, gsrc, tris, nbr),
                    voronoi_kernels.with_points_parallel(points, source, gext, gsrc, tris,
                                                         nbr, chunk)):
        np.testing.assert_array_equal(g[:len(tris)] if g.ndim == 2 and g.shape[1] == 3
                                      else g, w[:len(tris)] if w.ndim == 2 and w.shape[1] == 3
                                      else w)
    state = [rng.normal(size=(n, 2)) for _ in range(5)]
    a, b = [x.copy() for x in state], [x.copy() for x in state]
    fused.semi_implicit_update(*a, 0.01, with_motility)
    fused.semi_implicit_update_parallel(*b, 0.01, with_motility, chunk)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(y, x)


@PROPERTY
@given(seed=seeds, chunk=chunks)
def test_output_order(seed, chunk):
    """The kept mesh's relabelling into output rows, on a strip with seam images."""
    geo = _geometry(seed)
    tracker = geo.tracker
    n = geo.n
    args = (tracker._src, tracker._wind, n, tracker._pts, tracker._tris, tracker._nbr)
    same_outputs(seam_kernels.output_order(*args),
                 seam_kernels.output_order_parallel(*args, chunk))
    # a kept mesh without one copy of winding 0 per cell is refused by both alike
    zero = np.flatnonzero(tracker._wind == 0)
    rng = np.random.default_rng(seed)
    a, b = rng.choice(zero, 2, replace=False)
    shared, outside, lacking = tracker._src.copy(), tracker._src.copy(), tracker._wind.copy()
    shared[a] = shared[b]  # two copies claim one cell
    outside[a] = n  # a copy of a cell that is not there
    lacking[a] = 1  # a cell without a copy of winding 0
    for src, wind in ((shared, tracker._wind), (outside, tracker._wind), (tracker._src, lacking)):
        bad = (src, wind, n, tracker._pts, tracker._tris, tracker._nbr)
        for kernel, extra in ((seam_kernels.output_order, ()),
                              (seam_kernels.output_order_parallel, (chunk,))):
            with pytest.raises(ValueError, match="one copy of winding 0 per cell"):
                kernel(*bad, *extra)


@PROPERTY
@given(seed=seeds, shake=st.floats(0.0, 0.5), wrap=st.integers(0, 5), born=st.integers(0, 9),
       chunk=chunks)
def test_follow_copies(seed, shake, wrap, born, chunk):
    """The kept mesh's copies followed to moved cells (some through the seam, some just
    born, so lacking every copy): the serial kernel's windings, positions, missing copies
    and counts."""
    geo = _geometry(seed)
    tracker, b = geo.tracker, geo.boundary
    rng = np.random.default_rng(seed)
    moved = geo.positions + rng.normal(0.0, shake, geo.positions.shape)
    moved[rng.permutation(geo.n)[:wrap], 1] += b.height * 0.9  # jumps across the seam
    moved = np.concatenate([moved, moved[rng.integers(0, geo.n, born)] + 0.3])
    b.wrap(moved)
    args = (moved, tracker._last_y, tracker._src, tracker._wind, b.height, b.margin,
            *tracker._inner)
    want = seam_kernels.follow_copies(*args)
    same_outputs(want, seam_kernels.follow_copies_parallel(*args, chunk))
    # the missing copies are the ones seam_copies asks for that no kept copy is, in its order
    wind, add_src, add_wind, stale = want[0], want[2], want[3], want[4]
    have = {(int(c), int(w)) for c, w in zip(tracker._src, wind)}
    need = list(zip(*(a.tolist() for a in seam_kernels.seam_copies(moved, b.height,
                                                                     b.margin))))
    assert list(zip(add_src.tolist(), add_wind.tolist())) == [q for q in need if q not in have]
    assert stale == len(tracker._src) - (len(need) - len(add_src))


@PROPERTY
@given(seed=seeds, extra=st.integers(0, 3), chunk=st.integers(1, 5000))
def test_per_row_loops_on_long_lists(seed, extra, chunk):
    """The per-edge and per-row twins on lists of thousands of rows, cut into tasks of any
    size (one row to more than the list)."""
    rng = np.random.default_rng(seed)
    n = 3 * 4096 + extra
    i = np.sort(rng.integers(0, n, 2 * n))
    sep = rng.normal(0.0, 3.0, (len(i), 2))
    areas = rng.uniform(-1.0, 20.0, n)
    a_cell = np.sqrt(np.maximum(areas, 0.0) / np.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        same_outputs(fused.pair_exponent(i, sep, areas),
                     fused.pair_exponent_parallel(i, sep, areas, chunk))
        same_outputs(rule_kernels._pair_exponent(i, sep, a_cell),
                     rule_kernels._pair_exponent_parallel(i, sep, a_cell, chunk))
    k = n + n // 3
    src = np.concatenate([rng.permutation(n), rng.integers(0, n, k - n)])
    wind = np.concatenate([np.zeros(n, dtype=np.int64), rng.choice([-1, 1], k - n)])
    pts = rng.normal(size=(k + 7, 2))
    tris = rng.integers(0, k + 7, (2 * k, 3))
    nbr = rng.integers(-1, 2 * k, (2 * k, 3))
    same_outputs(seam_kernels.output_order(src, wind, n, pts, tris, nbr),
                 seam_kernels.output_order_parallel(src, wind, n, pts, tris, nbr, chunk))


@pytest.mark.parametrize("scene, sets", [
    ("examples/hexanematic.toml", ["initial.columns=10", "initial.rows=12",
                                   "rules.area_gate.R_d=3.0",
                                   "rules.division_timer.initial_max=0.05"]),
    ("examples/island.toml", ["initial.radius=30"]),
    ("examples/wound.toml", []),
])
def test_every_geometry_is_the_same_threaded_in_small_chunks(scene, sets):
    """The strip, the island and the wound with every parallel kernel taken and cut into
    tasks of 37 rows (so every chunk boundary of every twin falls inside the sheet): the
    same state, bit for bit, at 1 and 2 threads."""
    if parallel.available() < 2:
        pytest.skip("numba offers one thread here")
    hashes = {}
    before = parallel.threads()
    try:
        for n in (1, 2):
            sim = cellsheet.Simulation(cellsheet.load_scene(
                scene, sets + ["output.path=''", f"run.threads={n}"]))
            with threaded(37):
                parallel.set_threads(n)
                sim.run(15)
            hashes[n] = _state_hash(sim)
    finally:
        parallel.set_threads(before)
    assert hashes[1] == hashes[2]
