"""Cell division: a timer, three gates (area, velocity, shape), long-axis placement.

A cell is ready once t ≥ t_div (initial t_div uniform on [0, initial_max]); a ready cell
divides at the first step where every active gate lets it. The daughter is placed at the
midpoint between the particle and its furthest Voronoi vertex; both cells keep half the
mother's velocity (momentum is conserved), their motility is reset to zero, and each draws a
new t_div = t + Exp(mean_cycle).
"""

from __future__ import annotations

import attrs
import numpy as np

from cellsheet.hooks import Rule, hookimpl
from cellsheet.scene import param


class Division(Rule):
    """Placement on the long axis and what daughters inherit."""

    name = "division"
    needs = frozenset({"vertices"})
    reads = frozenset({"position"})  # it sets the daughters' velocity and motility, never reads motility

    @hookimpl
    def cellsheet_division_place(self, tissue, geometry, mothers):
        far = geometry.vertices.point[mothers]
        return 0.5 * (tissue.position[mothers] + far)

    @hookimpl
    def cellsheet_divided(self, tissue, mothers, daughters):
        v = tissue.velocity
        v[mothers] *= 0.5
        v[daughters] = v[mothers]
        tissue.motility[mothers] = 0.0
        tissue.motility[daughters] = 0.0


class DivisionTimer(Rule):
    """t ≥ t_div. Keeps the column ``t_div``."""

    name = "division_timer"
    reads = frozenset({"t_div"})
    columns = {"t_div": ((), np.float64, np.inf)}
    time_columns = ("t_div",)  # a time on the clock: shifted when a run starts from a frame

    @attrs.frozen
    class Params:
        initial_max: float = param(10.0, unit="hr", min=0.0,
                                   doc="initial t_div ~ Uniform(0, initial_max)",
                                   source="chosen (see docs/parameters.md)")
        mean_cycle: float = param(10.0, unit="hr", min=0.0, strict_min=True,
                                  doc="after a division t_div = t + Exp(mean_cycle)",
                                  source="chosen (see docs/parameters.md)")

    @hookimpl
    def cellsheet_setup(self, sim, tissue):
        tissue["t_div"] = sim.rng.uniform(0.0, self.params.initial_max, len(tissue))

    @hookimpl
    def cellsheet_division_gate(self, sim, tissue):
        return tissue["t_div"] <= sim.time + 1e-12

    @hookimpl
    def cellsheet_divided(self, sim, tissue, mothers, daughters):
        both = np.concatenate([mothers, daughters])
        tissue["t_div"][both] = sim.time + sim.rng.exponential(self.params.mean_cycle, len(both))


class AreaGate(Rule):
    """A_i > R_d²."""

    name = "area_gate"
    needs = frozenset({"areas"})
    reads = frozenset()

    @attrs.frozen
    class Params:
        R_d: float = param(5.2, unit="µm", min=0.0, doc="minimum division radius R_d "
                           "(A_div = R_d²)", source="paper: R_d = 5.2 µm, A_div = 27.04 µm²")

    @hookimpl
    def cellsheet_division_gate(self, geometry):
        return geometry.areas > self.params.R_d ** 2


class VelocityGate(Rule):
    """|v_i| < v_max."""

    name = "velocity_gate"
    reads = frozenset({"velocity"})

    @attrs.frozen
    class Params:
        v_max: float = param(2.0, unit="µm/hr", min=0.0, doc="division speed limit v_max",
                             source="paper: v_max = 2 µm/hr")

    @hookimpl
    def cellsheet_division_gate(self, tissue, candidates):
        v = tissue.velocity[candidates]
        out = np.zeros(len(tissue), dtype=bool)
        out[candidates] = np.hypot(v[:, 0], v[:, 1]) < self.params.v_max
        return out


class ShapeGate(Rule):
    """max |r_vertex - r_i| > R₀ (furthest Voronoi vertex from the particle)."""

    name = "shape_gate"
    needs = frozenset({"vertices"})
    reads = frozenset()

    @attrs.frozen
    class Params:
        R0: float = param(2.0, unit="µm", min=0.0, doc="shape constraint R₀",
                          source="paper: R₀ = 2 µm")

    @hookimpl
    def cellsheet_division_gate(self, geometry):
        return geometry.vertices.distance > self.params.R0
