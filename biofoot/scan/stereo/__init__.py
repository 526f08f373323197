"""Multi-camera stereo on skin markers: detection, epipolar tracks, triangulation, filter."""

from biofoot.scan.stereo.markers import detect
from biofoot.scan.stereo.triangulate import Tracks, dlt, match, outlier_filter, refine

__all__ = ["Tracks", "detect", "dlt", "match", "outlier_filter", "refine"]
