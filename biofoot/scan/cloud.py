"""Point-cloud outputs: binary PLY (x, y, z mm + optional quality), depth preview PNG."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.io.atomic import atomic_path


@dataclass(frozen=True)
class PointCloud:
    """Points ``(n, 3)`` mm with an optional per-point ``quality (n,)`` (e.g. modulation)."""

    points: np.ndarray
    quality: np.ndarray | None = None

    def __post_init__(self):
        p = np.asarray(self.points, float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"PointCloud.points must be (n, 3), got {p.shape}")
        if self.quality is not None and np.shape(self.quality) != (len(p),):
            raise InputError(
                f"len(points) = {len(p)}, but quality has shape {np.shape(self.quality)}"
            )
        object.__setattr__(self, "points", p)


def from_grid(points: np.ndarray, mask: np.ndarray, quality: np.ndarray | None = None):
    """Cloud of the valid pixels of a ``(rows, cols, 3)`` point grid."""
    m = np.asarray(mask, bool) & np.isfinite(points).all(axis=-1)
    q = None if quality is None else np.asarray(quality, np.float32)[m]
    return PointCloud(points[m], q)


def write_ply(path: str | os.PathLike[str], cloud: PointCloud) -> Path:
    """Binary little-endian PLY with float32 x, y, z (and quality)."""
    path = Path(path)
    n = len(cloud.points)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cloud.quality is not None:
        fields.append(("quality", "<f4"))
    rec = np.zeros(n, dtype=fields)
    rec["x"], rec["y"], rec["z"] = cloud.points.T
    if cloud.quality is not None:
        rec["quality"] = cloud.quality
    header = "ply\nformat binary_little_endian 1.0\ncomment biofoot FPP, units mm\n"
    header += f"element vertex {n}\n"
    header += "".join(f"property float {name}\n" for name, _ in fields)
    header += "end_header\n"
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(rec.tobytes())
    return path


def read_ply(path: str | os.PathLike[str]) -> PointCloud:
    """Read a PLY written by :func:`write_ply` (via trimesh for generality)."""
    import trimesh

    pc = trimesh.load(str(path), process=False)
    return PointCloud(np.asarray(pc.vertices, float))


COLOUR_BAR_PX = 64  # width of the colour bar appended to depth.png


def write_depth_png(path: str | os.PathLike[str], depth: np.ndarray, mask: np.ndarray):
    """Colour preview of a depth/height map (valid pixels scaled 1..99 %, invalid black)
    with a colour bar of :data:`COLOUR_BAR_PX` px on the right labelled with the range.

    Returns the colour range ``(lo, hi)`` in the map's units (NaN when nothing is valid).
    """
    import cv2

    path = Path(path)
    depth = np.asarray(depth, np.float32)
    m = np.asarray(mask, bool) & np.isfinite(depth)
    h = depth.shape[0]
    img = np.zeros((h, depth.shape[1] + COLOUR_BAR_PX, 3), np.uint8)
    lo = hi = float("nan")
    if m.any():
        lo, hi = (float(v) for v in np.percentile(depth[m], [1, 99]))
        g = np.clip((depth - lo) / max(hi - lo, 1e-9), 0, 1)
        col = cv2.applyColorMap(np.nan_to_num(g * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
        img[:, : depth.shape[1]][m] = col[m]
        ramp = np.linspace(255, 0, h).astype(np.uint8)[:, None].repeat(COLOUR_BAR_PX // 3, 1)
        x0 = depth.shape[1] + 4
        img[:, x0 : x0 + ramp.shape[1]] = cv2.applyColorMap(ramp, cv2.COLORMAP_VIRIDIS)
        scale = max(0.3, min(0.5, h / 600))
        for text, y in ((f"{hi:.4g}", int(14 * scale / 0.4)), (f"{lo:.4g}", h - 4)):
            cv2.putText(img, text, (x0, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1)
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), img)
    return lo, hi
