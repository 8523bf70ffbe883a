"""Triangulation and Voronoi products, computed on demand and cached for one configuration."""

from .geometry import PRODUCTS, Geometry
from .triangulation import circumcenters, delaunay

__all__ = ["Geometry", "PRODUCTS", "delaunay", "circumcenters"]
