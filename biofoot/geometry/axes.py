"""A bone's long axis and a right-handed frame around it.

The long axis is the principal axis of the smallest moment of inertia of the closed surface
(solid, uniform density), or a user-given direction. The frame ``(e1, e2, axis)`` is used by the
sectioning (plane coordinates) and by the curve fits (start-point direction ``e1``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BoneAxis:
    """The long axis of a bone and its frame.

    Attributes
    ----------
    origin : (3,) float
        Centre of mass (mm).
    axis : (3,) float
        Unit long-axis direction.
    e1, e2 : (3,) float
        Unit vectors completing the right-handed frame ``e1 x e2 = axis``.
    t_min, t_max : float
        Extent of the surface along the axis, measured from ``origin`` (mm).
    moments : (3,) float
        Principal moments of inertia ``(axis, e1, e2)`` (mm^5, unit density); zeros for a
        user axis.
    """

    origin: np.ndarray
    axis: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    t_min: float
    t_max: float
    moments: np.ndarray

    @property
    def length(self) -> float:
        """Extent of the surface along the axis (mm)."""
        return self.t_max - self.t_min

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """Points (n, 3) mm -> frame coordinates (n, 3) ``(along e1, along e2, along axis)``."""
        q = np.asarray(points, float) - self.origin
        return np.stack([q @ self.e1, q @ self.e2, q @ self.axis], axis=-1)


def _sign_fixed(v: np.ndarray) -> np.ndarray:
    """``v`` with the sign that makes its largest-magnitude component positive."""
    return v if v[np.argmax(np.abs(v))] >= 0 else -v


def perpendicular_frame(axis: np.ndarray, hint: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Unit ``e1, e2`` perpendicular to ``axis``; ``e1`` follows ``hint`` when given."""
    if hint is None or np.linalg.norm(np.cross(hint, axis)) < 1e-6:
        hint = np.eye(3)[np.argmin(np.abs(axis))]
    e1 = hint - (hint @ axis) * axis
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    return e1, e2


def long_axis(vertices: np.ndarray, faces: np.ndarray, direction=None) -> BoneAxis:
    """The long axis of a closed, outward-oriented surface.

    Parameters
    ----------
    vertices : (n, 3) float
        Surface vertices (mm).
    faces : (m, 3) int
        Triangles, outward winding.
    direction : (3,) float, optional
        A user-given axis direction; by default the smallest-moment principal axis.

    Returns
    -------
    BoneAxis
    """
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False)
    origin = np.asarray(mesh.center_mass, float)
    inertia = np.asarray(mesh.moment_inertia, float)
    w, vec = np.linalg.eigh(inertia)
    if direction is None:
        axis = _sign_fixed(vec[:, 0])
        e1, _ = perpendicular_frame(axis, _sign_fixed(vec[:, 1]))
        moments = w
    else:
        axis = np.asarray(direction, float).reshape(-1)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) == 0:
            raise InputError(f"axis direction must be a non-zero 3-vector, got {direction!r}")
        axis = axis / np.linalg.norm(axis)
        e1, _ = perpendicular_frame(axis, _sign_fixed(vec[:, 1]))
        moments = np.zeros(3)
    e2 = np.cross(axis, e1)
    t = (mesh.vertices - origin) @ axis
    return BoneAxis(origin, axis, e1, e2, float(t.min()), float(t.max()), moments)


def plane_heights(axis: BoneAxis, spacing: float) -> np.ndarray:
    """Plane heights (k,) along the axis: ``spacing`` apart, centred on the bone's extent."""
    n = max(1, int(np.ceil(axis.length / spacing - 1.0)))
    offset = 0.5 * (axis.length - (n - 1) * spacing)
    return axis.t_min + offset + spacing * np.arange(n)
