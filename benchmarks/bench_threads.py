"""Seconds per step against the number of threads, on a sheet of about 10⁵ cells.

    python benchmarks/bench_threads.py [--rows 2560 | --island RADIUS] [--threads 1,2]
                                       [--blocks 5] [--steps 3] [--warmup 3] [--no-kernels]

The sheet is the reference scene (examples/hexanematic.toml) with the strip made taller, as
in bench_scaling.py: ``initial.rows = 2560`` and 38 columns give N = 97 280 cells; or, with
``--island``, the colony of examples/island.toml (a free boundary all around) of that
radius: 950 µm gives about 4·10⁵ cells, whose front is a far smaller share of the sheet than
the tall strip's two sides. Output off. Each thread count runs in its own subprocess (``run.threads = k``), all started at
once and warmed up (imports, compilation, the first geometry, ``--warmup`` steps); then the
blocks are interleaved: block 1 of every count one after the other, then block 2, and so on,
one subprocess stepping at a time, so that a change of the machine's load hits every count
alike. Printed: the median over blocks of wall and CPU seconds per step, and the speed-up
against one thread (the ratio of the medians, and the median of the per-round ratios).

Unless ``--no-kernels``, a last subprocess at one thread times every compiled kernel the
step calls from Python (each wrapped in a timer after the warm-up) and prints each one's
share of the step, marked by whether it has a parallel twin: the serial rest bounds the
speed-up (Amdahl: 1 / (s + (1 - s) / k) on k threads for a serial share s).

Unless ``--no-probe``, each round also times three probe loops at every thread count, in
one more subprocess, right after the round's blocks: what the machine lets threads gain in
that same minute. ``exp``: ``math.exp`` of 2.5·10⁶ values, one pass (the pair force's
gaussian, compute-bound); ``triad``: ``a = b + s c`` over three arrays of 80 MiB (memory
bandwidth); ``chain``: dependent multiply-add chains, the same number on each thread
(latency, no memory). The thread counts alternate call by call (three calls each, the
median), and the round also prints the CPU time the hypervisor took (the steal column of
``/proc/stat``) while the probes ran. A step that gains less than the probes on 2 threads
has serial parts to find; one that gains as much as ``exp`` and ``triad`` allow is at what
the machine gives.

The machine may be shared: compare ratios within one run.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from block_worker import BlockWorker
from bench_floor import compiled_loops

HERE = Path(__file__).resolve().parent
SCENE = HERE.parent / "examples" / "hexanematic.toml"
ISLAND = HERE.parent / "examples" / "island.toml"
COLUMNS = 38


def _simulation(rows: int, threads: int, island: float = 0.0):
    import cellsheet

    if island:  # the whole colony: a free boundary all around, no wall, no seam
        scene = cellsheet.load_scene(ISLAND, [f"initial.radius={island}", "output.path=''",
                                              f"run.threads={threads}"])
        return cellsheet.Simulation(scene)
    scene = cellsheet.load_scene(SCENE, [f"initial.rows={rows}", f"initial.columns={COLUMNS}",
                                         "output.path=''", f"run.threads={threads}"])
    return cellsheet.Simulation(scene)


def worker(rows: int, threads: int, warmup: int, island: float) -> None:
    """Build and warm up, then run one block per line read from stdin ("steps"), answering
    each with a JSON line."""
    sim = _simulation(rows, threads, island)
    sim.run(warmup)
    print(json.dumps({"ready": True, "n": len(sim.tissue), "threads": sim.threads}),
          flush=True)
    for line in sys.stdin:
        steps = int(line)
        a = len(sim.tissue)
        t, c = time.perf_counter(), time.process_time()
        sim.run(steps)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        print(json.dumps({"wall": wall / steps, "cpu": cpu / steps,
                          "n": 0.5 * (a + len(sim.tissue))}), flush=True)


def kernel_worker(rows: int, steps: int, warmup: int, island: float) -> dict:
    """One thread: every module-level compiled kernel the step reaches from Python, timed."""
    import importlib

    from numba.core.registry import CPUDispatcher

    sim = _simulation(rows, 1, island)
    sim.run(warmup)  # every kernel compiled or loaded: replacing the module names is safe now
    spent = collections.defaultdict(float)
    twins = set()
    wrapped = {}
    modules = ["cellsheet.geometry.voronoi_kernels", "cellsheet.geometry.delaunay_kernels",
               "cellsheet.geometry.ghost_kernels", "cellsheet.geometry.seam_kernels",
               "cellsheet.geometry.tracking", "cellsheet.geometry.geometry",
               "cellsheet.geometry.triangulation", "cellsheet.boundary", "cellsheet.guard",
               "cellsheet.scheduler", "cellsheet.colonies", "cellsheet_rules.kernels",
               "cellsheet_rules.forces", "cellsheet_rules.motility", "cellsheet_rules.fused"]
    for name in modules:
        mod = importlib.import_module(name)
        for attr, f in list(vars(mod).items()):
            if not isinstance(f, CPUDispatcher):
                continue
            key = f"{f.py_func.__module__.rsplit('.', 1)[-1]}.{f.py_func.__name__}"
            home = importlib.import_module(f.py_func.__module__)
            if hasattr(home, f.py_func.__name__ + "_parallel"):
                twins.add(key)
            if id(f) not in wrapped:
                def timed(*args, _f=f, _key=key):
                    t = time.perf_counter()
                    out = _f(*args)
                    spent[_key] += time.perf_counter() - t
                    return out
                wrapped[id(f)] = timed
            setattr(mod, attr, wrapped[id(f)])
    t = time.perf_counter()
    sim.run(steps)
    total = time.perf_counter() - t
    return {"n": len(sim.tissue), "total": total / steps,
            "kernels": {k: v / steps for k, v in spent.items()}, "twins": sorted(twins)}


def probe_worker(counts: list[int]) -> None:
    """The probe loops (module doc), compiled, then one round per line read from stdin: each
    loop at each thread count, the median of 3 calls, as a JSON line of seconds."""
    import math

    import numba
    import numpy as np

    @numba.njit(parallel=True, cache=False)
    def exp_pass(x, out):
        for c in numba.prange((x.shape[0] + 1023) // 1024):
            for i in range(c * 1024, min(x.shape[0], (c + 1) * 1024)):
                out[i] = math.exp(x[i])

    floor = compiled_loops(True)  # bench_floor.py's triad and multiply-add chain
    triad, chain = floor["triad"], floor["fma_chain"]

    x = -3.0 * np.random.default_rng(0).random(2_500_000)
    ex = np.empty_like(x)
    n = 80 * 2**20 // 8
    a, b, c = np.zeros(n), np.ones(n), np.full(n, 2.0)
    # as many chains as every count divides (each thread gets the same number of chains)
    y = np.ones((math.lcm(*counts), 1))
    loops = {"exp": lambda: exp_pass(x, ex), "triad": lambda: triad(a, b, c, 3.0),
             "chain": lambda: chain(y, 40_000_000 // len(y))}
    for k in counts:  # compile and fault the pages in at every count
        numba.set_num_threads(k)
        for fn in loops.values():
            fn()
    print(json.dumps({"ready": True}), flush=True)
    for _ in sys.stdin:
        out = {}
        steal = _steal()
        for name, fn in loops.items():
            t = {k: [] for k in counts}
            for _ in range(3):  # the counts alternate, so a change of load hits them alike
                for k in counts:
                    numba.set_num_threads(k)
                    t0 = time.perf_counter()
                    fn()
                    t[k].append(time.perf_counter() - t0)
            for k in counts:
                out[f"{name} {k}"] = statistics.median(t[k])
        if steal is not None:
            out["steal"] = _steal() - steal
        print(json.dumps(out), flush=True)


def _steal() -> float | None:
    """Seconds of CPU time the hypervisor has taken from this machine's CPUs (the steal
    column of /proc/stat), or None where there is no such file."""
    try:
        with open("/proc/stat") as fh:
            fields = fh.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _worker(rows: int, threads: int, warmup: int, island: float) -> BlockWorker:
    return BlockWorker(__file__, ["--worker", str(threads), "--rows", str(rows),
                                  "--warmup", str(warmup), "--island", str(island)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=2560, help="initial.rows (38 columns)")
    ap.add_argument("--island", type=float, default=0.0,
                    help="instead of the strip, examples/island.toml with this initial.radius "
                         "(µm; 950: about 4·10⁵ cells)")
    ap.add_argument("--threads", default="", help="thread counts, comma-separated "
                                                  "(default: 1, 2, ..., every core)")
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--steps", type=int, default=3, help="steps per block")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--no-kernels", action="store_true", help="skip the kernel breakdown")
    ap.add_argument("--no-probe", action="store_true",
                    help="skip the probe loops (exp, triad, chain) of each round")
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--probe-worker", help=argparse.SUPPRESS)
    ap.add_argument("--kernel-worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker is not None:
        worker(args.rows, args.worker, args.warmup, args.island)
        return
    if args.probe_worker:
        probe_worker([int(k) for k in args.probe_worker.split(",")])
        return
    if args.kernel_worker:
        print(json.dumps(kernel_worker(args.rows, args.steps, args.warmup, args.island)))
        return

    import numba

    top = int(numba.config.NUMBA_NUM_THREADS)
    counts = ([int(k) for k in args.threads.split(",")] if args.threads
              else list(range(1, top + 1)))
    workers = {k: _worker(args.rows, k, args.warmup, args.island) for k in counts}
    ready = {k: w.read() for k, w in workers.items()}
    probe = (None if args.no_probe or len(counts) < 2 else
             BlockWorker(__file__, ["--probe-worker", ",".join(map(str, counts))]))
    if probe is not None:
        probe.read()
    rounds, probes = [], []
    for b in range(args.blocks):
        rounds.append({k: workers[k].block(str(args.steps)) for k in counts})
        print(f"  block {b + 1}/{args.blocks}: " + ", ".join(
            f"{k} thr {r['wall']:.3f} s/step" for k, r in rounds[-1].items()),
            file=sys.stderr, flush=True)
        if probe is not None:
            probes.append(probe.block())
    for w in [*workers.values(), *([probe] if probe is not None else [])]:
        w.close()

    n = statistics.mean(r[counts[0]]["n"] for r in rounds)
    sheet = (f"examples/island.toml, initial.radius = {args.island:g}" if args.island else
             f"reference scene, initial.rows = {args.rows}")
    print(f"seconds per step against threads, N = {n:.0f} cells ({sheet}); "
          f"{args.blocks} interleaved blocks of {args.steps} "
          f"steps; machine: {os.cpu_count()} cores, numba offers {top}; load average "
          f"{os.getloadavg()[0]:.1f} at the end")
    print(f"{'threads':>7} {'s/step':>8} {'CPU s/step':>10} {'µs/cell-step':>12} "
          f"{'speed-up':>8} {'per-round':>9}")
    base = statistics.median(r[counts[0]]["wall"] for r in rounds)
    for k in counts:
        wall = statistics.median(r[k]["wall"] for r in rounds)
        cpu = statistics.median(r[k]["cpu"] for r in rounds)
        paired = statistics.median(r[counts[0]]["wall"] / r[k]["wall"] for r in rounds)
        print(f"{ready[k]['threads']:>7} {wall:>8.4f} {cpu:>10.4f} {wall / n * 1e6:>12.2f} "
              f"{base / wall:>7.2f}x {paired:>8.2f}x")

    if probes:
        print(f"\nspeed-up against {counts[0]} thread{'s' if counts[0] > 1 else ''} in each "
              f"round: the step, and the probe loops run right after it (median over rounds; "
              f"each round's in brackets)")
        for k in counts[1:]:
            step = [r[counts[0]]["wall"] / r[k]["wall"] for r in rounds]
            cols = [("step", step)] + [
                (name, [p[f"{name} {counts[0]}"] / p[f"{name} {k}"] for p in probes])
                for name in ("exp", "triad", "chain")]
            print(f"{k:>3} threads: " + "; ".join(
                f"{name} {statistics.median(v):.2f}x ({' '.join(f'{x:.2f}' for x in v)})"
                for name, v in cols))
        if all("steal" in p for p in probes):
            print("  CPU time taken by the hypervisor while the probes ran, per round: "
                  + " ".join(f"{p['steal']:.2f}" for p in probes) + " s")

    if args.no_kernels:
        return
    out = subprocess.run([sys.executable, __file__, "--kernel-worker", "--rows",
                          str(args.rows), "--steps", str(args.blocks * args.steps),
                          "--warmup", str(args.warmup), "--island", str(args.island)],
                         capture_output=True, text=True,
                         env={**os.environ, "PYTHONWARNINGS": "ignore"})
    if out.returncode:
        raise RuntimeError(f"kernel worker failed:\n{out.stderr[-3000:]}")
    prof = json.loads(out.stdout.strip().splitlines()[-1])
    total = prof["total"]
    print(f"\none thread, {args.blocks * args.steps} steps, N = {prof['n']}: "
          f"{total:.4f} s/step; kernels called from Python, by share of the step")
    print(f"{'kernel':<42} {'ms/step':>8} {'share':>6}  runs")
    par = 0.0
    for key, s in sorted(prof["kernels"].items(), key=lambda kv: -kv[1]):
        twin = key in prof["twins"]
        par += s if twin else 0.0
        if s / total >= 0.002:
            print(f"{key:<42} {s * 1e3:>8.2f} {s / total:>6.1%}  "
                  f"{'parallel' if twin else 'serial'}")
    rest = total - sum(prof["kernels"].values())
    print(f"{'(Python, numpy, the rest)':<42} {rest * 1e3:>8.2f} {rest / total:>6.1%}  serial")
    s = 1.0 - par / total
    bounds = ", ".join(f"{k} threads {1.0 / (s + (1.0 - s) / k):.2f}x" for k in counts
                       if k > 1)
    print(f"parallel kernels {par / total:.1%} of the step (their serial corner lists "
          f"included); Amdahl's bound: {bounds}")


if __name__ == "__main__":
    main()
