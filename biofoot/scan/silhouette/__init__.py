"""Shape from silhouette: silhouettes, the octree visual hull, the two-mirror rig."""

from biofoot.scan.silhouette.hull import Hull, carve, field_at, signed_distance_px
from biofoot.scan.silhouette.masks import silhouette

__all__ = ["Hull", "carve", "field_at", "signed_distance_px", "silhouette"]
