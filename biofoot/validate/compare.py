"""FE against scans: shape residual, loaded-scan distances, measured vs FE displacement.

All functions work on arrays (mm) and a :class:`~biofoot.validate.skin.Skin`; the file side
is :mod:`biofoot.validate.run`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.validate.register import Registration, Scan, Target, distances, register, target
from biofoot.validate.skin import ZONES, Skin

log = logging.getLogger(__name__)

#: A skin vertex counts as seen by a scan when a scan point lies this close (mm).
COVER_MM = 3.0


@dataclass(frozen=True)
class ScanComparison:
    """One scan against one skin state (undeformed or deformed).

    Attributes
    ----------
    registration : Registration
        The rigid transform used (fitted, or the unloaded scan's for a loaded scan).
    points : (n, 3) float
        Scan points in model mm.
    distance : (n,) float
        Signed distance of each point to the skin (mm, > 0 outside).
    zone : (n,) int
        Zone of each point (that of its nearest skin vertex).
    skin_map : (v,) float
        Per skin vertex the distance of its nearest scan point, NaN where none within
        :data:`COVER_MM`.
    """

    registration: Registration
    points: np.ndarray
    distance: np.ndarray
    zone: np.ndarray
    skin_map: np.ndarray

    @property
    def covered(self) -> np.ndarray:
        return np.isfinite(self.skin_map)


def zone_stats(values: np.ndarray, zone: np.ndarray) -> dict:
    """Per zone (and ``all``): count, mean, RMS, 95th percentile of |value| (mm)."""
    out = {}
    for k, name in [(-1, "all"), *enumerate(ZONES)]:
        v = values if k < 0 else values[zone == k]
        v = v[np.isfinite(v)]
        if len(v) == 0:
            continue
        out[name] = {
            "n": len(v),
            "mean_mm": round(float(v.mean()), 4),
            "rms_mm": round(float(np.sqrt(np.mean(v**2))), 4),
            "p95_abs_mm": round(float(np.percentile(np.abs(v), 95)), 4),
        }
    return out


def compare_scan(
    scan: Scan, vertices: np.ndarray, skin: Skin, reg: Registration | None, tgt: Target | None
) -> ScanComparison:
    """Register ``scan`` to the surface ``vertices`` (skin faces) unless ``reg`` is given,
    then signed distances, zones and the map on the skin."""
    from scipy.spatial import cKDTree

    tgt = tgt or target(vertices, skin.faces)
    if reg is None:
        reg = register(scan, tgt, vertices)
    pts = reg.apply(scan.points)
    d = distances(pts, tgt)
    tree = cKDTree(vertices)
    _, j = tree.query(pts)
    zone = skin.zone[j]
    dist_v, near = cKDTree(pts).query(vertices, distance_upper_bound=COVER_MM)
    skin_map = np.full(len(vertices), np.nan)
    ok = np.isfinite(dist_v)
    skin_map[ok] = d[near[ok]]
    return ScanComparison(reg, pts, d, zone, skin_map)


def scan_summary(c: ScanComparison) -> dict:
    """JSON-ready numbers of one comparison."""
    r = c.registration
    return {
        "points": len(c.points),
        "registration": {
            "rms_mm": round(r.rms, 4),
            "overlap": round(r.overlap, 4),
            "mirrored": r.mirrored,
            "iterations": r.iterations,
            "R": np.round(r.R, 6).tolist(),
            "t_mm": np.round(r.t, 4).tolist(),
        },
        "skin_covered": round(float(c.covered.mean()), 4),
        "distance": zone_stats(c.distance, c.zone),
    }


def displacement_comparison(skin: Skin, measured: np.ndarray, covered: np.ndarray) -> dict:
    """Measured (CPD) against FE displacement at the covered skin vertices, per zone.

    Parameters
    ----------
    measured : (v, 3) float
        Measured displacement at every skin vertex (mm; used where ``covered``).
    covered : (v,) bool
    """
    out = {}
    fe = skin.displacement
    for k, name in [(-1, "all"), *enumerate(ZONES)]:
        sel = covered if k < 0 else covered & (skin.zone == k)
        if sel.sum() < 3:
            continue
        a, b = measured[sel], fe[sel]
        diff = np.linalg.norm(a - b, axis=1)
        x, y = a.ravel(), b.ravel()
        corr = float(np.corrcoef(x, y)[0, 1]) if x.std() > 0 and y.std() > 0 else float("nan")
        out[name] = {
            "n": int(sel.sum()),
            "rms_difference_mm": round(float(np.sqrt(np.mean(diff**2))), 4),
            "max_difference_mm": round(float(diff.max()), 4),
            "rms_fe_mm": round(float(np.sqrt(np.mean((b**2).sum(1)))), 4),
            "rms_measured_mm": round(float(np.sqrt(np.mean((a**2).sum(1)))), 4),
            "correlation": round(corr, 4),
        }
    return out
