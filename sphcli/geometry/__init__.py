"""Fluid regions of any shape (`[[blocks]] shape`): the shape registry (shapes.py), the
polygon and mesh inside tests (polygon.py, mesh.py) and the filling on the dx lattice
(fill.py). The convex bodies' polytopes are sphcli.bodies.geometry's."""
from .fill import (
                   GEOMETRY_DIR,
                   block_contains,
                   block_sites,
                   block_volume,
                   fill_box,
                   format_region_volume,
                   is_plain_box,
                   region_box,
                   region_volumes,
                   site_count,
                   solid_of,
                   write_block_surfaces,
)
from .shapes import REGION_SHAPES, SHAPE_KEYS, RegionError, build_solid

__all__ = ["GEOMETRY_DIR", "REGION_SHAPES", "SHAPE_KEYS", "RegionError", "block_contains",
           "block_sites", "block_volume", "build_solid", "fill_box", "format_region_volume",
           "is_plain_box", "region_box", "region_volumes", "site_count", "solid_of",
           "write_block_surfaces"]
