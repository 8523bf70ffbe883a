"""Cost per step against tissue size, cellsheet against the scipy + shapely baseline.

    python benchmarks/bench_scaling.py [--sizes 1,4,16,64] [--blocks 5] [--full]
                                       [--csv PATH] [--plot PATH] [--no-baseline]
                                       [--threads 1]

The tissues are the reference scene (examples/hexanematic.toml) with the strip made
``f`` times higher (``initial.rows = 40 f``; 38 columns as in the paper), so N = 1520 f
cells: f = 1, 4, 16, 64 give N ≈ 1.5k, 6k, 25k, 100k, and ``--sizes 1,4,16,64,640`` adds
N = 972 800 ≈ 10⁶ (about 2 GiB and, on one core, a few seconds per step; at f > 64 the
baseline is not run, it would take minutes per step). Everything else is the reference
scene (output off). Each (implementation, size) runs in its own subprocess, which reports:

* the median over ``--blocks`` blocks of seconds per step (after warm-up steps that absorb
  imports, compilation and the first geometry), and µs per cell per step = that median over
  the mean number of cells during the blocks (cells divide while it runs);
* its peak resident memory, ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` of the subprocess
  (the whole process: interpreter, numpy, the tissue and the geometry), and the same peak
  and the seconds taken once the simulation is built (the initial sheet, before any step).

``--threads 1,2`` runs every cellsheet size at each thread count (``run.threads``, and
``NUMBA_NUM_THREADS`` in the subprocess); a cellsheet without the ``run.threads`` key runs
only ``--threads 1`` and says so.

The cellsheet sizes run interleaved (as ``bench_threads.py`` runs its thread counts): each
size's subprocess is started, builds its sheet and warms up, one after the other (so the
build and warm-up figures are those of a process alone); then block 1 of every size runs, one
subprocess stepping at a time, then block 2, and so on, so that a change of the machine's
load hits every size alike. Every size's process is alive at once, so the machine holds
their memory together (with f = 640 about 1.6 GiB for that size, twice that with
``--threads 1,2``); each process's peak is still its own. ``--sequential`` runs each size's
blocks in one go instead, one size after the other (the baseline always runs so).

Blocks are shorter at large N (about the same number of cell-steps per block); the baseline
at the largest sizes runs one step per block, which the table says. ``--full`` also runs the
whole reference scene (10⁴ steps, 1520 cells growing) in a subprocess and reports its wall
time including start-up and compilation, and its peak memory; the baseline's reference run
is projected from its seconds per step at 1.5k (it grows, so that is a lower bound).

The machine is shared and timings are noisy: compare ratios taken from the same run.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from block_worker import BlockWorker

HERE = Path(__file__).resolve().parent
SCENE = HERE.parent / "examples" / "hexanematic.toml"
BASE_ROWS, COLUMNS = 40, 38
CELL_STEPS_PER_BLOCK = {"cellsheet": 40_000, "baseline": 15_000}


BIG = 64  # above this factor the baseline is not run, and warm-up and blocks are fewer


def has_threads() -> bool:
    """Whether this cellsheet has the scene key ``run.threads``."""
    import attrs

    from cellsheet.scene.schema import RunConfig

    return "threads" in attrs.fields_dict(RunConfig)


def _scene(rows: int, threads: int = 1):
    import cellsheet

    extra = [f"run.threads={threads}"] if has_threads() else []
    return cellsheet.load_scene(SCENE, [f"initial.rows={rows}", f"initial.columns={COLUMNS}",
                                        "output.path=''", *extra])


def worker(impl: str, rows: int, steps: int, blocks: int, warmup: int,
           threads: int = 1, serve: bool = False) -> dict:
    """Runs in the subprocess: time ``blocks`` blocks of ``steps`` steps. With ``serve``, it
    prints ``{"ready": true}`` after the warm-up and then runs one block per line read from
    stdin, answering each with a JSON line, until stdin closes (``interleaved``)."""
    import resource

    import numpy as np

    t0 = time.perf_counter()
    import cellsheet

    sim = cellsheet.Simulation(_scene(rows, threads))
    build_s = time.perf_counter() - t0
    build_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if impl == "baseline":
        sys.path.insert(0, str(HERE))
        from baseline_scipy_shapely import BaselineSim

        model = BaselineSim.from_simulation(sim)
        del sim

        def run(k):
            model.run(k)

        def cells():
            return len(model.x)
    else:
        model = sim

        def run(k):
            model.run(k)

        def cells():
            return len(model.tissue)
    n0 = cells()
    run(warmup)
    warm = time.perf_counter() - t0
    per_step, cpu_step, sizes = [], [], []
    if serve:
        print(json.dumps({"ready": True}), flush=True)
    for _ in (sys.stdin if serve else range(blocks)):
        a = cells()
        t, c = time.perf_counter(), time.process_time()
        run(steps)
        per_step.append((time.perf_counter() - t) / steps)
        cpu_step.append((time.process_time() - c) / steps)
        sizes.append(0.5 * (a + cells()))
        if serve:
            print(json.dumps({"wall": per_step[-1], "n": sizes[-1]}), flush=True)
    blocks = len(per_step)
    med = statistics.median(per_step)
    cpu = statistics.median(cpu_step)
    n = float(np.mean(sizes))
    return {"impl": impl, "rows": rows, "threads": threads, "build_s": build_s,
            "build_rss_mib": build_rss, "n_start": n0, "n": n, "steps": steps,
            "blocks": blocks, "warmup_steps": warmup, "warmup_s": warm,
            "s_per_step": med, "s_per_step_min": min(per_step),
            "s_per_step_max": max(per_step), "us_per_cell_step": med / n * 1e6,
            "cpu_s_per_step": cpu, "cpu_us_per_cell_step": cpu / n * 1e6,
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def full_worker() -> dict:
    import resource

    t0, c0 = time.perf_counter(), time.process_time()
    import cellsheet

    scene = cellsheet.load_scene(SCENE, ["output.path=''"])
    sim = cellsheet.Simulation(scene)
    sim.run()
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "steps": sim.step_index,
            "n_end": len(sim.tissue),
            "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _sub(args: list[str], env: dict | None = None) -> dict:
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                         env={**os.environ, "PYTHONWARNINGS": "ignore", **(env or {})})
    if out.returncode:
        raise RuntimeError(f"worker {args} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _plan(impl: str, factor: int, blocks: int, threads: int = 1) -> tuple[list[str], dict]:
    """The worker's arguments and environment for one (implementation, size, threads)."""
    n = BASE_ROWS * factor * COLUMNS
    steps = max(1, round(CELL_STEPS_PER_BLOCK[impl] / n))
    warmup = 20 if impl == "cellsheet" else 1
    if impl == "cellsheet" and factor > 4:
        warmup = 5
    if impl == "cellsheet" and factor > BIG:
        warmup, blocks = 3, min(blocks, 3)
    if impl == "baseline" and factor >= 16:
        blocks = min(blocks, 3 if factor == 16 else 2)
    env = {"NUMBA_NUM_THREADS": str(threads)} if impl == "cellsheet" else {}
    return (["--worker", impl, "--rows", str(BASE_ROWS * factor), "--steps", str(steps),
             "--blocks", str(blocks), "--warmup", str(warmup), "--threads", str(threads)], env)


