"""The baseline: the reference step written the straightforward way, per step
``scipy.spatial.Voronoi`` plus shapely polygons, with none of cellsheet's geometry code.

    python benchmarks/baseline_scipy_shapely.py [--steps 20] [--columns 38] [--rows 40]

Same model as ``examples/hexanematic.toml`` (parameters are read from the scene): velocity
damping, propulsion κm, the Voronoi-neighbour pair potential on the cell's own area, the
wall; motility decay, OU noise σ(A)η, alignment, the bias to front ghosts; forward
Euler(-Maruyama), the OU update, the wall's motility damping, the periodic wrap; division
(timer, area, velocity and shape gates on the updated state, long-axis placement, half the
velocity to each, motility reset, new timers).

The boundary rule is the model's: the alpha shape of the cells (Delaunay triangles with
circumradius ≤ α, plus lone cells) offset outward by ``r_offset`` (``shapely.buffer``), with
ghosts every ``ghost_spacing`` or closer along the offset curve; periodic images within the
same margin close the strip. Its ghosts are placed along shapely's buffered curve, not by
cellsheet's edge/arc rule, so boundary cells differ slightly from cellsheet's; given the same
ghosts (``ghosts=`` of ``tessellate``) the areas, neighbours and drifts agree to round-off
(``tests/test_benchmarks.py``).

Per step: one alpha-shape Delaunay (scipy) and shapely union/buffer for the ghosts, one
``scipy.spatial.Voronoi`` of cells + ghosts + images, one shapely ``Polygon`` per cell for
its area and centroid, and the ridges for neighbours and front ghosts. The division gates
that need geometry tessellate the updated state only when the timer and velocity gates pass
someone, and that tessellation is reused by the next step when nobody divided.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
from scipy.spatial import Delaunay, Voronoi

SCENE = Path(__file__).resolve().parent.parent / "examples" / "hexanematic.toml"
DEGENERATE_EDGE = 1e-9  # a Voronoi edge shorter than this is not a contact (as in the model)


@dataclass
class Tessellation:
    areas: np.ndarray  # (N,)
    centroids: np.ndarray  # (N, 2)
    i: np.ndarray  # directed neighbour edges i -> j (cells only), (E,)
    j: np.ndarray
    separation: np.ndarray  # (E, 2) r_i - r_j, minimum image
    front: np.ndarray  # (N, 2) g_i
    far_point: np.ndarray  # (N, 2) furthest Voronoi vertex
    far_distance: np.ndarray  # (N,)


def periodic_images(points: np.ndarray, height: float, margin: float):
    y = points[:, 1]
    lo = np.flatnonzero(y < margin)
    hi = np.flatnonzero(y >= height - margin)
    ext = np.concatenate([points, points[lo] + (0.0, height), points[hi] - (0.0, height)])
    return ext, np.concatenate([np.arange(len(points)), lo, hi])


def shapely_ghosts(x: np.ndarray, height: float, alpha: float, r_offset: float,
                   spacing: float, x_min: float, wall_zone: float):
    """Ghosts along the offset alpha shape, and which of them are front ghosts."""
    margin = min(2 * alpha + r_offset + spacing, height)
    ext, _ = periodic_images(x, height, margin)
    tri = Delaunay(ext)
    p = ext[tri.simplices]
    a = np.hypot(*(p[:, 1] - p[:, 2]).T)
    b = np.hypot(*(p[:, 0] - p[:, 2]).T)
    c = np.hypot(*(p[:, 0] - p[:, 1]).T)
    d1, d2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area2 = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = a * b * c / (2 * area2)
    keep = radius <= alpha
    shape = shapely.union_all(shapely.polygons(p[keep]))
    covered = np.zeros(len(ext), dtype=bool)
    covered[tri.simplices[keep].ravel()] = True
    if (~covered).any():
        shape = shapely.union(shape, shapely.multipoints(ext[~covered]))
    rings = []
    for poly in shapely.get_parts(shapely.buffer(shape, r_offset)):
        rings.append(poly.exterior)
        rings.extend(poly.interiors)
    ghosts = []
    for ring in rings:
        n = max(1, int(np.ceil(ring.length / spacing)))
        pts = shapely.get_coordinates(shapely.line_interpolate_point(
            ring, np.arange(n) * ring.length / n))
        ghosts.append(pts)
    g = np.concatenate(ghosts) if ghosts else np.empty((0, 2))
    g = g[(g[:, 1] >= 0) & (g[:, 1] < height)]
    return g, g[:, 0] > x_min + wall_zone


def tessellate(x: np.ndarray, height: float, ghosts: np.ndarray, front: np.ndarray,
               margin: float) -> Tessellation:
    """Voronoi of cells + ghosts + periodic images: areas and centroids from shapely
    polygons, neighbours and front ghosts from the ridges, furthest vertices."""
    n = len(x)
    pts = np.concatenate([x, ghosts])
    ext, src = periodic_images(pts, height, margin)
    vor = Voronoi(ext)
    areas = np.empty(n)
    centroids = np.empty((n, 2))
    far_point = np.empty((n, 2))
    far_distance = np.empty(n)
    for k in range(n):
        region = vor.regions[vor.point_region[k]]
        if -1 in region or not region:
            raise RuntimeError(f"cell {k} has an open Voronoi region")
        verts = vor.vertices[region]
        poly = shapely.Polygon(verts)
        areas[k] = poly.area
        c = poly.centroid
        centroids[k] = (c.x, c.y)
        d = np.hypot(*(verts - x[k]).T)
        best = int(np.argmax(d))
        far_point[k] = verts[best]
        far_distance[k] = d[best]
    rp = vor.ridge_points
    rv = np.asarray(vor.ridge_vertices)
    finite = (rv >= 0).all(axis=1)
    length = np.full(len(rp), np.inf)
    length[finite] = np.hypot(*(vor.vertices[rv[finite, 0]] - vor.vertices[rv[finite, 1]]).T)
    contact = length > DEGENERATE_EDGE
    # directed edges from each original cell: both orientations of every ridge
    a = np.concatenate([rp[:, 0], rp[:, 1]])
    b = np.concatenate([rp[:, 1], rp[:, 0]])
    contact = np.concatenate([contact, contact])
    mine = (a < n) & contact
    a, b = a[mine], b[mine]
    is_cell = src[b] < n
    i, w = a[is_cell], b[is_cell]
    separation = x[i] - ext[w]
    gi, gw = a[~is_cell], b[~is_cell]
    fr = front[src[gw] - n]
    gi, gw = gi[fr], gw[fr]
    vec = ext[gw] - centroids[gi]
    g = np.column_stack([np.bincount(gi, vec[:, 0], n), np.bincount(gi, vec[:, 1], n)])
    norm = np.hypot(g[:, 0], g[:, 1])
    g[norm > 0] /= norm[norm > 0, None]
    return Tessellation(areas, centroids, i, src[w], separation, g, far_point, far_distance)


def pair_force(r, a, U0, U1, r_a):
    repel = 2.0 * U0 * r / a**2 * np.exp(-((r / a) ** 2))
    stretch = r - a - r_a
    return repel - np.where(stretch > 0, 2.0 * U1 * stretch, 0.0)


def attraction_constant(q) -> float:
    """U₁ of the pair_potential parameters ``q``: as given, or, with ``A_eq`` > 0, the U₁ at
    which nearest neighbours of a hexagonal lattice of cells of area A_eq feel no force
    (spacing d = √(2A/√3), a = √(A/π))."""
    if getattr(q, "A_eq", 0.0) <= 0.0:
        return q.U1
    d = np.sqrt(2.0 * q.A_eq / np.sqrt(3.0))
    a = np.sqrt(q.A_eq / np.pi)
    return float(pair_force(d, a, q.U0, 0.0, q.r_a) / (2.0 * (d - a - q.r_a)))


class BaselineSim:
    """The reference model on plain arrays. ``params`` maps rule name -> its parameters (an
    attrs instance with the scene's values); a missing rule contributes nothing."""

    def __init__(self, x, v, m, eta, t_div, *, height, params, boundary, x_min=0.0, dt=0.01,
                 rng=None, step_index=0):
        self.x, self.v, self.m = (np.array(a, dtype=float) for a in (x, v, m))
        self.eta, self.t_div = np.array(eta, dtype=float), np.array(t_div, dtype=float)
        self.height, self.params, self.b = float(height), params, boundary
        self.x_min, self.dt = x_min, dt
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.step_index = step_index
        self._cached = None  # tessellation of the current state, when one was made

    @classmethod
    def from_simulation(cls, sim, rng=None):
        """The state, parameters and boundary of a cellsheet ``Simulation``."""
        t = sim.tissue
        params = {c.name: c.params for c in sim.scene.active_rules()}
        b = sim.scene.boundary
        boundary = dict(alpha=b.alpha_radius, r_offset=b.r_offset, spacing=b.ghost_spacing,
                        wall_zone=b.wall_zone)
        zeros = np.zeros(len(t))
        return cls(t.position, t.velocity, t.motility,
                   t["eta"] if "eta" in t.columns else np.zeros((len(t), 2)),
                   t["t_div"] if "t_div" in t.columns else zeros + np.inf,
                   height=sim.boundary.height, params=params, boundary=boundary,
                   x_min=sim.boundary.x_min, dt=sim.dt, rng=rng, step_index=sim.step_index)

    @property
    def margin(self) -> float:
        b = self.b
        return min(2 * b["alpha"] + b["r_offset"] + b["spacing"], self.height)

    def tessellation(self) -> Tessellation:
        if self._cached is None:
            b = self.b
            g, front = shapely_ghosts(self.x, self.height, b["alpha"], b["r_offset"],
                                      b["spacing"], self.x_min, b["wall_zone"])
            self._cached = tessellate(self.x, self.height, g, front, self.margin)
        return self._cached

    def drifts(self, tess: Tessellation):
        p, n = self.params, len(self.x)
        dv = np.zeros((n, 2))
        dm = np.zeros((n, 2))
        if "velocity_damping" in p:
            dv -= p["velocity_damping"].alpha1 * self.v
        if "propulsion" in p:
            dv += p["propulsion"].kappa * self.m
        if "pair_potential" in p:
            q = p["pair_potential"]
            r = np.hypot(*tess.separation.T)
            a = np.sqrt(np.maximum(tess.areas, 0.0) / np.pi)[tess.i]
            f = pair_force(r, a, q.U0, attraction_constant(q), q.r_a) / r
            dv += np.column_stack([np.bincount(tess.i, f * tess.separation[:, k], n)
                                   for k in (0, 1)])
        if "wall" in p:
            w = p["wall"]
            xw = self.x[:, 0] - self.x_min
            dv[:, 0] += np.where(xw <= w.x0, 2.0 * w.k * (w.x0 - xw), 0.0)
        if "motility_decay" in p:
            dm -= p["motility_decay"].alpha2 * self.m
        if "ou_noise" in p:
            q = p["ou_noise"]
            with np.errstate(divide="ignore"):
                sigma = q.sigma0 * np.maximum(2.0 - (1.0 / tess.areas) / q.rho0, 0.0)
            dm += sigma[:, None] * self.eta
        if "alignment" in p and p["alignment"].beta:
            diff = self.m[tess.j] - self.m[tess.i]
            dm += p["alignment"].beta * np.column_stack(
                [np.bincount(tess.i, diff[:, k], n) for k in (0, 1)])
        if "front_bias" in p:
            dm += p["front_bias"].D * tess.front
        return dv, dm

    def step(self) -> None:
        p, dt = self.params, self.dt
        dv, dm = self.drifts(self.tessellation())
        if "semi_implicit_euler" in p:  # velocity first, then position with the new one
            self.v += dv * dt
            self.x += self.v * dt
        else:  # euler_maruyama: position with the old velocity
            self.x += self.v * dt
            self.v += dv * dt
        self.m += dm * dt
        if "ou_noise" in p:
            tau = p["ou_noise"].tau
            xi = self.rng.standard_normal(self.eta.shape)
            self.eta += (-self.eta * dt + np.sqrt(dt) * xi) / tau
        if "wall" in p and p["wall"].damp_motility:
            xw = self.x[:, 0] - self.x_min
            near = xw <= p["wall"].x0
            self.m[near, 0] *= 1.0 - np.exp(-np.abs(xw[near]))
        self.x[:, 1] = np.mod(self.x[:, 1], self.height)
        self.x[self.x[:, 1] >= self.height, 1] = 0.0
        self._cached = None
        self.step_index += 1
        if "division" in p:
            self.divide()

    def divide(self) -> None:
        p, t = self.params, self.step_index * self.dt
        ok = np.ones(len(self.x), dtype=bool)
        if "division_timer" in p:
            ok &= self.t_div <= t + 1e-12
        if "velocity_gate" in p:
            ok &= np.hypot(*self.v.T) < p["velocity_gate"].v_max
        if not ok.any():
            return
        tess = self.tessellation()
        if "area_gate" in p:
            ok &= tess.areas > p["area_gate"].R_d ** 2
        if "shape_gate" in p:
            ok &= tess.far_distance > p["shape_gate"].R0
        mothers = np.flatnonzero(ok)
        if not len(mothers):
            return
        born = 0.5 * (self.x[mothers] + tess.far_point[mothers])
        born[:, 1] = np.mod(born[:, 1], self.height)
        n = len(self.x)
        daughters = np.arange(n, n + len(mothers))
        self.x = np.concatenate([self.x, born])
        self.v[mothers] *= 0.5
        self.v = np.concatenate([self.v, self.v[mothers]])
        self.m[mothers] = 0.0
        self.m = np.concatenate([self.m, np.zeros((len(mothers), 2))])
        self.eta = np.concatenate([self.eta, self.eta[mothers]])
        self.t_div = np.concatenate([self.t_div, self.t_div[mothers]])
        if "division_timer" in p:
            both = np.concatenate([mothers, daughters])
            self.t_div[both] = t + self.rng.exponential(p["division_timer"].mean_cycle,
                                                        len(both))
        self._cached = None

    def run(self, steps: int) -> "BaselineSim":
        for _ in range(steps):
            self.step()
        return self


def main() -> None:
    import cellsheet

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--columns", type=int, default=38)
    ap.add_argument("--rows", type=int, default=40)
    args = ap.parse_args()
    scene = cellsheet.load_scene(SCENE, [f"initial.columns={args.columns}",
                                         f"initial.rows={args.rows}", "output.path=''"])
    base = BaselineSim.from_simulation(cellsheet.Simulation(scene))
    base.step()  # warm-up
    t = time.perf_counter()
    base.run(args.steps)
    per = (time.perf_counter() - t) / args.steps
    n = len(base.x)
    print(f"baseline: {n} cells, {per:.4f} s per step, {per / n * 1e6:.1f} µs per cell per step")


if __name__ == "__main__":
    main()
