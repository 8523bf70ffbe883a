"""Jamming and unjamming in one growing sheet: profiles of the shape index q(x) and of the
cells' mean-squared displacement by distance from the front, for the reference scene with the
shape energy (examples/shape/hexanematic_shape.toml) at several p0 and two motilities, and
without it (docs/shape_energy.md).

    python benchmarks/shape_sheet.py [--p0 3.7 3.9 4.1] [--kappa 0.5 1.05 2.1] [--steps 3000]
        [--seed 1] [--set KEY=VALUE] [--out docs/img/shape_sheet.png]
        [--csv docs/data/shape_sheet.csv]

Each run stores every cell's id, position and shape index once an hour (100 steps). Then:

- q(d): the mean of P/√A over the cells whose polygon is made of cells alone (no ghost
  neighbour: the front row's polygon is the boundary construction's), in bins of distance
  d = x_front − x from the front (x_front: the 99th percentile of x in that frame, so that a
  cell or two ahead of the sheet do not move it), over the last third of the run;
- MSD(d): over lags of ``--lag`` hours starting in the last half of the run, the mean
  squared cage-relative displacement of the cells in each bin of their starting d: each
  cell's displacement minus the mean displacement of its Voronoi neighbours at the start of
  the lag (the sheet's flow, its swirls and its expansion, removed: what is left is the cell
  leaving its cage, the rearrangement that a fluid has and a solid has not), y unwrapped
  across the seam, daughters followed from their birth.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

import cellsheet

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "shape" / "hexanematic_shape.toml"
BIN = 10.0  # µm
BINS = np.arange(0.0, 130.0 + BIN, BIN)
P0_STAR = 3.81


def run_one(scene_path, overrides, steps: int, seed: int) -> dict:
    scene = cellsheet.load_scene(scene_path, overrides=["output.path=''",
                                                        "output.figure=false", *overrides])
    sim = cellsheet.Simulation(scene, seed=seed)
    every = max(1, int(round(1.0 / sim.dt)))
    h = sim.boundary.height
    frames = []
    unwrapped: dict[int, np.ndarray] = {}
    last: dict[int, np.ndarray] = {}
    start = time.perf_counter()
    for k in range(steps // every + 1):
        if k:
            sim.run(every)
        t = sim.tissue
        g = sim.geometry
        ids = t.ids.copy()
        pos = t.position.copy()
        un = np.empty_like(pos)
        for r, i in enumerate(ids.tolist()):
            if i in last:
                d = pos[r] - last[i]
                d[1] -= h * np.round(d[1] / h)
                unwrapped[i] = unwrapped[i] + d
            else:
                unwrapped[i] = pos[r].copy()
            last[i] = pos[r]
            un[r] = unwrapped[i]
        q = g.perimeters / np.sqrt(g.areas)
        nb = g.neighbours
        frames.append({"ids": ids, "x": pos[:, 0], "un": un, "q": q,
                       "closed": ~g.ghost_contact, "nb": (nb.i.copy(), nb.j.copy()),
                       "front": float(np.percentile(pos[:, 0], 99.0))})
    return {"frames": frames, "cells": len(sim.tissue), "seconds": time.perf_counter() - start}


def q_profile(frames):
    """(mean q per bin, count per bin) over the last third of the frames."""
    s, c = np.zeros(len(BINS) - 1), np.zeros(len(BINS) - 1)
    for f in frames[-(len(frames) // 3):]:
        d = f["front"] - f["x"]
        keep = f["closed"]
        b = np.digitize(d[keep], BINS) - 1
        ok = (b >= 0) & (b < len(s))
        s += np.bincount(b[ok], weights=f["q"][keep][ok], minlength=len(s))
        c += np.bincount(b[ok], minlength=len(s))
    with np.errstate(invalid="ignore"):
        return s / c, c


def msd_profile(frames, lag: int):
    """(mean squared cage-relative displacement per bin of the starting d, count per bin)."""
    s, c = np.zeros(len(BINS) - 1), np.zeros(len(BINS) - 1)
    for a in range(len(frames) // 2, len(frames) - lag):
        f0, f1 = frames[a], frames[a + lag]
        n0 = len(f0["ids"])
        _, i0, i1 = np.intersect1d(f0["ids"], f1["ids"], return_indices=True)
        disp = np.full((n0, 2), np.nan)  # by row of frame a; NaN: gone by a + lag
        disp[i0] = f1["un"][i1] - f0["un"][i0]
        i, j = f0["nb"]
        ok = ~np.isnan(disp[j, 0])
        cnt = np.bincount(i[ok], minlength=n0)
        mean = np.column_stack([np.bincount(i[ok], weights=disp[j[ok], k], minlength=n0)
                                for k in (0, 1)])
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = disp - mean / cnt[:, None]
        good = ~np.isnan(rel[:, 0]) & (cnt >= 3)
        d = (f0["front"] - f0["x"])[good]
        b = np.digitize(d, BINS) - 1
        inside = (b >= 0) & (b < len(s))
        s += np.bincount(b[inside], weights=np.sum(rel[good][inside] ** 2, axis=1),
                         minlength=len(s))
        c += np.bincount(b[inside], minlength=len(s))
    with np.errstate(invalid="ignore"):
        return s / c, c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(SCENE))
    ap.add_argument("--p0", type=float, nargs="+", default=[3.7, 3.9, 4.1])
    ap.add_argument("--kappa", type=float, nargs="+", default=[0.5, 1.05, 2.1])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--lag", type=int, default=5, help="hours")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="any scene value, for every run")
    ap.add_argument("--out", default=str(ROOT / "docs" / "img" / "shape_sheet.png"))
    ap.add_argument("--csv", default=str(ROOT / "docs" / "data" / "shape_sheet.csv"))
    args = ap.parse_args()

    runs = []
    for kappa in args.kappa:
        for p0 in [None, *args.p0]:
            over = [*args.set, f"rules.propulsion.kappa={kappa}"]
            over.append("rules.shape_energy.enabled=false" if p0 is None
                        else f"rules.shape_energy.p0={p0}")
            r = run_one(args.scene, over, args.steps, args.seed)
            q, qc = q_profile(r["frames"])
            m, mc = msd_profile(r["frames"], args.lag)
            runs.append({"kappa": kappa, "p0": p0, "q": q, "qn": qc, "msd": m, "mn": mc,
                         "cells": r["cells"]})
            label = "off" if p0 is None else f"{p0:g}"
            print(f"kappa = {kappa:g}, p0 = {label}: {r['cells']} cells, "
                  f"{r['seconds']:.0f} s", flush=True)

    mid = 0.5 * (BINS[1:] + BINS[:-1])
    print("\n| κ | p0 | q, front 0–10 µm | q, bulk ≥ 40 µm | MSD front (µm²) | "
          "MSD bulk (µm²) | bulk q < 3.81? |")
    print("|---:|---:|---:|---:|---:|---:|---|")
    for r in runs:
        ok = r["qn"] > 20
        bulk = ok & (mid >= 40.0)
        okm = r["mn"] > 20
        bulk_m = okm & (mid >= 40.0)
        qb = float(np.sum(r["q"][bulk] * r["qn"][bulk]) / np.sum(r["qn"][bulk]))
        mb = float(np.sum(r["msd"][bulk_m] * r["mn"][bulk_m]) / np.sum(r["mn"][bulk_m]))
        label = "off" if r["p0"] is None else f"{r['p0']:g}"
        print(f"| {r['kappa']:g} | {label} | {r['q'][0]:.3f} | {qb:.3f} | "
              f"{r['msd'][0]:.3g} | {mb:.3g} | {'yes' if qb < P0_STAR else 'no'} |")
    path = Path(args.csv)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["kappa", "p0", "d_from_front_um", "q_mean", "q_cells", "msd_um2",
                    "msd_cells"])
        for r in runs:
            for k in range(len(mid)):
                w.writerow([r["kappa"], "off" if r["p0"] is None else r["p0"], mid[k],
                            f"{r['q'][k]:.5f}", int(r["qn"][k]), f"{r['msd'][k]:.5g}",
                            int(r["mn"][k])])
    figure(runs, mid, args, Path(args.out))
    print(f"\nwrote {path} and {args.out}")


def figure(runs, mid, args, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(args.kappa), figsize=(5.5 * len(args.kappa), 7.5),
                             sharex=True, squeeze=False)
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, len(args.p0)))
    for col, kappa in enumerate(args.kappa):
        ax_q, ax_m = axes[0, col], axes[1, col]
        for r in runs:
            if r["kappa"] != kappa:
                continue
            if r["p0"] is None:
                style = {"color": "grey", "ls": "--", "label": "no shape energy"}
            else:
                style = {"color": colours[list(args.p0).index(r["p0"])], "ls": "-",
                         "label": f"p0 = {r['p0']:g}"}
            ok = r["qn"] > 20
            ax_q.plot(mid[ok], r["q"][ok], marker="o", ms=3, **style)
            okm = r["mn"] > 20
            ax_m.semilogy(mid[okm], r["msd"][okm], marker="o", ms=3, **style)
        ax_q.axhline(P0_STAR, color="k", lw=0.6)
        ax_q.text(mid[-1], P0_STAR, " 3.81", va="bottom", ha="right", fontsize=8)
        ax_q.set_title(f"κ = {kappa:g} /hr")
        ax_q.set_ylabel("shape index q = P/√A")
        ax_m.set_ylabel(f"cage-relative MSD over {args.lag} hr (µm²)")
        ax_m.set_xlabel("distance from the front d (µm)")
        ax_q.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
