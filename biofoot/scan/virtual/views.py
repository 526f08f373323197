"""Virtual multi-view rigs: rings of calibrated cameras around a mesh, the silhouettes they
see (exact z-buffer rasterisation, :mod:`.raster`), and a foot-sized test solid.

Datasets on disk (images, one OpenCV FileStorage calibration per camera, a manifest) let the
whole ``biofoot scan silhouette`` route run without hardware.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.io.atomic import atomic_path, write_text
from biofoot.scan import calibio
from biofoot.scan.camera import Camera, intrinsics, look_at
from biofoot.scan.virtual.raster import rasterize

FOOT_SIZE_MM = (250.0, 95.0, 70.0)  # length, width, height of the test solid (adult foot)


def foot_solid(size=FOOT_SIZE_MM, subdivisions: int = 4):
    """A smooth foot-sized ellipsoid (trimesh, mm, centred on the origin, length along x).

    Its volume is known to the mesh's own accuracy (``mesh.volume``); a convex solid is
    exactly its own visual hull given enough views, which makes hull tests sharp.
    """
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    m.apply_scale(np.asarray(size, float) / 2)
    return m


def ring(
    n: int,
    *,
    radius: float = 600.0,
    height: float = 250.0,
    target=(0.0, 0.0, 0.0),
    size=(320, 240),
    fov_deg: float = 30.0,
    start_deg: float = 0.0,
) -> list[Camera]:
    """``n`` cameras on a horizontal circle (world z up) looking at ``target`` (mm)."""
    tgt = np.asarray(target, float)
    cams = []
    for a in np.radians(start_deg + 360.0 * np.arange(n) / n):
        eye = tgt + np.array([radius * np.cos(a), radius * np.sin(a), height])
        R, t = look_at(eye, tgt, up=(0.0, 0.0, 1.0))
        cams.append(Camera(intrinsics(*size, fov_deg), size, R, t))
    return cams


def silhouettes(mesh, cams: list[Camera]) -> list[np.ndarray]:
    """Exact silhouettes ``(rows, cols) bool`` of ``mesh`` in each camera."""
    return [rasterize(mesh.vertices, mesh.faces, c)[1] >= 0 for c in cams]


def shaded(mesh, cam: Camera, *, noise: float = 2.0, seed: int = 0) -> np.ndarray:
    """A grey ``uint8`` image: the mesh lit from the camera (Lambert) on black, plus
    Gaussian read noise of ``noise`` grey levels."""
    _, face = rasterize(mesh.vertices, mesh.faces, cam)
    hit = face >= 0
    _, d = cam.rays()
    nrm = mesh.face_normals[np.where(hit, face, 0).ravel()]
    cos = np.abs(np.einsum("ij,ij->i", nrm, d)).reshape(hit.shape)
    img = np.where(hit, 60 + 160 * cos, 8.0)
    img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def write_camera(path: str | os.PathLike[str], cam: Camera) -> Path:
    """One camera as OpenCV FileStorage (keys of :data:`calibio.CAMERA_KEYS`)."""
    return calibio.write_matrices(
        path,
        {
            "camera_matrix": cam.K,
            "distortion_coefficients": np.zeros(5),
            "R": cam.R,
            "T": cam.t,
            "image_width": cam.size[0],
            "image_height": cam.size[1],
        },
    )


def write_silhouette_dataset(
    folder: str | os.PathLike[str], mesh, cams: list[Camera], *, voxel: float = 2.0, noise=2.0
) -> Path:
    """Shaded images, per-camera calibrations and a silhouette ``manifest.toml``."""
    import cv2

    folder = Path(folder)
    for k, cam in enumerate(cams):
        with atomic_path(folder / "images" / f"view_{k:02d}.png") as tmp:
            cv2.imwrite(str(tmp), shaded(mesh, cam, noise=noise, seed=k))
        write_camera(folder / "calib" / f"view_{k:02d}.yml", cam)
    lo, hi = mesh.bounds
    pad = 0.1 * (hi - lo) + 2 * voxel
    b = np.vstack([lo - pad, hi + pad]).round(3).tolist()
    text = f"""# virtual ring of {len(cams)} cameras, written by biofoot.scan.virtual.views
name = "virtual-silhouette"

[images]
files = "images/view_*.png"

[calibration]
format = "opencv"
files = "calib/view_*.yml"

[silhouette]
threshold = 0.15

[hull]
bounds = {b}
voxel_mm = {voxel}
levels = 3
"""
    return write_text(folder / "manifest.toml", text)
