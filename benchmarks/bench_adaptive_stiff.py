"""A stiff sheet: adaptive steps (run.tolerance) against fixed steps of the same mean cost.

The reference scene's sheet compressed to --area µm² (its lattice stiffens) and jittered by
--jitter lattice spacings (its closest pairs push hard at the start), run for --hours. For each
integrator with an error estimate: the adaptive run's steps tried (accepted + rejected), its
mean step (hours / steps tried) and CPU seconds; then the same integrator at that mean step,
fixed, and at 0.8 of it: whether it runs to the end or where the displacement guard stops it.

    python benchmarks/bench_adaptive_stiff.py [--area 2.5] [--jitter 0.3] [--tolerance 0.01]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cellsheet.errors import NumericalInstabilityError
from cellsheet.runner import prepare_run
from cellsheet.scene import load_scene

INTEGRATORS = {"stochastic_heun": ["rules.semi_implicit_euler.enabled=false",
                                   "rules.stochastic_heun.enabled=true"],
               "semi_implicit_euler": []}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--area", type=float, default=2.5)
    ap.add_argument("--jitter", type=float, default=0.3)
    ap.add_argument("--tolerance", type=float, default=0.01)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--columns", type=int, default=16)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    base = [f"initial.columns={args.columns}", f"initial.rows={args.columns}",
            f"initial.mean_area={args.area}", f"initial.jitter={args.jitter}",
            "initial.x_start=4.0", "run.stability_check=off", "output.path="] + args.set
    ticks = int(round(args.hours / 0.01))
    print(f"sheet {args.columns}x{args.columns}, area {args.area:g} µm², jitter "
          f"{args.jitter:g}, {args.hours:g} hr, tolerance {args.tolerance:g} µm")
    for name, switch in INTEGRATORS.items():
        scene = load_scene("cellsheet:hexanematic",
                           switch + base + [f"run.tolerance={args.tolerance}"])
        run = prepare_run(scene, output=False)
        sim = run.sim
        cpu = time.process_time()
        sim.run(ticks)
        cpu = time.process_time() - cpu
        tried = sim.steps_taken + sim.steps_rejected
        mean_dt = sim.time / tried
        dt = np.array(sim.step_stats["dt"])
        print(f"{name}: adaptive: {tried} steps tried ({sim.steps_rejected} rejected), mean "
              f"step {mean_dt:.4g} hr (first {dt[0]:.3g}, median {np.median(dt):.3g}, max "
              f"{dt.max():.3g}; stability limit {sim.stability_limit[0]:.3g} hr), "
              f"{cpu:.2f} CPU s")
        for factor in (1.0, 0.8):
            h = mean_dt * factor
            fixed = load_scene("cellsheet:hexanematic", switch + base + [f"run.dt={h!r}"])
            run = prepare_run(fixed, output=False)
            steps = int(round(args.hours / h))
            cpu = time.process_time()
            try:
                run.sim.run(steps)
                verdict = f"ran {steps} steps to the end"
            except NumericalInstabilityError as exc:
                verdict = f"stopped at step {exc.step} of {steps}: {str(exc).split(': ', 1)[1][:70]}…"
            cpu = time.process_time() - cpu
            print(f"  fixed dt = {h:.4g} hr ({factor:g} x the mean): {verdict} "
                  f"({cpu:.2f} CPU s)")


if __name__ == "__main__":
    main()
