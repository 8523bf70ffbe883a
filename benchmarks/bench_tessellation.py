"""Cost of the three ways of building each step's tessellation, and that they agree.

    python benchmarks/bench_tessellation.py [--rows 40] [--steps 40] [--blocks 3]

``boundary.tessellation``:
  track    the cells' Delaunay mesh is kept from step to step (edge flips, insertions) and
           the ghosts are inserted into it (the default)
  insert   the cells are triangulated afresh every step (Triangle), the ghosts inserted
  rebuild  cells and ghosts triangulated from scratch every step (two Triangle calls)

The three simulations run side by side in one process, blocks interleaved, so that a busy
machine slows them alike; the median block is quoted, as wall and as CPU seconds. At the end
the states are compared: track and insert must be identical to the last bit, rebuild equal
to round-off (it may resolve cocircular ties among ghosts differently).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import cellsheet

SCENE = Path(__file__).resolve().parent.parent / "examples" / "hexanematic.toml"
MODES = ("track", "insert", "rebuild")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=40, help="initial rows (38 columns each)")
    ap.add_argument("--steps", type=int, default=40, help="steps per block")
    ap.add_argument("--blocks", type=int, default=3)
    args = ap.parse_args()

    sims = {}
    for mode in MODES:
        scene = cellsheet.load_scene(SCENE, [f"initial.rows={args.rows}", "output.path=''",
                                             f"boundary.tessellation='{mode}'"])
        sims[mode] = cellsheet.Simulation(scene)
        sims[mode].run(5)  # warm-up: imports, compilation, the first mesh
    wall = {m: [] for m in MODES}
    cpu = {m: [] for m in MODES}
    for _ in range(args.blocks):
        for mode, sim in sims.items():
            t, c = time.perf_counter(), time.process_time()
            sim.run(args.steps)
            wall[mode].append((time.perf_counter() - t) / args.steps)
            cpu[mode].append((time.process_time() - c) / args.steps)
    print(f"{'tessellation':<13} {'cells':>7} {'s/step':>9} {'µs/cell-step':>13} "
          f"{'CPU µs/cell-step':>17} {'vs track':>9}")
    base = statistics.median(cpu["track"])
    for mode, sim in sims.items():
        n = len(sim.tissue)
        w, c = statistics.median(wall[mode]), statistics.median(cpu[mode])
        print(f"{mode:<13} {n:7d} {w:9.4f} {w / n * 1e6:13.2f} {c / n * 1e6:17.2f} "
              f"{c / base:8.2f}x")
    tracker = sims["track"]._tracker
    print(f"kept mesh: {tracker.repairs} repairs, {tracker.rebuilds} rebuilds, "
          f"{tracker.flips} flips in {sims['track'].step_index} steps")
    a, b, c = (sims[m].tissue for m in MODES)
    same = all(np.array_equal(getattr(a, k), getattr(b, k))
               for k in ("position", "velocity", "motility"))
    diff = float(np.abs(a.position - c.position).max()) if len(a) == len(c) else np.inf
    print(f"track vs insert: {'identical' if same else 'DIFFERENT'}; "
          f"track vs rebuild: max |Δx| = {diff:.1e} µm after {sims['track'].step_index} steps")


if __name__ == "__main__":
    main()
