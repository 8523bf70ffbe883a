"""The shape energy of the cells' Voronoi polygons, as in the self-propelled Voronoi model:

    E = Σ_c [K_A (A_c − A0)² + K_P (P_c − P0)²],   P0 = p0 √A0,

and its force −∂E/∂r_i on each particle, through the Voronoi vertices
(``shape_kernels.py`` has the derivation). It enters the velocity equation as a drift,
beside the pair potential or instead of it (a scene enables either or both).

Which cells count: a cell whose Delaunay neighbours are all cells (or their periodic images)
has a polygon made of cells alone, and its term is in E. A cell with a ghost among its
neighbours (the outermost row at the free front and along the wall in the strip) has a polygon
closed by the boundary construction, whose size is set by ``boundary.r_offset`` rather than by
the cells: its term is left out. Such a cell still feels the force of E, through the vertices
it shares with counted cells, so E is an exact function of the cells' positions (the ghosts
never enter it) and the force is its exact gradient. In the periodic box every cell counts.
"""

from __future__ import annotations

import attrs
import numpy as np

from cellsheet.hooks import Rule, hookimpl
from cellsheet.scene import param

from . import shape_kernels


class ShapeEnergy(Rule):
    """−∇E of E = Σ_c K_A (A_c − A0)² + K_P (P_c − P0)² over the cells whose polygon is made
    of cells alone (see the module docstring)."""

    name = "shape_energy"
    needs = frozenset({"tessellation", "areas", "perimeters"})
    reads = frozenset({"position"})

    @attrs.frozen
    class Params:
        KA: float = param(1.0, unit="1/(µm²·hr²)", min=0.0, doc="area stiffness K_A",
                          source="chosen: K_A A0 = K_P, the SPV model's usual r = 1 "
                                 "(see docs/shape_energy.md)")
        A0: float = param(7.1, unit="µm²", min=0.0, strict_min=True, doc="target area A0",
                          source="chosen: the initial mean area (see docs/shape_energy.md)")
        KP: float = param(7.1, unit="1/hr²", min=0.0, doc="perimeter stiffness K_P",
                          source="chosen: K_P = K_A A0 (see docs/shape_energy.md)")
        p0: float = param(3.8, min=0.0, doc="target shape index p0 = P0/√A0 (sets P0)",
                          source="chosen: near the rigidity transition p0* ≈ 3.81 (Bi et "
                                 "al. 2016)")

    @property
    def P0(self) -> float:
        """The target perimeter p0 √A0 (µm)."""
        return float(self.params.p0 * np.sqrt(self.params.A0))

    def counted(self, geometry) -> np.ndarray:
        """(N,) bool: the cells whose terms are in E."""
        t = geometry.tessellation
        return shape_kernels.counted_cells(t.owner, t.triangles, geometry.n)

    def energy(self, geometry) -> float:
        """E of the configuration ``geometry`` describes (µm²/hr²)."""
        p = self.params
        return float(shape_kernels.energy(geometry.areas, geometry.perimeters,
                                          self.counted(geometry), float(p.KA), float(p.A0),
                                          float(p.KP), self.P0))

    def force(self, geometry) -> np.ndarray:
        """(N, 2) −∂E/∂r_i (µm/hr²)."""
        p = self.params
        t = geometry.tessellation
        return shape_kernels.shape_force(t.points, t.owner, t.triangles, t.neighbours,
                                         t.circumcentres, geometry.areas, geometry.perimeters,
                                         self.counted(geometry), float(p.KA), float(p.A0),
                                         float(p.KP), self.P0, geometry.n)

    @hookimpl
    def cellsheet_velocity_drift(self, geometry):
        return self.force(geometry)
