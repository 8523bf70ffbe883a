"""The physical floor of a cell-step: this machine's memory bandwidth and compute rate, and
what a step of the reference scene must touch per cell.

    python benchmarks/bench_floor.py [--threads 1,2] [--mib 512] [--repeat 7] [--cells 24320]
                                     [--no-step]

Prints three tables (docs/performance.md, "The physical floor"):

1. **Memory bandwidth**, stream-like kernels on arrays far larger than the last-level cache
   (``--mib`` per array; three arrays): copy ``a = b``, scale ``a = s b``, add ``a = b + c``,
   triad ``a = b + s c``, one compiled pass each (numba, ``prange`` over ``--threads``), and
   numpy's triad (two passes: ``np.multiply(c, s, out=a); np.add(a, b, out=a)``). Bytes are
   counted as STREAM counts them (copy 16, triad 24 per element: reads plus writes, without
   the write-allocate read a cache also makes), so the figures compare with published
   STREAM results. Then two *gathers* ``a[i] = b[idx[i]]``, ``idx`` sorted and ``idx`` a
   random permutation: the indirect reads a mesh kernel makes, in the best and the worst
   order (bytes: the 8 read, 8 written and 8 of index per element).
2. **Compute rate**: a compiled loop of independent multiply-adds along rows of 512 values
   that stay in the L1 cache (the compiler vectorises it; 2 flops each), a chain of
   multiply-adds each waiting for the last (the latency a branchy mesh kernel sees), and a
   matrix product through BLAS (numpy ``@``, the machine's practical peak).
3. **What a step touches**: a simulation of the reference scene (``--cells`` cells, a
   multiple of 38; default 24 320, where the ghosts on the perimeter weigh less than at
   1 520), stepped 20 + ``--steps`` times; the bytes per cell of every array the step's
   state and geometry hold (the tissue's columns, the kept mesh, the ghosts and the mesh
   with them, the Voronoi products), which a step must at least write once and read once,
   and the floor in µs per cell-step each bandwidth figure puts on them.

Each thread count runs in its own subprocess (``NUMBA_NUM_THREADS`` and
``OPENBLAS_NUM_THREADS`` set before numba and numpy load). Every figure is the best of
``--repeat`` repetitions, twice: from the wall time, and from the process's CPU time per
thread (the rate while the kernel had the cores; on a machine others load, the wall time
also holds the time they had them). The machine is shared: the figures vary from run to run
by tens of per cent, and the memory bus is shared with the other tenants' whatever the CPU
time says.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _best(fn, repeat: int, threads: int = 1) -> tuple[float, float]:
    """The shortest wall time of ``repeat`` calls of ``fn``, and the shortest CPU time of the
    process over ``threads`` (the time the call took while it had the cores: on a machine
    others load, the wall time includes theirs)."""
    fn()  # compile, fault the pages in
    wall = cpu = float("inf")
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t)
        cpu = min(cpu, (time.process_time() - c) / threads)
    return wall, cpu


def compiled_loops(par: bool) -> dict:
    """The stream, gather and multiply-add loops, compiled (``prange`` in parallel when
    ``par``; bench_threads.py's probes use the triad and the chain)."""
    import numba

    @numba.njit(parallel=par, cache=False)
    def copy(a, b):
        for i in numba.prange(a.size):
            a[i] = b[i]

    @numba.njit(parallel=par, cache=False)
    def scale(a, b, s):
        for i in numba.prange(a.size):
            a[i] = s * b[i]

    @numba.njit(parallel=par, cache=False)
    def add(a, b, c):
        for i in numba.prange(a.size):
            a[i] = b[i] + c[i]

    @numba.njit(parallel=par, cache=False)
    def triad(a, b, c, s):
        for i in numba.prange(a.size):
            a[i] = b[i] + s * c[i]

    @numba.njit(parallel=par, cache=False)
    def gather(a, b, idx):
        for i in numba.prange(a.size):
            a[i] = b[idx[i]]

    @numba.njit(parallel=par, cache=False)
    def fma_array(y, iters):
        # rows of y (each in the L1 cache) in parallel; along a row the multiply-adds are
        # independent, so the compiler vectorises them
        for r in numba.prange(y.shape[0]):
            for _ in range(iters):
                for k in range(y.shape[1]):
                    y[r, k] = y[r, k] * 0.999999 + 1e-7

    @numba.njit(parallel=par, cache=False)
    def fma_chain(y, iters):
        # one multiply-add after the other, each waiting for the last
        for r in numba.prange(y.shape[0]):
            v = y[r, 0]
            for _ in range(iters):
                v = v * 0.999999 + 1e-7
            y[r, 0] = v

    return {"copy": copy, "scale": scale, "add": add, "triad": triad, "gather": gather,
            "fma_array": fma_array, "fma_chain": fma_chain}


def machine_worker(threads: int, mib: int, repeat: int) -> dict:
    """Runs in a subprocess whose thread counts are set: bandwidth and flops."""
    import numba
    import numpy as np

    numba.set_num_threads(threads)
    loops = compiled_loops(threads > 1)
    copy, scale, add, triad = loops["copy"], loops["scale"], loops["add"], loops["triad"]
    gather, fma_array, fma_chain = loops["gather"], loops["fma_array"], loops["fma_chain"]

    n = mib * 2**20 // 8
    a, b, c = np.zeros(n), np.ones(n), np.full(n, 2.0)
    out = {"threads": threads, "numba_threads": numba.get_num_threads(), "elements": n}
    bw = {}

    def rate(key, nbytes, fn, table, reps=repeat):
        wall, cpu = _best(fn, reps, threads)
        table[key] = (nbytes / wall / 1e9, nbytes / cpu / 1e9)

    rate("copy", 16 * n, lambda: copy(a, b), bw)
    rate("scale", 16 * n, lambda: scale(a, b, 3.0), bw)
    rate("add", 24 * n, lambda: add(a, b, c), bw)
    rate("triad", 24 * n, lambda: triad(a, b, c, 3.0), bw)

    def np_triad():
        np.multiply(c, 3.0, out=a)
        np.add(a, b, out=a)

    rate("numpy triad (2 passes)", 24 * n, np_triad, bw)
    m = n // 2  # the gathers: a, b and an index of m elements each
    ga, gb = a[:m], b[:m]
    idx = np.arange(m, dtype=np.int64)
    rate("gather, sorted index", 24 * m, lambda: gather(ga, gb, idx), bw)
    idx = np.random.default_rng(0).permutation(m)
    rate("gather, random index", 24 * m, lambda: gather(ga, gb, idx), bw)
    out["bandwidth_GBs"] = bw
    del a, b, c, ga, gb, idx

    fl = {}
    y = np.ones((8 * threads, 512))
    iters = 20_000
    rate("independent multiply-adds (vectorised)", 2.0 * y.size * iters,
         lambda: fma_array(y, iters), fl)
    chain = 5_000_000
    rate("dependent multiply-add chain", 2.0 * y.shape[0] * chain,
         lambda: fma_chain(y, chain), fl)
    k = 2048
    ma, mb = np.random.default_rng(1).random((k, k)), np.random.default_rng(2).random((k, k))
    rate("matrix product (BLAS dgemm)", 2.0 * k**3, lambda: ma @ mb, fl, max(3, repeat // 2))
    out["GFLOPs"] = fl
    return out


def step_worker(cells: int, steps: int) -> dict:
    """The bytes per cell a step's arrays hold, and the step's own time, at ``cells``."""
    import numpy as np

    import cellsheet

    rows = max(1, round(cells / 38))
    scene = cellsheet.load_scene(HERE.parent / "examples" / "hexanematic.toml",
                                 [f"initial.rows={rows}", "output.path=''"])
    sim = cellsheet.Simulation(scene)
    sim.run(20)
    t, c = time.perf_counter(), time.process_time()
    sim.run(steps)
    per_step = (time.perf_counter() - t) / steps
    cpu_step = (time.process_time() - c) / steps
    n = len(sim.tissue)

    seen: set[int] = set()

    def arrays(obj, depth=0):
        """numpy arrays reachable from ``obj`` (attributes, dicts, lists, tuples)."""
        if depth > 4 or id(obj) in seen:
            return
        seen.add(id(obj))
        if isinstance(obj, np.ndarray):
            base = obj.base
            if not isinstance(base, np.ndarray):  # owns its memory (numpy's or numba's)
                yield obj
            elif id(base) not in seen:  # a view: the array it is a view of, once
                seen.add(id(base))
                yield base
            return
        if isinstance(obj, dict):
            items = obj.values()
        elif isinstance(obj, (list, tuple)):
            items = obj
        elif hasattr(obj, "__dict__") and not isinstance(obj, type):
            items = vars(obj).values()
        elif hasattr(obj, "__slots__"):
            items = [getattr(obj, s, None) for s in obj.__slots__]
        else:
            return
        for v in items:
            yield from arrays(v, depth + 1)

    tissue = sim.tissue
    # the tissue's columns: their rows, not the spare room its buffers keep for new cells
    sizes = {"tissue columns": sum(tissue[name].nbytes for name in tissue.snapshot()) / n}
    list(arrays(tissue))  # its buffers are not counted again below
    groups = {
        "kept mesh (tracker)": getattr(sim, "_tracker", None),
        "geometry (ghosts, Voronoi products)": sim._geometry,
    }
    for name, obj in groups.items():
        sizes[name] = sum(a.nbytes for a in arrays(obj)) / n if obj is not None else 0.0
    return {"cells": n, "s_per_step": per_step, "us_per_cell_step": per_step / n * 1e6,
            "cpu_us_per_cell_step": cpu_step / n * 1e6,
            "bytes_per_cell": sizes}


def _sub(args: list[str], env: dict | None = None) -> dict:
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                         env={**os.environ, "PYTHONWARNINGS": "ignore", **(env or {})})
    if out.returncode:
        raise RuntimeError(f"worker {args} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", default="1,2", help="thread counts, comma-separated")
    ap.add_argument("--mib", type=int, default=512, help="MiB per array of the stream kernels")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--cells", type=int, default=24320)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--no-step", action="store_true", help="skip the simulation's table")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker == "machine":
        print(json.dumps(machine_worker(int(args.threads), args.mib, args.repeat)))
        return
    if args.worker == "step":
        print(json.dumps(step_worker(args.cells, args.steps)))
        return

    counts = [int(t) for t in args.threads.split(",")]
    runs = []
    for t in counts:
        env = {"NUMBA_NUM_THREADS": str(t), "OPENBLAS_NUM_THREADS": str(t),
               "OMP_NUM_THREADS": str(t)}
        runs.append(_sub(["--worker", "machine", "--threads", str(t), "--mib", str(args.mib),
                          "--repeat", str(args.repeat)], env))
        print(f"  measured {t} thread(s)", file=sys.stderr, flush=True)

    print(f"machine: {os.cpu_count()} cores, shared; load average {os.getloadavg()[0]:.1f} "
          f"at the end; best of {args.repeat}; arrays of {args.mib} MiB")
    head = "".join(f"{str(r['threads']) + ' thread' + 's' * (r['threads'] > 1):>14}"
                   for r in runs)
    print("each figure: from the best wall time / from the best CPU time per thread")
    print(f"\nmemory bandwidth, GB/s{'':<20}{head}")
    for key in runs[0]["bandwidth_GBs"]:
        print(f"  {key:<40}" + "".join(
            f"{r['bandwidth_GBs'][key][0]:7.1f} /{r['bandwidth_GBs'][key][1]:5.1f}"
            for r in runs))
    print(f"\ncompute, GFLOP/s{'':<26}{head}")
    for key in runs[0]["GFLOPs"]:
        print(f"  {key:<40}" + "".join(
            f"{r['GFLOPs'][key][0]:7.2f} /{r['GFLOPs'][key][1]:5.2f}" for r in runs))
    if args.no_step:
        return

    step = _sub(["--worker", "step", "--cells", str(args.cells), "--steps", str(args.steps),
                 "--threads", "1"], {"NUMBA_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    total = sum(step["bytes_per_cell"].values())
    print(f"\nwhat a step holds, reference scene at {step['cells']} cells (bytes per cell)")
    for key, v in step["bytes_per_cell"].items():
        print(f"  {key:<40}{v:10.0f}")
    print(f"  {'total':<40}{total:10.0f}")
    print(f"\nthe step: {step['us_per_cell_step']:.3f} µs per cell-step wall, "
          f"{step['cpu_us_per_cell_step']:.3f} CPU (1 thread, one block of {args.steps} "
          f"steps after 20)")
    print("floor from bandwidth: the held bytes written once and read once, "
          "µs per cell-step (and the step's multiple of it)")
    for key in ("triad", "gather, sorted index", "gather, random index"):
        for r in runs:
            floor = 2 * total / (max(r["bandwidth_GBs"][key]) * 1e9) * 1e6
            print(f"  {key:<28} {r['threads']} thread{'s' * (r['threads'] > 1)}: "
                  f"{floor:7.3f} µs  (the step: {step['cpu_us_per_cell_step'] / floor:5.1f}x "
                  f"in CPU time)")


if __name__ == "__main__":
    main()
