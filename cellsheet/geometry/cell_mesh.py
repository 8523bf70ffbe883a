"""The cells' Delaunay mesh as the boundary and the tessellation read it (``CellMesh``).

It is made in two places, ``Boundary.cell_mesh`` (afresh from the positions) and
``MeshTracker.mesh`` (kept from step to step); both are read by ``Boundary.ghosts`` (the
alpha boundary) and ``Geometry`` (the ghosts are inserted into it). It lives here, below both,
so that neither imports the other.
"""

from __future__ import annotations

from functools import cached_property

import attrs
import numpy as np

from .triangulation import circumcentres


@attrs.frozen(eq=False, slots=False)
class CellMesh:
    """Delaunay triangulation of the cells, their periodic images, a ring of anchors and four
    far frame corners (``tracking.anchors_and_frame``).

    The frame encloses every ghost, so the ghosts can be inserted into this triangulation
    instead of triangulating everything again. It changes no triangle that matters: a
    triangle of circumradius <= alpha_radius has an empty circle with or without points that
    far away, and a cell enclosed by ghosts never reaches them (one that does is open)."""

    points: np.ndarray  # (K, 2): cells, their images, then anchors and frame
    source: np.ndarray  # (K,) cell of each point, -1 for anchors and frame
    triangles: np.ndarray  # (M, 3) counter-clockwise
    neighbours: np.ndarray  # (M, 3) triangle opposite each corner, -1 on the hull
    frame: tuple  # (first, end) rows of the anchors and frame corners

    @cached_property
    def circumcentres(self) -> tuple[np.ndarray, np.ndarray]:
        """(circumcentres (M, 2), circumradii (M,)) of the triangles; the alpha shape reads
        the radii, and the tessellation with the ghosts keeps the centres of every triangle
        the ghosts left alone."""
        return circumcentres(self.points, self.triangles)
