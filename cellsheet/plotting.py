"""Figures of a tessellation (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def tessellation_png(polygons, values, path, *, height: float, title: str = "",
                     label: str = "area (µm²)", cmap: str = "viridis", vmax=None,
                     x_min: float = 0.0) -> Path:
    """Draw cell polygons coloured by ``values``; cells crossing the seam are drawn at both
    ends of the strip so the picture is periodic."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    polys, vals = [], []
    for poly, v in zip(polygons, values):
        polys.append(poly)
        vals.append(v)
        lo, hi = poly[:, 1].min(), poly[:, 1].max()
        if lo < 0:
            polys.append(poly + (0.0, height))
            vals.append(v)
        if hi > height:
            polys.append(poly - (0.0, height))
            vals.append(v)
    xs = np.concatenate([p[:, 0] for p in polys]) if polys else np.array([0.0, 1.0])
    width = float(xs.max() - min(xs.min(), x_min))
    fig_w = 10.0
    fig_h = max(3.0, min(12.0, fig_w * height / max(width, 1e-9))) + 0.6
    fig, ax = plt.subplots(figsize=(fig_w, fig_h), dpi=110)
    pc = PolyCollection(polys, array=np.asarray(vals), cmap=cmap, edgecolors="k",
                        linewidths=0.25)
    if vmax is not None:
        pc.set_clim(0, vmax)
    ax.add_collection(pc)
    ax.set_xlim(min(xs.min(), x_min) - 1.0, xs.max() + 1.0)
    ax.set_ylim(0.0, height)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    ax.axvline(x_min, color="0.3", lw=1.0)  # the wall
    if title:
        ax.set_title(title)
    fig.colorbar(pc, ax=ax, label=label, shrink=0.8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def simulation_png(sim, path) -> Path:
    geo = sim.geometry
    poly = geo.polygons
    return tessellation_png([poly[k] for k in range(len(sim.tissue))], geo.areas, path,
                            height=sim.boundary.height, x_min=sim.boundary.x_min,
                            title=f"t = {sim.time:.1f} hr, {len(sim.tissue)} cells")
