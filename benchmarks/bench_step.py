"""Seconds per step of the reference scene, and the reference run's projected wall time.

    python benchmarks/bench_step.py [--steps 200] [--blocks 5] [--full]

Times ``--blocks`` blocks of ``--steps`` steps each (after a warm-up) and quotes the median
block; the projection multiplies the median by the scene's step count (10⁴). ``--full`` also
runs the whole reference scene once, without output, and prints its wall time and final size.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cellsheet

SCENE = Path(__file__).resolve().parent.parent / "examples" / "hexanematic.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--blocks", type=int, default=5)
    ap.add_argument("--full", action="store_true")
    args = ap.parse_args()

    scene = cellsheet.load_scene(SCENE)
    sim = cellsheet.Simulation(scene)
    sim.run(20)  # warm-up: first geometry, imports
    blocks = []
    for _ in range(args.blocks):
        t = time.perf_counter()
        sim.run(args.steps)
        blocks.append((time.perf_counter() - t) / args.steps)
    med = statistics.median(blocks)
    n = len(sim.tissue)
    print(f"cells: {n} (start 1520)")
    print(f"seconds per step: median {med:.5f} (min {min(blocks):.5f}, max {max(blocks):.5f}) "
          f"over {args.blocks} blocks of {args.steps} steps")
    print(f"µs per cell per step: {med / n * 1e6:.2f}")
    print(f"projected reference run ({scene.run.steps} steps at this size): "
          f"{med * scene.run.steps:.0f} s")
    if args.full:
        sim = cellsheet.Simulation(scene)
        t = time.perf_counter()
        sim.run()
        wall = time.perf_counter() - t
        print(f"full reference run: {wall:.0f} s wall, {sim.step_index} steps, "
              f"{len(sim.tissue)} cells at the end")


if __name__ == "__main__":
    main()
