"""The run-state hash: a sha256 of every tissue column after N steps of a scene.

    python benchmarks/run_state_hash.py [--scene examples/hexanematic.toml] [--steps 1200]
                                        [--seed 1] [--set KEY=VALUE ...]

A refactor that must change no numbers keeps this hash: run it before and after. The hash
covers every column (ids, parents, birth times, positions, velocities, motilities, areas and
the rules' own columns such as the OU noise and division timers), in column-name order, and
the step index and time.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

import numpy as np

import cellsheet

SCENE = Path(__file__).resolve().parent.parent / "examples" / "hexanematic.toml"


def state_hash(sim) -> str:
    h = hashlib.sha256()
    h.update(np.int64(sim.step_index).tobytes())
    h.update(np.float64(sim.time).tobytes())
    for name in sorted(sim.tissue.columns):
        col = np.ascontiguousarray(sim.tissue[name])
        h.update(name.encode())
        h.update(str(col.dtype).encode())
        h.update(col.tobytes())
    return h.hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(SCENE))
    ap.add_argument("--steps", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    scene = cellsheet.load_scene(args.scene, overrides=["output.path=''", *args.set])
    sim = cellsheet.Simulation(scene, seed=args.seed)
    sim.run(args.steps)
    print(f"steps {sim.step_index}, cells {len(sim.tissue)}, time {sim.time:.4f} hr")
    print(f"run-state hash {state_hash(sim)}")


if __name__ == "__main__":
    main()
