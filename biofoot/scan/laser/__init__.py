"""Laser-stripe triangulation: stripe centres, light-plane calibration, sweep."""

from biofoot.scan.laser.geometry import calibrate_plane, fit_plane, ray_plane
from biofoot.scan.laser.stripe import centres

__all__ = ["calibrate_plane", "centres", "fit_plane", "ray_plane"]
