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
    """Measured (non-rigid registration) against FE displacement at the covered skin
    vertices, per zone.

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


#: Search along the skin normal for the loaded scan: +- this far (mm), in steps of NORMAL_STEP.
NORMAL_REACH_MM, NORMAL_STEP_MM = 25.0, 0.25
#: The loaded scan must come this close (mm) to the normal line to count as crossing it.
NORMAL_HIT_MM = 1.0
#: Skin facing down more than this (normal . up below -cos) is the sole: hidden under load.
SOLE_COS = 0.5


def normal_displacement(
    vertices: np.ndarray,
    normals: np.ndarray,
    unloaded_map: np.ndarray,
    loaded_points: np.ndarray,
    up: np.ndarray,
) -> np.ndarray:
    """Measured displacement along the skin normal (v,) mm; NaN where not measurable.

    Along the outward normal line ``x + s n`` of each skin vertex the loaded scan is searched
    (the nearest point to the line within :data:`NORMAL_HIT_MM`, closest to the vertex); the
    unloaded scan's own offset at the vertex (``unloaded_map``, its shape residual) is
    subtracted. The sole (normal below ``-SOLE_COS`` along ``up``) stands on the insole and
    is not measured: the loaded scan cannot see it, and the line would find the dorsum of a
    thin forefoot instead. Without surface texture only this normal part of the motion is observable
    locally: a surface sliding along itself (the leg column moving down) looks unchanged.
    """
    from scipy.spatial import cKDTree

    s = np.arange(-NORMAL_REACH_MM, NORMAL_REACH_MM + 1e-9, NORMAL_STEP_MM)
    ok = np.isfinite(unloaded_map) & (normals @ np.asarray(up, float) > -SOLE_COS)
    out = np.full(len(vertices), np.nan)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return out
    line = vertices[idx, None, :] + s[None, :, None] * normals[idx, None, :]  # (k, S, 3)
    d, _ = cKDTree(loaded_points).query(line.reshape(-1, 3), distance_upper_bound=NORMAL_HIT_MM)
    d = d.reshape(len(idx), len(s))
    # of the crossings (local minima of the distance under the hit limit), the closest to s=0
    hit = np.isfinite(d)
    score = np.where(hit, np.abs(s)[None, :] + 10.0 * d, np.inf)
    j = np.argmin(score, axis=1)
    found = np.isfinite(score[np.arange(len(idx)), j])
    out[idx[found]] = s[j[found]] - unloaded_map[idx[found]]
    return out


def normal_comparison(skin: Skin, measured_n: np.ndarray, normals: np.ndarray) -> dict:
    """Measured normal displacement against the FE one (u . n) per zone: RMS difference,
    correlation, RMS of each."""
    fe_n = np.einsum("ij,ij->i", skin.displacement, normals)
    out = {}
    for k, name in [(-1, "all"), *enumerate(ZONES)]:
        sel = np.isfinite(measured_n) & ((skin.zone == k) if k >= 0 else True)
        if sel.sum() < 3:
            continue
        a, b = measured_n[sel], fe_n[sel]
        corr = float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else float("nan")
        out[name] = {
            "n": int(sel.sum()),
            "rms_difference_mm": round(float(np.sqrt(np.mean((a - b) ** 2))), 4),
            "rms_fe_mm": round(float(np.sqrt(np.mean(b**2))), 4),
            "rms_measured_mm": round(float(np.sqrt(np.mean(a**2))), 4),
            "correlation": round(corr, 4),
        }
    return out


def _foot_measures(v: np.ndarray, skin: Skin, ground_h: float, ref: np.ndarray) -> dict:
    """Foot length, forefoot width, midfoot dorsum height (mm) of skin positions ``v``."""
    s, h, w = v @ skin.forward, v @ skin.up - ground_h, v @ skin.medial
    foot = h < float(np.percentile(ref @ skin.up - ground_h, 60))  # below the leg
    s0, s1 = float(s[foot].min()), float(s[foot].max())
    frac = (ref @ skin.forward - float((ref @ skin.forward)[foot].min())) / (s1 - s0)
    fore = foot & (frac > 0.6) & (frac < 0.8)  # the metatarsal heads' band
    mid = (skin.zone == ZONES.index("dorsum")) & (frac > 0.35) & (frac < 0.5)
    return {
        "foot_length_mm": s1 - s0,
        "forefoot_width_mm": float(np.ptp(w[fore])) if fore.any() else float("nan"),
        "midfoot_height_mm": float(h[mid].max()) if mid.any() else float("nan"),
    }


def loaded_shape_change(skin: Skin) -> dict:
    """The model's loaded-vs-unloaded foot shape: length, forefoot width (60-80 % of the
    length) and midfoot dorsum height (35-50 %, above the lowest skin point), mm and %.

    Published anchors (docs/validate.md): foot length +1.3 to +1.4 % sitting to standing
    (Xiong et al.); forefoot width about +10 % and midfoot height -15 to -18 % at 80 % body
    weight (Zhang 2022).
    """
    g = float((skin.vertices @ skin.up).min())
    a = _foot_measures(skin.vertices, skin, g, skin.vertices)
    b = _foot_measures(skin.deformed, skin, g, skin.vertices)
    return {
        k: {
            "unloaded_mm": round(a[k], 3),
            "loaded_mm": round(b[k], 3),
            "change_percent": round(100.0 * (b[k] - a[k]) / a[k], 3),
        }
        for k in a
    }
