"""Smooth analytic solids with exact volumes, used to build the foot phantom.

All lengths are in mm. Points are ``(n, 3) float`` in whatever frame the solid was defined in.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


def rotation(pitch_deg: float = 0.0, yaw_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """Rotation matrix (3, 3): roll about axis 0, then pitch about axis 1, then yaw about axis 2.

    In the foot frame (0 forward, 1 medial, 2 up) a positive pitch lifts the front (+axis 0) end.
    """
    r, p, y = np.radians([roll_deg, -pitch_deg, yaw_deg])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class Ellipsoid:
    """Solid ellipsoid ``|R^T (p - c) / r| <= 1``.

    Attributes
    ----------
    center : (3,) float, mm
    radii : (3,) float, mm (semi-axes along the rotated local axes)
    rot : (3, 3) float, columns are the local axes in the parent frame
    """

    center: tuple[float, float, float]
    radii: tuple[float, float, float]
    rot: np.ndarray

    @property
    def volume(self) -> float:
        """Exact volume (mm^3): 4/3 pi a b c."""
        a, b, c = self.radii
        return 4.0 / 3.0 * np.pi * a * b * c

    def local(self, p: np.ndarray) -> np.ndarray:
        return (np.asarray(p, float) - np.asarray(self.center)) @ self.rot

    def inside(self, p: np.ndarray) -> np.ndarray:
        """Boolean (n,) exact inside test."""
        q = self.local(p) / np.asarray(self.radii)
        return np.einsum("ij,ij->i", q, q) <= 1.0

    def sdf(self, p: np.ndarray) -> np.ndarray:
        """Approximate signed distance (n,) mm, exact on the surface and first-order near it."""
        q = self.local(p)
        r = np.asarray(self.radii)
        k0 = np.linalg.norm(q / r, axis=1)
        k1 = np.linalg.norm(q / r**2, axis=1)
        return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)

    def surface_points(self, n: int = 20000) -> np.ndarray:
        """Quasi-uniform points (≈n, 3) on the surface (Fibonacci sphere mapped)."""
        i = np.arange(n) + 0.5
        phi = np.arccos(1 - 2 * i / n)
        th = np.pi * (1 + 5**0.5) * i
        s = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], axis=1)
        return (s * np.asarray(self.radii)) @ self.rot.T + np.asarray(self.center)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Tight axis-aligned bounds (lo, hi) of the solid."""
        ext = np.sqrt(((self.rot * np.asarray(self.radii)) ** 2).sum(axis=1))
        c = np.asarray(self.center)
        return c - ext, c + ext

    def moved(self, t: np.ndarray) -> Ellipsoid:
        return replace(self, center=tuple(np.asarray(self.center) + t))

    @property
    def axis(self) -> np.ndarray:
        """Unit vector of the longest semi-axis."""
        return self.rot[:, int(np.argmax(self.radii))]


@dataclass(frozen=True)
class Capsule:
    """Solid capsule: points within ``radius`` of the segment p0-p1 (a swept sphere)."""

    p0: tuple[float, float, float]
    p1: tuple[float, float, float]
    radius: float

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.subtract(self.p1, self.p0)))

    @property
    def volume(self) -> float:
        """Exact volume (mm^3): pi r^2 L + 4/3 pi r^3."""
        r = self.radius
        return np.pi * r * r * self.length + 4.0 / 3.0 * np.pi * r**3

    @property
    def axis(self) -> np.ndarray:
        d = np.subtract(self.p1, self.p0)
        return d / np.linalg.norm(d)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        """Exact signed distance (n,) mm."""
        a, b = np.asarray(self.p0, float), np.asarray(self.p1, float)
        pa, ba = np.asarray(p, float) - a, b - a
        h = np.clip(pa @ ba / (ba @ ba), 0.0, 1.0)
        return np.linalg.norm(pa - h[:, None] * ba, axis=1) - self.radius

    def inside(self, p: np.ndarray) -> np.ndarray:
        return self.sdf(p) <= 0.0

    def surface_points(self, n: int = 20000) -> np.ndarray:
        """Points (≈n, 3) on the surface: a cylinder plus two hemispheres."""
        r, L = self.radius, self.length
        area_cyl, area_sph = 2 * np.pi * r * L, 4 * np.pi * r * r
        n_cyl = int(n * area_cyl / (area_cyl + area_sph))
        n_sph = n - n_cyl
        ax = self.axis
        tmp = np.array([1.0, 0, 0]) if abs(ax[0]) < 0.9 else np.array([0, 1.0, 0])
        e1 = np.cross(ax, tmp)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(ax, e1)
        m = max(int(np.sqrt(n_cyl * L / (2 * np.pi * r))), 2)
        k = max(n_cyl // m, 8)
        s, th = np.meshgrid(np.linspace(0, L, m), np.linspace(0, 2 * np.pi, k, endpoint=False))
        cyl = (
            np.asarray(self.p0)
            + s.reshape(-1, 1) * ax
            + r * (np.cos(th).reshape(-1, 1) * e1 + np.sin(th).reshape(-1, 1) * e2)
        )
        sph = Ellipsoid((0, 0, 0), (r, r, r), np.eye(3)).surface_points(n_sph)
        sph = np.where((sph @ ax >= 0)[:, None], sph + self.p1, sph + self.p0)
        return np.vstack([cyl, sph])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        a, b = np.asarray(self.p0), np.asarray(self.p1)
        return np.minimum(a, b) - self.radius, np.maximum(a, b) + self.radius

    def moved(self, t: np.ndarray) -> Capsule:
        t = np.asarray(t)
        return replace(self, p0=tuple(np.asarray(self.p0) + t), p1=tuple(np.asarray(self.p1) + t))


Solid = Ellipsoid | Capsule


def signed_gap(a: Solid, b: Solid, n: int = 20000) -> float:
    """Signed surface-to-surface distance (mm) between two solids; negative if they overlap.

    Exact up to the surface sampling (``n`` points per solid, error well below 0.05 mm for
    bone-sized solids).
    """
    from scipy.spatial import cKDTree

    pa, pb = a.surface_points(n), b.surface_points(n)
    inside_b = b.inside(pa)
    if inside_b.any():  # overlap: depth of a's points inside b
        d, _ = cKDTree(pb).query(pa[inside_b])
        return -float(d.max())
    inside_a = a.inside(pb)
    if inside_a.any():
        d, _ = cKDTree(pa).query(pb[inside_a])
        return -float(d.max())
    d, _ = cKDTree(pb).query(pa)
    return float(d.min())


def place_at_gap(
    solid: Solid, parent: Solid, away: np.ndarray, gap: float, span: float = 40.0, n: int = 4000
) -> Solid:
    """Translate ``solid`` along the unit vector ``away`` until its gap to ``parent`` is ``gap``.

    ``away`` points from the parent towards the solid; the gap grows with the translation.
    Steps of 1 mm from the laid-out position to bracket the gap, then bisection to 0.01 mm.
    """
    away = np.asarray(away, float) / np.linalg.norm(away)

    def g(t: float) -> float:
        return signed_gap(solid.moved(t * away), parent, n=n)

    step = 1.0 if g(0.0) < gap else -1.0
    t = 0.0
    while (g(t + step) < gap) == (step > 0):
        t += step
        if abs(t) > span:
            raise ValueError("place_at_gap: target gap not reached within span; check the layout")
    lo, hi = sorted((t, t + step))
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        if g(mid) < gap:
            lo = mid
        else:
            hi = mid
    return solid.moved(0.5 * (lo + hi) * away)
