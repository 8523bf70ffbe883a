"""Boundaries without a wall: the island (a colony with a free boundary all around, no
periodicity) and the wound (a sheet periodic in x and y with a gap inside).

Both build the free boundary as the strip does (``boundary.Boundary``): the alpha shape of the
cells (for the wound, of the cells and their periodic images), offset outward by ``r_offset``,
ghosts every ``ghost_spacing`` or closer, by the same compiled loops. The alpha shape may have
any number of boundary loops (the island's rim, a hole in it, the two fronts of a stripe wound,
the rim of a disc wound): every loop carries ghosts by the same rules, and a loop that closes
(a hole whose last triangle becomes an alpha triangle) simply has no edges and no ghosts any
more. There is no wall: every ghost faces free space and is a front ghost (the g_i of
``front_bias``), and ``free_edges`` is the whole alpha boundary.
"""

from __future__ import annotations

import types

import attrs
import numpy as np

from .boundary import (CLEAR_ROUNDS, AlphaShape, Boundary, Ghosts, PeriodicBox,
                       boundary_candidates, mesh_with_frame)
from .geometry.cell_mesh import CellMesh
from .geometry.colony_kernels import curve_keys, keep_ghosts_in_box


def place_ghosts(mesh: CellMesh, bnd: np.ndarray, covered: np.ndarray, r: float, h: float,
                 box=(-np.inf, np.inf, -np.inf, np.inf)) -> np.ndarray:
    """Ghosts along the alpha boundary ``bnd`` of ``mesh`` (the rules of ``Boundary.ghosts``:
    edge ghosts, corner arcs on a fixed angular grid, rings round lone points, less those too
    near the boundary or inside an edge's diametral circle), kept inside ``box`` (x_lo, x_hi,
    y_lo, y_hi), in an order set by their coordinates alone (``curve_order``)."""
    segments, lonely, edge, centre, cos, sin, ring = boundary_candidates(mesh, bnd, covered,
                                                                         r, h)
    g = keep_ghosts_in_box(edge, centre, cos, sin, np.ascontiguousarray(lonely), ring, r,
                           *map(float, box), segments, r * (1.0 - 1e-9), CLEAR_ROUNDS)
    return curve_order(g)


def curve_order(g: np.ndarray) -> np.ndarray:
    """``g`` in an order set by the coordinates alone, as ``coordinate_order`` (so a kept mesh
    and a fresh one resolve cocircular ties alike), but along a Hilbert curve
    (``colony_kernels.curve_keys``), then by y and x within a square: the ghosts of a colony
    lie round a disc or along both sides of a gap, where the strip's bands of x would
    alternate between opposite sides and make every insertion's walk cross the sheet (a
    4·10⁵-cell island: 8.7 ms of insertion a step against 2.2 ms along the curve)."""
    return g[np.lexsort((g[:, 0], g[:, 1], curve_keys(g)))]


