"""Laser-plane geometry: light-plane calibration from a plane target at known poses,
triangulation of stripe pixels, and the sweep (linear stage or turntable) into one cloud.

A plane is ``(n, d)`` with unit normal ``n`` and ``n . X = d`` (world mm).
"""

from __future__ import annotations

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.camera import Camera


def ray_plane(cam: Camera, uv: np.ndarray, plane) -> np.ndarray:
    """World points ``(n, 3)`` where the pixel rays ``uv (n, 2)`` meet ``plane``."""
    n, d = np.asarray(plane[0], float), float(plane[1])
    c, rays = cam.rays(np.asarray(uv, float).reshape(-1, 2))
    den = rays @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (d - n @ c) / den
    s = np.where(np.abs(den) > 1e-9, s, np.nan)
    return c + s[:, None] * rays


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares plane through ``points (n, 3)``: ``(n, d, rms mm)``."""
    p = np.asarray(points, float)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 3:
        raise InputError(f"fit_plane: need >= 3 points, got {len(p)}")
    c = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2]
    return n, float(n @ c), float(s[2] / np.sqrt(len(p)))


def calibrate_plane(cam: Camera, stripes: list[np.ndarray], targets: list, where: list[str]):
    """Light plane from stripe centres on a flat target at known poses.

    Parameters
    ----------
    stripes : per pose, ``(cols,)`` stripe rows (NaN where none)
    targets : per pose, the target plane ``(n, d)`` in world mm
    where : per pose, the image file (for errors)

    Returns
    -------
    (n, d, rms_mm, points (m, 3))
    """
    if len(stripes) < 2:
        raise InputError(f"laser calibration needs >= 2 target poses, got {len(stripes)}")
    pts = []
    for v, tgt, w in zip(stripes, targets, where, strict=True):
        ok = np.isfinite(v)
        if ok.sum() < 10:
            raise InputError(f"{w}: no laser stripe found on the calibration target")
        uv = np.column_stack([np.nonzero(ok)[0], v[ok]])
        pts.append(ray_plane(cam, uv, tgt))
    P = np.vstack(pts)
    n, d, rms = fit_plane(P)
    normals = np.array([np.asarray(t[0], float) / np.linalg.norm(t[0]) for t in targets])
    offsets = np.array([float(t[1]) / np.linalg.norm(t[0]) for t in targets])
    if np.ptp(offsets) < 1e-6 and np.allclose(normals, normals[0]):
        raise InputError("laser calibration: all target poses are the same plane")
    return n, d, rms, P


def linear_sweep(points: np.ndarray, k: int, step: float, direction, start: float = 0.0):
    """Frame ``k`` of a linear stage: the object moved ``start + k * step`` mm along
    ``direction``; points back in the object frame."""
    u = np.asarray(direction, float)
    return points - (start + k * step) * u / np.linalg.norm(u)


def turntable_sweep(points: np.ndarray, k: int, step_deg: float, axis_point, axis_dir):
    """Frame ``k`` of a turntable turned ``k * step_deg`` about the axis; object frame."""
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis_dir, float)
    rot = Rotation.from_rotvec(-np.radians(k * step_deg) * a / np.linalg.norm(a))
    p0 = np.asarray(axis_point, float)
    return rot.apply(points - p0) + p0
