"""A virtual laser-stripe rig: a line laser (a light plane from a source point) and a
camera; the stripe is rendered on any mesh with occlusion (the laser's own z-buffer),
Gaussian beam profile, speckle, optical blur, read noise and 8-bit saturation."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.io.atomic import atomic_path, write_text
from biofoot.scan.camera import Camera, intrinsics, look_at
from biofoot.scan.virtual.raster import rasterize
from biofoot.scan.virtual.views import write_camera

BEAM_SIGMA_MM = 0.4  # Gaussian half-width of the light sheet on the surface, mm
SHADOW_TOLERANCE_MM = 1.0  # a point is lit if within this of the laser's nearest surface
LASER_MAP_PX = 256  # the laser's own z-buffer (occlusion), px per side


@dataclass(frozen=True)
class LaserRig:
    """Camera + line laser. ``plane`` is ``(n, d)`` (``n . X = d``), containing ``source``."""

    cam: Camera
    source: np.ndarray
    plane: tuple
    peak: float = 200.0
    ambient: float = 12.0


def standard_rig(size=(320, 240), fov_deg: float = 30.0) -> LaserRig:
    """Laser 500 mm above the stage, sheet in the plane x = 0; camera 260 mm to the side
    and 480 mm up (about 28 degrees of triangulation), looking at the sheet."""
    R, t = look_at((260.0, 0.0, 480.0), (0.0, 0.0, 30.0), up=(0.0, 0.0, 1.0))
    cam = Camera(intrinsics(*size, fov_deg), size, R, t)
    return LaserRig(cam, np.array([0.0, 0.0, 500.0]), (np.array([1.0, 0.0, 0.0]), 0.0))


def _laser_device(rig: LaserRig) -> Camera:
    R, t = look_at(rig.source, rig.source - [0, 0, 1.0], up=(0.0, 1.0, 0.0))
    return Camera(intrinsics(LASER_MAP_PX, LASER_MAP_PX, 110.0), (LASER_MAP_PX,) * 2, R, t)


def laser_image(
    mesh,
    rig: LaserRig,
    *,
    noise: float = 1.0,
    speckle: float = 0.1,
    blur_px: float = 0.7,
    supersample: int = 2,
    seed: int = 0,
) -> np.ndarray:
    """Grey ``uint8`` camera image of the stripe on ``mesh`` (world mm).

    ``speckle`` is the relative standard deviation of multiplicative laser speckle per
    (supersampled) pixel; ``noise`` the read noise in grey levels.
    """
    import cv2

    cam = rig.cam
    w, h = cam.size
    ss = int(supersample)
    K = cam.K * [[ss], [ss], [1]] + [[0, 0, (ss - 1) / 2], [0, 0, (ss - 1) / 2], [0, 0, 0]]
    big = Camera(K, (w * ss, h * ss), cam.R, cam.t)
    depth, face = rasterize(mesh.vertices, mesh.faces, big)
    hit = (face >= 0).ravel()
    o, d = big.rays()
    dcam = d @ big.R.T
    tt = np.where(hit, depth.ravel() / dcam[:, 2], 0.0)
    pts = o + tt[:, None] * d
    n, dd = rig.plane
    dist = np.abs(pts @ n - dd)
    lz, _lf = rasterize(mesh.vertices, mesh.faces, dev := _laser_device(rig))
    uvl, zl = dev.project(pts)
    ui = np.clip(np.round(uvl).astype(int), 0, LASER_MAP_PX - 1)
    lit = hit & (zl - lz[ui[:, 1], ui[:, 0]] < SHADOW_TOLERANCE_MM)
    nrm = mesh.face_normals[np.where(hit, face.ravel(), 0)]
    ldir = rig.source - pts
    ldir /= np.maximum(np.linalg.norm(ldir, axis=1, keepdims=True), 1e-9)
    cos_l = np.abs(np.einsum("ij,ij->i", nrm, ldir))
    rng = np.random.default_rng(seed)
    beam = rig.peak * np.exp(-0.5 * (dist / BEAM_SIGMA_MM) ** 2) * np.maximum(cos_l, 0.3)
    beam *= np.clip(1 + speckle * rng.standard_normal(beam.shape), 0, None)
    img = np.where(hit, rig.ambient + np.where(lit, beam, 0.0), 0.0).reshape(h * ss, w * ss)
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3))
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def stage(size=(320.0, 160.0), thickness: float = 4.0):
    """The stage plate (trimesh box), top face at z = 0."""
    import trimesh

    box = trimesh.creation.box((size[0], size[1], thickness))
    box.apply_translation((0, 0, -thickness / 2))
    return box


def write_laser_dataset(
    folder: str | os.PathLike[str],
    mesh,
    rig: LaserRig,
    *,
    frames: int,
    step: float,
    start: float,
    targets=(0.0, 40.0, 80.0),
    noise: float = 1.0,
    speckle: float = 0.1,
) -> Path:
    """A linear sweep of ``mesh`` (moved ``start + k * step`` mm along x per frame),
    calibration images of a flat target at heights ``targets`` (mm), the camera
    calibration and a laser ``manifest.toml``."""
    import cv2

    folder = Path(folder)
    for k in range(frames):
        m = mesh.copy()
        m.apply_translation((start + k * step, 0.0, 0.0))
        with atomic_path(folder / "sweep" / f"frame_{k:03d}.png") as tmp:
            img = laser_image(m, rig, noise=noise, speckle=speckle, seed=k)
            cv2.imwrite(str(tmp), img)
    lines = []
    for j, zt in enumerate(targets):
        plate = stage()
        plate.apply_translation((0, 0, zt))
        with atomic_path(folder / "targets" / f"target_{j}.png") as tmp:
            img = laser_image(plate, rig, noise=noise, speckle=speckle, seed=1000 + j)
            cv2.imwrite(str(tmp), img)
        lines.append(
            f'[[laser.targets]]\nimage = "targets/target_{j}.png"\nplane = [0.0, 0.0, 1.0, {zt}]\n'
        )
    write_camera(folder / "camera.yml", rig.cam)
    text = f"""# virtual laser-stripe sweep, written by biofoot.scan.virtual.laser
# (examples/scans/virtual_laser.toml: make its data with examples/scan_laser_sweep.py)
name = "virtual-laser"

[images]
files = "sweep/frame_*.png"

[calibration]
file = "camera.yml"

[surface]
max_edge_mm = {2.5 * step}

[stripe]
min_peak = 60.0
method = "gaussian"

[sweep]
kind = "linear"
step_mm = {step}
start_mm = {start}
direction = [1.0, 0.0, 0.0]

[laser]
{chr(10).join(lines)}"""
    return write_text(folder / "manifest.toml", text)