# -- the island ---------------------------------------------------------------------------------
@attrs.define
class Island(AlphaShape):
    """A colony in the open plane: no wall, no periodicity, a free boundary all around.

    ``wrap`` does nothing, there are no images, ``minimum_image`` is the identity; ``height``
    is infinite (nothing is periodic; the guard's seam test never fires). Every ghost is a
    front ghost. ``tessellation``: "track" keeps the cells' mesh between steps
    (``MeshTracker``, with no seam), "insert" and "rebuild" as for the strip."""

    alpha_radius: float = 12.0
    r_offset: float = 4.0
    ghost_spacing: float = 2.0
    backend: str = "auto"
    tessellation: str = "track"
    x_min: float = 0.0  # unused (no wall); stored in output files like the strip's
    kind = "island"
    height = float("inf")

    @property
    def margin(self) -> float:
        """No image band (-inf: ``seam_kernels.seam_copies`` makes no copy)."""
        return -np.inf

    @property
    def tracked_as(self):
        """What the kept mesh (``MeshTracker``) sees: a strip with a seam no cell reaches
        (a finite height, so a copy's y + 0 · height stays y) and no image band."""
        return types.SimpleNamespace(height=1e300, margin=-np.inf,
                                     alpha_radius=self.alpha_radius, r_offset=self.r_offset,
                                     ghost_spacing=self.ghost_spacing, backend=self.backend)

    def wrap(self, positions: np.ndarray) -> None:
        """Nothing to wrap."""

    def minimum_image(self, d: np.ndarray) -> np.ndarray:
        """Separations unchanged."""
        return d

    def periodic_images(self, points: np.ndarray, margin: float | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
        """No images: the points and their rows."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        return pts, np.arange(len(pts))

    def cell_mesh(self, points: np.ndarray) -> CellMesh:
        """Delaunay triangulation of the cells, the anchors and the far frame (as the kept
        mesh builds it)."""
        ext, src = self.periodic_images(points)
        return mesh_with_frame(ext, src, self)

    def free_edges(self, points: np.ndarray) -> np.ndarray:
        """The oriented alpha-shape boundary segments (E, 2, 2) facing free space: all of
        them (every loop: the rim and any hole)."""
        return self.alpha_edges(points)[0]

    def ghost_images(self, ghosts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ghosts as inserted into the tessellation (no images) and their rows."""
        return self.periodic_images(ghosts)

    def ghosts(self, points: np.ndarray, mesh: CellMesh | None = None) -> Ghosts:
        """Ghosts along every loop of the alpha boundary, all of them front ghosts."""
        mesh, bnd, covered = self._alpha_complex(points, mesh)
        g = place_ghosts(mesh, bnd, covered, self.r_offset, self.ghost_spacing)
        return Ghosts(g, np.ones(len(g), dtype=bool), mesh.points[bnd], mesh)


# -- the wound ----------------------------------------------------------------------------------
@attrs.define
class Wound(PeriodicBox, AlphaShape):
    """A box [x_min, x_min + width) x [0, height), periodic in x and in y, with a free
    boundary inside it (the rims of a gap the cells close from all sides).

    The alpha shape and the ghost candidates are taken on the periodic extension (the cells
    and their images within ``margin`` of the box); the ghosts kept are those inside the box,
    and their images within ``margin`` go into the tessellation too. Every ghost is a front
    ghost. ``tessellation``: "insert" (the cells triangulated every step, the ghosts inserted;
    a scene's "track" means this too: the kept mesh has no images in x) or "rebuild"."""

    alpha_radius: float = 12.0
    r_offset: float = 4.0
    ghost_spacing: float = 2.0
    tessellation: str = "insert"
    kind = "wound"

    def __attrs_post_init__(self):
        if self.tessellation == "track":
            self.tessellation = "insert"

    @property
    def margin(self) -> float:
        """The image band: alpha triangles touching the box have circumcircles within
        2 alpha_radius of it, and ghosts in it depend on the boundary within r_offset."""
        return min(2.0 * self.alpha_radius + self.r_offset + self.ghost_spacing, self.width,
                   self.height)

    def _box(self):
        return (self.x_min, self.x_min + self.width, 0.0, self.height)

    def cell_mesh(self, points: np.ndarray, margin: float | None = None) -> CellMesh:
        """Delaunay triangulation of the cells, their images within ``margin`` of the box,
        the anchors and the far frame."""
        ext, src = self.periodic_images(points, margin)
        return mesh_with_frame(ext, src, self)

    def free_edges(self, points: np.ndarray) -> np.ndarray:
        """The oriented alpha-shape boundary segments (E, 2, 2) facing free space: every edge
        of the gap's rims whose midpoint lies within ``margin`` of the box (the edges in the
        box and their periodic images near it), not the rim of the extension itself (it is
        built on a band twice as wide, so that rim lies beyond)."""
        m = self.margin
        mesh, bnd, _ = self._alpha_complex(points, self.cell_mesh(points, min(
            2.0 * m, self.width, self.height)))
        seg = mesh.points[bnd]
        mid = 0.5 * (seg[:, 0] + seg[:, 1])
        x_lo, x_hi, y_lo, y_hi = self._box()
        keep = ((mid[:, 0] >= x_lo - m) & (mid[:, 0] < x_hi + m) & (mid[:, 1] >= y_lo - m)
                & (mid[:, 1] < y_hi + m))
        return seg[keep]

    def ghost_images(self, ghosts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ghosts and their images within ``margin`` of the box, and the ghost each
        row copies."""
        return self.periodic_images(ghosts, self.margin)

    def ghosts(self, points: np.ndarray, mesh: CellMesh | None = None) -> Ghosts:
        """Ghosts along every rim inside the gap, kept inside the box, all front ghosts."""
        mesh, bnd, covered = self._alpha_complex(points, mesh)
        g = place_ghosts(mesh, bnd, covered, self.r_offset, self.ghost_spacing, self._box())
        return Ghosts(g, np.ones(len(g), dtype=bool), mesh.points[bnd], mesh)


def colony_from_scene(scene, height: float) -> "Island | Wound":
    """The island or wound a scene describes (``boundary.kind``); ``height`` is the box's
    (the wound) or infinite (the island). There is no wall: a scene that enables
    ``rules.wall`` with either is an error, not a wall that silently pushes cells."""
    from .errors import SceneError
    from .initial import box_width

    b = scene.boundary
    wall = scene.rules.get("wall")
    if wall is not None and wall.enabled:
        raise SceneError(f"boundary.kind = '{b.kind}' has no wall; remove [rules.wall] or "
                         "set rules.wall.enabled = false", key="rules.wall",
                         source=scene.source or None)
    common = dict(alpha_radius=b.alpha_radius, r_offset=b.r_offset,
                  ghost_spacing=b.ghost_spacing, backend=b.triangulator,
                  tessellation=b.tessellation)
    if b.kind == "island":
        return Island(x_min=scene.domain.x_min, **common)
    return Wound(height=height, width=box_width(scene), x_min=scene.domain.x_min, **common)


def boundary_from_scene(scene, height: float):
    """The boundary of any ``boundary.kind``: the island or the wound from
    ``colony_from_scene``, the strip or the periodic box from ``Boundary.from_scene``."""
    if scene.boundary.kind in ("island", "wound"):
        return colony_from_scene(scene, height)
    return Boundary.from_scene(scene, height)
