"""Numbers a biomechanist reads off a solved foot: pressure per anatomical zone, centre of
pressure, von Mises stress per bone, and the strain distribution per region with a warning
where the linear (small-strain) model leaves its range.

Zones (on the footprint, in the foot frame): ``heel`` (the rearmost 30 % of the footprint
length), ``midfoot`` (30-55 %), ``mth1`` .. ``mth5`` (the facets nearest each metatarsal head,
within ``MTH_RADIUS_MM`` of the head's plantar point) and ``hallux`` (ahead of the first
metatarsal head, medial to the second metatarsal). Published standing values for comparison
are in docs/foot_model.md.
"""

from __future__ import annotations

import logging

import numpy as np

from biofoot.anatomy import METATARSALS
from biofoot.fem.post import von_mises

log = logging.getLogger(__name__)

#: equivalent strain above which a linear, small-strain model is out of its range (10 %: the
#: usual limit of the infinitesimal-strain approximation; Bonet & Wood, Nonlinear Continuum
#: Mechanics for FEA, 2008, ch. 1)
SMALL_STRAIN_LIMIT = 0.10
#: radius (mm) around a metatarsal head's plantar point assigned to its zone
MTH_RADIUS_MM = 12.0
#: midfoot zone, fractions of the footprint length from the heel
MIDFOOT_ZONE = (0.30, 0.55)
HEEL_END = 0.30


def equivalent_strain(eps: np.ndarray) -> np.ndarray:
    """Von Mises equivalent strain (...,) of Voigt strains (..., 6) with engineering shear."""
    xx, yy, zz, yz, xz, xy = np.moveaxis(eps, -1, 0)
    dev = 0.5 * ((xx - yy) ** 2 + (yy - zz) ** 2 + (zz - xx) ** 2) + 0.75 * (yz**2 + xz**2 + xy**2)
    return np.sqrt(np.maximum(dev, 0.0)) * 2.0 / 3.0


def strain_report(result, limit: float = SMALL_STRAIN_LIMIT) -> dict:
    """Per region: percentiles of the element equivalent strain and the share above ``limit``.

    A region whose 99th percentile exceeds ``limit`` is logged as a warning and listed under
    ``"warnings"``: there the linear model is outside its range.
    """
    mesh = result.model.mesh
    e = equivalent_strain(result.element_strain)
    out, warn = {}, []
    for name, rid in sorted(mesh.region_names.items()):
        v = e[mesh.region == rid]
        if v.size == 0:
            continue
        p50, p95, p99 = np.percentile(v, [50, 95, 99])
        out[name] = {
            "p50": float(p50),
            "p95": float(p95),
            "p99": float(p99),
            "max": float(v.max()),
            "above_limit_fraction": float(np.mean(v > limit)),
        }
        if p99 > limit:
            warn.append(
                f"{name}: 99th-percentile equivalent strain {p99:.2f} > {limit:.2f} "
                "(linear small-strain model out of range)"
            )
    for w in warn:
        log.warning("%s", w)
    return {"limit": limit, "regions": out, "warnings": warn}


def bone_stress(result, bones) -> dict:
    """Von Mises stress per bone (MPa): max, 99th percentile and mean over its elements."""
    mesh = result.model.mesh
    vm = von_mises(result.element_stress)
    out = {}
    for name in bones:
        if name not in mesh.region_names:
            continue
        v = vm[mesh.region == mesh.region_names[name]]
        out[name] = {
            "max_MPa": float(v.max()),
            "p99_MPa": float(np.percentile(v, 99)),
            "mean_MPa": float(v.mean()),
        }
    return out


def pressure_zones(pp, mesh, frame, sensor_kPa: np.ndarray | None = None) -> dict:
    """Peak and mean pressure (kPa), area (mm^2) and force (N) per zone of the footprint.

    ``sensor_kPa`` (f,): each facet's pressure-plate cell value
    (:func:`biofoot.post.pressure.sensor_grid`); then each zone also gets ``sensor_peak_kPa``,
    the largest cell pressure over the zone's facets.
    """
    s = (pp.centroids - frame.origin) @ frame.forward
    loaded = pp.pressure > 0
    if not loaded.any():
        return {}
    s0, s1 = s[loaded].min(), s[loaded].max()
    t = (s - s0) / max(s1 - s0, 1e-9)
    zones = {"heel": t <= HEEL_END, "midfoot": (t > MIDFOOT_ZONE[0]) & (t <= MIDFOOT_ZONE[1])}
    heads = {}
    for k, mt in enumerate(METATARSALS, start=1):
        if mt not in mesh.region_names:
            continue
        nodes = np.unique(mesh.elements[mesh.region == mesh.region_names[mt]][:, :4])
        x = mesh.nodes[nodes]
        fwd = (x - frame.origin) @ frame.forward
        head = x[fwd >= fwd.max() - 10.0]
        heads[k] = head[np.argmin(frame.height(head))]
    taken = np.zeros(len(s), bool)
    if heads:
        pts = np.stack(list(heads.values()))
        ground = pp.centroids - np.outer(frame.height(pp.centroids), frame.up)
        gp = pts - np.outer(frame.height(pts), frame.up)
        d = np.linalg.norm(ground[:, None, :] - gp[None, :, :], axis=-1)
        near = np.argmin(d, axis=1)
        for j, k in enumerate(heads):
            z = (near == j) & (d[:, j] <= MTH_RADIUS_MM)
            zones[f"mth{k}"] = z
            taken |= z
        if 1 in heads:
            ahead = (pp.centroids - heads[1]) @ frame.forward > 0
            med = frame.medial
            if 2 in heads:
                medial = (pp.centroids - 0.5 * (heads[1] + heads[2])) @ med > 0
            else:
                medial = np.ones(len(s), bool)
            zones["hallux"] = ahead & medial & ~taken
    out = {}
    for name, m in zones.items():
        m = m & loaded
        a = float(pp.area[m].sum())
        f = float((pp.pressure[m] * pp.area[m]).sum())
        out[name] = {
            "peak_kPa": round(float(pp.pressure[m].max()) * 1e3, 2) if m.any() else 0.0,
            "mean_kPa": round(f / a * 1e3, 2) if a > 0 else 0.0,
            "area_mm2": round(a, 1),
            "force_N": round(f, 3),
        }
        if sensor_kPa is not None:
            sp_ = np.asarray(sensor_kPa, float)[m]
            out[name]["sensor_peak_kPa"] = round(float(sp_.max()), 2) if sp_.size else 0.0
    return out


def centre_of_pressure(pp, frame) -> dict:
    """Centre of pressure (mm): patient coordinates and (forward, medial) in the foot frame."""
    w = pp.pressure * pp.area
    if w.sum() <= 0:
        return {}
    c = w @ pp.centroids / w.sum()
    loc = frame.to_local(c[None, :])[0]
    return {"xyz_mm": c.tolist(), "forward_mm": float(loc[0]), "medial_mm": float(loc[1])}