def measure(impl: str, factor: int, blocks: int, threads: int = 1) -> dict:
    """One size alone: its subprocess runs all its blocks in one go."""
    return _sub(*_plan(impl, factor, blocks, threads))


def interleaved(plans: list[tuple[str, int, int]], blocks: int) -> list[dict]:
    """Every (impl, factor, threads) of ``plans`` in its own subprocess, started and warmed
    up one after the other, then their blocks interleaved: block 1 of each, one subprocess
    stepping at a time, then block 2, ... Returns each subprocess's summary (``worker``), in
    the order of ``plans``, each with ``rounds``: its µs per cell-step in each round."""
    procs, wanted = [], []
    rounds = [[] for _ in plans]
    try:
        for impl, f, t in plans:
            args, env = _plan(impl, f, blocks, t)
            wanted.append(int(args[args.index("--blocks") + 1]))  # the size's own count
            procs.append(BlockWorker(__file__, [*args, "--serve"], env))
            procs[-1].read()  # ready: built and warmed up before the next one starts
        for b in range(max(wanted)):
            for p, k, (impl, f, t), mine in zip(procs, wanted, plans, rounds):
                if b < k:
                    r = p.block()
                    mine.append(r["wall"] / r["n"] * 1e6)
                    print(f"  block {b + 1}/{k} {impl} f = {f} threads {t}: "
                          f"{r['wall']:.4f} s/step", file=sys.stderr, flush=True)
        return [{**p.close(), "rounds": mine} for p, mine in zip(procs, rounds)]
    finally:
        for p in procs:
            p.kill()


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for impl, colour in (("cellsheet", "C0"), ("baseline", "C1")):
        name = "cellsheet" if impl == "cellsheet" else "scipy Voronoi + shapely"
        for key, style, what in (("us_per_cell_step", "o-", "wall"),
                                 ("cpu_us_per_cell_step", "s--", "CPU")):
            pts = sorted((r["n"], r[key]) for r in rows if r["impl"] == impl and key in r)
            if pts:
                ax.plot(*zip(*pts), style, color=colour, label=f"{name} ({what})")
    ax.axhline(1.0, color="grey", lw=0.8, ls=":", label="target 1 µs")
    ax.axhline(4.4, color="grey", lw=0.8, ls="-.", label="cellGPU CPU, 4.4 µs")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("cells N")
    ax.set_ylabel("µs per cell per step")
    ax.set_title("cost per cell-step, reference scene")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1,4,16,64",
                    help="strip height factors f (N = 1520 f), comma-separated")
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--full", action="store_true", help="also run the whole reference scene")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--threads", default="1",
                    help="thread counts of cellsheet (run.threads), comma-separated")
    ap.add_argument("--csv", type=Path)
    ap.add_argument("--plot", type=Path)
    ap.add_argument("--sequential", action="store_true",
                    help="run each size's blocks in one go, one size after the other")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--rows", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--steps", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--warmup", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker == "full":
        print(json.dumps(full_worker()))
        return
    if args.worker:
        print(json.dumps(worker(args.worker, args.rows, args.steps, args.blocks, args.warmup,
                                int(args.threads), args.serve)))
        return

    factors = [int(f) for f in args.sizes.split(",")]
    thread_counts = [int(t) for t in args.threads.split(",")]
    sys.path.insert(0, str(HERE.parent))
    if thread_counts != [1] and not has_threads():
        sys.exit("--threads: this cellsheet has no run.threads key (it steps on one thread); "
                 "give --threads 1")
    impls = ["cellsheet"] + ([] if args.no_baseline else ["baseline"])
    plans = [(impl, f, t) for f in factors for impl in impls
             if not (impl == "baseline" and f > BIG)
             for t in (thread_counts if impl == "cellsheet" else [1])]
    together = [] if args.sequential else [p for p in plans if p[0] == "cellsheet"]
    measured = dict(zip(together, interleaved(together, args.blocks))) if together else {}
    rows = []
    for impl, f, t in plans:
        r = measured.get((impl, f, t))
        if r is None:
            r = measure(impl, f, args.blocks, t)
        rows.append(r)
        print(f"  measured {impl:<9} N = {r['n']:>8.0f} threads {t}: "
              f"{r['s_per_step']:.4f} s/step", file=sys.stderr, flush=True)

    how = "sequential" if args.sequential else "cellsheet's sizes interleaved"
    print(f"cost per step (median of blocks, {how}; machine: {os.cpu_count()} cores, shared; load "
          f"average {os.getloadavg()[0]:.1f} at the end). Wall seconds, and the process's own "
          f"CPU seconds, which a busy machine inflates less")
    print(f"{'N':>8} {'impl':<10} {'thr':>3} {'s/step':>9} {'µs/cell-step':>13} "
          f"{'CPU µs/cell':>12} {'blocks x steps':>15} {'peak RSS MiB':>13} "
          f"{'built MiB':>10} {'build s':>8} {'warm-up s':>10}")
    for r in rows:
        print(f"{r['n']:8.0f} {r['impl']:<10} {r.get('threads', 1):3d} {r['s_per_step']:9.4f} "
              f"{r['us_per_cell_step']:13.2f} {r['cpu_us_per_cell_step']:12.2f} "
              f"{r['blocks']:>7} x {r['steps']:<6} "
              f"{r['peak_rss_mib']:13.0f} {r.get('build_rss_mib', float('nan')):10.0f} "
              f"{r.get('build_s', float('nan')):8.1f} {r['warmup_s']:10.1f}")
    if not args.no_baseline:
        print("\nbaseline / cellsheet (seconds per step, same run)")
        for f in factors:
            c = next(r for r in rows if r["impl"] == "cellsheet" and r["rows"] == BASE_ROWS * f)
            b = next((r for r in rows if r["impl"] == "baseline" and r["rows"] == BASE_ROWS * f),
                     None)
            if b is not None:
                print(f"{c['n']:8.0f}  {b['s_per_step'] / c['s_per_step']:8.1f}x")
    if len(thread_counts) > 1:
        print("\nspeed-up against threads (seconds per step at 1 thread / at T threads)")
        for f in factors:
            at = {r["threads"]: r for r in rows
                  if r["impl"] == "cellsheet" and r["rows"] == BASE_ROWS * f}
            if 1 in at:
                print(f"{at[1]['n']:8.0f}  " + "  ".join(
                    f"{t}: {at[1]['s_per_step'] / at[t]['s_per_step']:.2f}x"
                    for t in thread_counts if t in at))
    cs = [r for r in rows if r["impl"] == "cellsheet" and r.get("threads", 1) == 1]
    us = [r["us_per_cell_step"] for r in cs]
    print("\ntargets (cellsheet)")
    big = [r for r in cs if r["n"] >= 1500]
    if big:
        worst = max(r["us_per_cell_step"] for r in big)
        print(f"  ≤ 1 µs per cell per step at N ≥ 1500: worst {worst:.2f} µs  "
              f"{'met' if worst <= 1.0 else 'NOT met'}")
    if len(us) > 1:
        spread = max(us) / min(us)
        print(f"  flat within 1.5x from {cs[0]['n']:.0f} to {cs[-1]['n']:.0f} cells: "
              f"max/min = {spread:.2f}  {'met' if spread <= 1.5 else 'NOT met'}")
        if all("rounds" in r for r in cs):  # interleaved: the spread within each round
            common = min(len(r["rounds"]) for r in cs)
            per_round = [max(r["rounds"][b] for r in cs) / min(r["rounds"][b] for r in cs)
                         for b in range(common)]
            print(f"    the same within each of the {common} rounds all sizes ran: "
                  + ", ".join(f"{x:.2f}" for x in per_round)
                  + f"; median {statistics.median(per_round):.2f}")
    for r in cs:
        bound = 4096 if r["n"] > 900_000 else 1024 if r["n"] > 90_000 else None
        if bound:
            print(f"  peak memory at {r['n']:.0f} cells ≤ {bound} MiB, the initial sheet's "
                  f"build included: {r['peak_rss_mib']:.0f} MiB (built: "
                  f"{r['build_rss_mib']:.0f} MiB)  "
                  f"{'met' if r['peak_rss_mib'] <= bound else 'NOT met'}")

    if args.full:
        full = _sub(["--worker", "full"])
        print(f"\nreference run (examples/hexanematic.toml, {full['steps']} steps, 1520 -> "
              f"{full['n_end']} cells, no output), start-up and compilation included:")
        print(f"  cellsheet: {full['wall_s']:.1f} s wall ({full['cpu_s']:.1f} s CPU), peak RSS "
              f"{full['peak_rss_mib']:.0f} MiB"
              f"  (target ≤ 30 s: {'met' if full['wall_s'] <= 30 else 'NOT met'})")
        b = next((r for r in rows if r["impl"] == "baseline" and r["rows"] == BASE_ROWS), None)
        if b:
            proj = b["s_per_step"] * full["steps"]
            print(f"  baseline:  ≥ {proj:.0f} s projected ({b['s_per_step']:.3f} s/step at "
                  f"{b['n']:.0f} cells x {full['steps']} steps; the tissue grows), "
                  f"{proj / full['wall_s']:.0f}x")
        rows.append({"impl": "cellsheet_reference_run", "n": full["n_end"],
                     "steps": full["steps"], "wall_s": full["wall_s"],
                     "peak_rss_mib": full["peak_rss_mib"]})
    if args.csv:
        table = [{**r, "rounds": json.dumps(r["rounds"])} if "rounds" in r else r
                 for r in rows]  # a list in one CSV field, as JSON
        keys = sorted({k for r in table for k in r})
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(table)
        print(f"\ncsv: {args.csv}")
    if args.plot:
        plot([r for r in rows if "us_per_cell_step" in r], args.plot)
        print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
