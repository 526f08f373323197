"""Shape from silhouette: silhouettes and the octree visual hull."""

from biofoot.scan.silhouette.hull import Hull, carve, field_at, signed_distance_px
from biofoot.scan.silhouette.masks import silhouette

__all__ = ["Hull", "carve", "field_at", "signed_distance_px", "silhouette"]
