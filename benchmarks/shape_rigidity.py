"""The rigidity transition of the shape energy in the periodic box: mean shape index and
effective diffusivity against the target shape index p0 (docs/shape_energy.md).

    python benchmarks/shape_rigidity.py [--scene examples/shape/periodic_box.toml]
        [--p0 3.5 3.6 ...] [--steps 30000] [--seed 1] [--figure docs/img/shape_rigidity.png]
        [--csv docs/data/shape_rigidity.csv]

For each p0 it runs the scene (``--set rules.shape_energy.p0=...``), storing every cell's
position, area and perimeter once an hour, and measures over the second half of the run:

- q̄ = ⟨P/√A⟩ over cells and frames;
- D_eff = MSD(Δ)/(4Δ) at the lag Δ = a quarter of the run, over every time origin of the
  second half, with the positions unwrapped across the box and the centre of mass removed;
  divided by the free-particle D0 of the scene's propulsion (measured too, in the run with
  ``rules.shape_energy.enabled=false``: no force at all).

It prints the table of docs/shape_energy.md, the knee of q̄(p0) (the p0 of the best
continuous hinge q̄ = a + s·max(p0 − k, 0), a least-squares grid search over k), and draws
the figure.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

import cellsheet

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "shape" / "periodic_box.toml"
P0S = (3.5, 3.6, 3.7, 3.75, 3.8, 3.85, 3.9, 4.0, 4.1)
P0_STAR = 3.81  # Bi et al. 2016 (v0 -> 0)


def run_one(scene_path, overrides, steps: int, seed: int, every_hr: float = 1.0) -> dict:
    """One run: q̄ and MSD-based D_eff over its second half."""
    scene = cellsheet.load_scene(scene_path, overrides=["output.path=''", *overrides])
    sim = cellsheet.Simulation(scene, seed=seed)
    box = sim.boundary
    every = max(1, int(round(every_hr / sim.dt)))
    frames = steps // every
    shaped = "shape_energy" in sim.rules
    last = sim.tissue.position.copy()
    unwrapped = [last.copy()]
    q = []
    start = time.perf_counter()
    for _ in range(frames):
        sim.run(every)
        pos = sim.tissue.position
        d = box.minimum_image(pos - last)
        unwrapped.append(unwrapped[-1] + d)
        last = pos.copy()
        if shaped:
            g = sim.geometry
            q.append(float(np.mean(g.perimeters / np.sqrt(g.areas))))
    wall = time.perf_counter() - start
    r = np.array(unwrapped)  # (F+1, N, 2)
    r = r - r.mean(axis=1, keepdims=True)  # the centre of mass drifts with the summed noise
    half = len(r) // 2
    lag = max(1, (len(r) - half) // 2)
    tail = r[half:]
    disp = tail[lag:] - tail[:-lag]
    msd = float(np.mean(np.sum(disp**2, axis=2)))
    dt_lag = lag * every * sim.dt
    return {"q": float(np.mean(q[len(q) // 2:])) if q else float("nan"),
            "msd": msd, "lag_hr": dt_lag, "D": msd / (4.0 * dt_lag),
            "cells": len(sim.tissue), "steps": sim.step_index, "seconds": wall}


def knee(p0: np.ndarray, q: np.ndarray) -> tuple[float, float, float]:
    """(k, a, s) of the least-squares hinge q = a + s·max(p0 − k, 0)."""
    best = (np.inf, 0.0, 0.0, 0.0)
    for k in np.arange(p0.min(), p0.max() + 1e-9, 0.001):
        x = np.maximum(p0 - k, 0.0)
        A = np.column_stack([np.ones_like(x), x])
        coef, *_ = np.linalg.lstsq(A, q, rcond=None)
        sse = float(np.sum((A @ coef - q) ** 2))
        if sse < best[0]:
            best = (sse, float(k), float(coef[0]), float(coef[1]))
    return best[1], best[2], best[3]


def figure(rows, D0, k, a, s, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p0 = np.array([r["p0"] for r in rows])
    q = np.array([r["q"] for r in rows])
    D = np.array([r["D"] for r in rows]) / D0
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    grid = np.linspace(p0.min() - 0.05, p0.max() + 0.05, 200)
    ax1.plot(grid, np.maximum(grid, P0_STAR), "k--", lw=1,
             label="Bi et al. 2016: q̄ = max(p0, 3.81)")
    ax1.plot(grid, a + s * np.maximum(grid - k, 0.0), color="tab:orange", lw=1,
             label=f"hinge fit, knee p0 = {k:.2f}")
    ax1.plot(p0, q, "o", color="tab:blue", label="cellsheet, periodic box")
    ax1.axvline(P0_STAR, color="grey", lw=0.5)
    ax1.set_xlabel("target shape index p0 = P0/√A0")
    ax1.set_ylabel("mean shape index q̄ = ⟨P/√A⟩")
    ax1.legend(fontsize=8)
    ax2.semilogy(p0, np.maximum(D, 1e-4), "o-", color="tab:blue")
    ax2.axvline(P0_STAR, color="grey", lw=0.5)
    ax2.set_xlabel("target shape index p0")
    ax2.set_ylabel("effective diffusivity D_eff / D0")
    ax2.set_title("D0: the same cells without shape_energy", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(SCENE))
    ap.add_argument("--p0", type=float, nargs="+", default=list(P0S))
    ap.add_argument("--steps", type=int, default=30000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--figure", default=str(ROOT / "docs" / "img" / "shape_rigidity.png"))
    ap.add_argument("--csv", default=str(ROOT / "docs" / "data" / "shape_rigidity.csv"))
    args = ap.parse_args()

    free = run_one(args.scene, [*args.set, "rules.shape_energy.enabled=false"], args.steps,
                   args.seed)
    D0 = free["D"]
    print(f"free cells (shape_energy off): D0 = {D0:.4g} µm²/hr (MSD at {free['lag_hr']:g} hr "
          f"= {free['msd']:.3g} µm², {free['seconds']:.0f} s)", flush=True)
    rows = []
    for p0 in args.p0:
        r = run_one(args.scene, [*args.set, f"rules.shape_energy.p0={p0}"], args.steps,
                    args.seed)
        r["p0"] = p0
        rows.append(r)
        print(f"p0 = {p0:.3f}: q̄ = {r['q']:.4f}, D_eff/D0 = {r['D'] / D0:.4g} "
              f"({r['seconds']:.0f} s)", flush=True)
    p0 = np.array([r["p0"] for r in rows])
    q = np.array([r["q"] for r in rows])
    k, a, s = knee(p0, q)
    print(f"\nknee of q̄(p0): {k:.3f} (hinge fit: plateau {a:.3f}, slope {s:.3f} above it); "
          f"Bi et al. 2016: 3.81\n")
    print("| p0 | q̄ (cellsheet) | q̄ (Bi et al. 2016: ≈ 3.81 below p0*, ≈ p0 above) | "
          f"MSD({rows[0]['lag_hr']:g} hr) (µm²) | D_eff/D0 (cellsheet) | Bi et al. 2016 |")
    print("|---:|---:|---:|---:|---:|---|")
    for r in rows:
        ref = "solid: D_eff/D0 ≈ 0" if r["p0"] < P0_STAR else "fluid: D_eff/D0 > 0"
        print(f"| {r['p0']:.2f} | {r['q']:.3f} | {max(r['p0'], P0_STAR):.2f} | "
              f"{r['msd']:.3g} | {r['D'] / D0:.3g} | {ref} |")
    path = Path(args.csv)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["p0", "q_mean", "D_eff_over_D0", "msd_um2", "lag_hr", "cells", "steps"])
        for r in rows:
            w.writerow([r["p0"], f"{r['q']:.5f}", f"{r['D'] / D0:.5g}", f"{r['msd']:.5g}",
                        r["lag_hr"], r["cells"], r["steps"]])
    figure(rows, D0, k, a, s, Path(args.figure))
    print(f"\nwrote {path} and {args.figure}")


if __name__ == "__main__":
    main()
