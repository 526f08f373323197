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


def depth_figure(
    depth: np.ndarray, mask: np.ndarray, *, title: str = "", quantity: str = "depth z"
):
    """The figure of :func:`write_depth_png` (not saved)."""
    from matplotlib.patches import Patch

    from biofoot.viz import rules

    depth = np.asarray(depth, float)
    m = np.asarray(mask, bool) & np.isfinite(depth)
    rng = rules.colour_range(depth[m])
    h, w = depth.shape
    fig, ax = rules.new_figure(9.0, float(np.clip(7.2 * h / w + 1.6, 3.5, 10.0)))
    cmap = __import__("matplotlib").colormaps["viridis"].with_extremes(bad=rules.NO_DATA_COLOUR)
    im = ax.imshow(
        np.ma.masked_array(depth, ~m),
        cmap=cmap,
        vmin=rng.vmin,
        vmax=rng.vmax,
        interpolation="nearest",
    )
    ax.set(xlabel="image column (px)", ylabel="image row (px)")
    rules.colour_bar(fig, im, ax, rng, quantity, "mm", shrink=0.9)
    ax.legend(
        handles=[Patch(facecolor=rules.NO_DATA_COLOUR, edgecolor="0.4", label="no measurement")],
        loc="upper right",
        fontsize=9,
        framealpha=0.9,
    )
    ax.set_title(title or f"{quantity}: {int(m.sum())} of {m.size} pixels measured")
    return fig


def write_depth_png(
    path: str | os.PathLike[str],
    depth: np.ndarray,
    mask: np.ndarray,
    *,
    title: str = "",
    quantity: str = "depth z",
) -> Path:
    """Picture of a depth/height map (mm): valid pixels coloured on a data-range scale with a
    colour bar, pixels without a measurement in :data:`biofoot.viz.rules.NO_DATA_COLOUR`."""
    from biofoot.viz import rules

    return rules.save(depth_figure(depth, mask, title=title, quantity=quantity), path)
