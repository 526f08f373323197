"""Pinhole cameras and projectors (OpenCV conventions) and ray geometry.

``x_cam = R @ X + t`` maps world mm to the device frame (z forward, x right, y down);
pixels ``(u, v) = K @ (x/z, y/z, 1)`` after OpenCV distortion ``dist`` (k1 k2 p1 p2 [k3]).
A projector is the same model used in reverse (Zhang & Huang 2006).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from biofoot.errors import InputError


@dataclass(frozen=True)
class Camera:
    """Pinhole device.

    Attributes
    ----------
    K : (3, 3) float
        Intrinsics in px.
    size : (width, height) int
        Image size in px.
    R : (3, 3) float
        World → device rotation.
    t : (3,) float
        World → device translation, mm.
    dist : (5,) float
        OpenCV distortion coefficients (zeros: none).
    """

    K: np.ndarray
    size: tuple[int, int]
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self):
        for name, shape in (("K", (3, 3)), ("R", (3, 3)), ("t", (3,))):
            a = np.asarray(getattr(self, name), float)
            if a.shape != shape:
                raise InputError(f"Camera.{name} must have shape {shape}, got {a.shape}")
            object.__setattr__(self, name, a)
        object.__setattr__(self, "dist", np.asarray(self.dist, float).ravel())
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))

    @property
    def center(self) -> np.ndarray:
        """Optical centre in world mm, ``(3,)``."""
        return -self.R.T @ self.t

    def pixel_grid(self) -> np.ndarray:
        """All pixel centres ``(rows*cols, 2)`` as (u, v), row-major."""
        w, h = self.size
        v, u = np.mgrid[0:h, 0:w]
        return np.column_stack([u.ravel(), v.ravel()]).astype(float)

    def normalized(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted normalised coordinates ``(n, 2)`` of pixels ``(n, 2)``."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        if not np.any(self.dist):
            kinv = np.linalg.inv(self.K)
            return uv @ kinv[:2, :2].T + kinv[:2, 2]
        import cv2

        return cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.dist).reshape(-1, 2)

    def rays(self, uv: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World rays through pixels: origin ``(3,)`` and unit directions ``(n, 3)``."""
        uv = self.pixel_grid() if uv is None else uv
        xy = self.normalized(uv)
        d = np.column_stack([xy, np.ones(len(xy))]) @ self.R  # R.T @ d_cam for each row
        return self.center, d / np.linalg.norm(d, axis=1, keepdims=True)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(n, 2)`` and depths ``(n,)`` (device z, mm) of world points ``(n, 3)``."""
        p = np.asarray(points, float).reshape(-1, 3) @ self.R.T + self.t
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = p[:, :2] / z[:, None]
        if np.any(self.dist):
            xy = _distort(xy, self.dist)
        return xy @ self.K[:2, :2].T + self.K[:2, 2], z


def _distort(xy: np.ndarray, d: np.ndarray) -> np.ndarray:
    d = np.concatenate([d, np.zeros(max(0, 5 - d.size))])
    k1, k2, p1, p2, k3 = d[:5]
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([xd, yd])


def look_at(eye, target, up=(0.0, -1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """World → device ``(R, t)`` for a device at ``eye`` looking at ``target`` (mm).

    ``up`` is the world direction that should appear towards the top of the image.
    """
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)  # image y points down (along -up), x = y cross z
    if np.linalg.norm(x) < 1e-9:
        raise InputError("look_at: view direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    return R, -R @ eye


def intrinsics(width: int, height: int, fov_x_deg: float) -> np.ndarray:
    """K for a centred principal point and a horizontal field of view (degrees)."""
    f = 0.5 * width / np.tan(np.radians(fov_x_deg) / 2)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])


def triangulate_column(
    cam: Camera, proj: Camera, uv: np.ndarray, proj_coord: np.ndarray, *, axis: str = "u"
) -> np.ndarray:
    """Intersect camera rays with projector column (or row) planes.

    Parameters
    ----------
    uv : (n, 2) camera pixels
    proj_coord : (n,) projector column ``u_p`` (``axis="u"``) or row ``v_p`` (``"v"``), px.
        Projector distortion is ignored (planes); pass undistorted coordinates.

    Returns
    -------
    (n, 3) world points, mm (NaN where the ray is parallel to the plane).
    """
    c, d = cam.rays(uv)
    pc = np.asarray(proj_coord, float).ravel()
    K = proj.K
    n_p = np.zeros((pc.size, 3))
    if axis == "u":  # fx*x + (cx - u)*z = 0 in projector coordinates
        n_p[:, 0], n_p[:, 2] = K[0, 0], K[0, 2] - pc
    else:
        n_p[:, 1], n_p[:, 2] = K[1, 1], K[1, 2] - pc
    n_w = n_p @ proj.R  # R.T @ n_p
    denom = np.einsum("ij,ij->i", n_w, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (n_w @ (proj.center - c)) / denom
    s[np.abs(denom) < 1e-12] = np.nan
    return c + s[:, None] * d
