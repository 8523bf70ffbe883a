"""Triangulation and Voronoi products, computed on demand and cached for one configuration."""

from .geometry import PRODUCTS, Geometry, sum_differences, sum_per_cell
from .triangulation import circumcentres

__all__ = ["Geometry", "PRODUCTS", "sum_per_cell", "sum_differences", "circumcentres"]
