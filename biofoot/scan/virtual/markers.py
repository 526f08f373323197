"""A virtual marker-stereo rig: dark skin markers (discs on the surface) seen by a ring of
calibrated cameras, with occlusion from the z-buffer, shading and read noise."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.io.atomic import atomic_path, write_text
from biofoot.scan.camera import Camera
from biofoot.scan.virtual.raster import rasterize
from biofoot.scan.virtual.views import write_camera

MARKER_RADIUS_MM = 2.5  # printed skin dots, mm
MARKER_GREY = 25.0  # grey level of a dot under full light


MIN_SPACING = 4 * MARKER_RADIUS_MM  # centre distance: dots never touch


def marker_points(mesh, n: int, *, seed: int = 0, min_z: float | None = None) -> np.ndarray:
    """Up to ``n`` marker centres ``(n, 3)`` mm spread on the surface (above ``min_z``), at
    least :data:`MIN_SPACING` apart."""
    import trimesh

    pts, _ = trimesh.sample.sample_surface_even(mesh, 4 * n, radius=MIN_SPACING, seed=seed)
    if min_z is not None:
        pts = pts[pts[:, 2] >= min_z]
    return np.asarray(pts[:n], float)


def marker_image(
    mesh,
    cam: Camera,
    markers: np.ndarray,
    *,
    radius: float = MARKER_RADIUS_MM,
    noise: float = 1.0,
    blur_px: float = 0.7,
    seed: int = 0,
    supersample: int = 2,
) -> np.ndarray:
    """Grey ``uint8`` image of the mesh (Lambert, lit from the camera) with dark discs of
    ``radius`` mm at ``markers``; Gaussian optical blur ``blur_px`` and read noise (grey
    levels). Pixels integrate ``supersample**2`` rays (area-weighted dot edges)."""
    import cv2
    from scipy.spatial import cKDTree

    w, h = cam.size
    ss = int(supersample)
    big = Camera(
        cam.K * [[ss], [ss], [1]] + [[0, 0, (ss - 1) / 2], [0, 0, (ss - 1) / 2], [0, 0, 0]],
        (w * ss, h * ss),
        cam.R,
        cam.t,
    )
    depth, face = rasterize(mesh.vertices, mesh.faces, big)
    hit = face >= 0
    o, d = big.rays()
    dcam = d @ big.R.T
    tt = np.where(hit.ravel(), depth.ravel() / dcam[:, 2], 0.0)
    pts = o + tt[:, None] * d
    cos = np.abs(np.einsum("ij,ij->i", mesh.face_normals[np.where(hit, face, 0).ravel()], d))
    dist = np.full(len(pts), np.inf)
    on = hit.ravel()
    dist[on] = cKDTree(markers).query(pts[on], distance_upper_bound=2 * radius)[0]
    albedo = np.where(dist <= radius, MARKER_GREY / 220.0, 1.0)
    img = np.where(hit.ravel(), 20 + 200 * cos * albedo, 0.0).reshape(h * ss, w * ss)
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3))
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def write_marker_dataset(
    folder: str | os.PathLike[str],
    mesh,
    cams: list[Camera],
    markers: np.ndarray,
    *,
    noise=1.0,
    supersample: int = 2,
) -> Path:
    """Marker images, per-camera calibrations and a stereo ``manifest.toml``."""
    import cv2

    folder = Path(folder)
    for k, cam in enumerate(cams):
        with atomic_path(folder / "images" / f"view_{k:02d}.png") as tmp:
            cv2.imwrite(
                str(tmp),
                marker_image(mesh, cam, markers, noise=noise, seed=k, supersample=supersample),
            )
        write_camera(folder / "calib" / f"view_{k:02d}.yml", cam)
    text = f"""# virtual marker stereo ({len(cams)} cameras), biofoot.scan.virtual.markers
# (examples/scans/virtual_markers.toml: make its data with examples/scan_stereo_markers.py)
name = "virtual-markers"

[images]
files = "images/view_*.png"

[calibration]
format = "opencv"
files = "calib/view_*.yml"

[markers]
polarity = "dark"
min_area_px = 3
max_area_px = 200

[match]
epipolar_px = 1.5
support_px = 1.5
min_support = 4

[filter]
max_rms_px = 0.5
min_views = 4
neighbours = 6
std_ratio = 3.0

[surface]
max_edge_mm = 40.0
watertight = false
"""
    return write_text(folder / "manifest.toml", text)
