"""User hints: seed points (mm) from a case file, and external label maps.

Seed file (TOML, paths and units as everywhere in biofoot: patient LPS mm)::

    # cases/vhf_right_seeds.toml
    side = "right"                 # optional: which foot the points belong to
    radius_mm = 2.0                # optional: seed ball radius (mm), default 2
    [points]                       # bone name = [x, y, z] in patient LPS mm
    talus = [-40.0, 262.0, 150.0]
    navicular = [-32.0, 240.0, 118.0]
    calcaneus = [[-45.0, 290.0, 110.0], [-38.0, 275.0, 122.0]]   # or several points

Names are those of :data:`biofoot.imaging.segment.naming.ALL_NAMES`. Each seed becomes a
watershed marker (a small ball); the seeds of one bone are one marker, regions of different
bones never merge, and the region holding a bone's seeds gets its name. A second point
holds a part of a bone that the flood from the first would lose to a neighbour across a
joint that does not show.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from biofoot.config import Table
from biofoot.errors import ConfigError, InputError
from biofoot.imaging.segment.naming import ALL_NAMES

#: Default radius of a seed ball (mm).
SEED_RADIUS_MM = 2.0


@dataclass(frozen=True)
class Seed:
    """A user seed point: bone ``name`` at ``point`` (3,) patient LPS mm."""

    name: str
    point: tuple[float, float, float]
    radius_mm: float = SEED_RADIUS_MM


def read_seeds(path: str | os.PathLike[str]) -> tuple[list[Seed], str | None]:
    """Read a seed file (format in the module docstring); returns (seeds, side or None)."""
    t = Table.from_file(path)
    side = t.string("side", "", choices=("", "right", "left")) or None
    radius = t.number(
        "radius_mm", SEED_RADIUS_MM, check=lambda v: 0.5 <= v <= 10, expect="in 0.5..10 mm"
    )
    pts = t.table("points")
    seeds = []
    for name in list(pts.keys()):
        if name not in ALL_NAMES:
            raise ConfigError(
                f"{path} [points]: unknown bone {name!r}; expected one of {', '.join(ALL_NAMES)}"
            )
        v = pts.raw(name)
        if isinstance(v, list) and v and all(isinstance(x, list) for x in v):
            many = Table({f"{name}[{i}]": x for i, x in enumerate(v)}, pts.where, pts.base)
            points = [many.vector(f"{name}[{i}]", 3) for i in range(len(v))]
        else:
            points = [pts.vector(name, 3)]
        seeds += [Seed(name, tuple(float(c) for c in p), float(radius)) for p in points]
    pts.done()
    t.done()
    return seeds, side


def seed_markers(shape, affine, spacing, seeds, label_map, box):
    """Hint markers on a foot block.

    Parameters
    ----------
    shape : (3,) int
        Block shape (planes, rows, cols).
    affine : (4, 4) float
        Block voxel → patient mm.
    spacing : (3,) float
    seeds : list of Seed or None
    label_map : (P, R, C) int or None
        External labels on the full CT grid; ``box`` cuts the block out.
    box : tuple of 3 slices

    Returns
    -------
    hints : (planes, rows, cols) int32 or None
        Marker id per hint (0 = none); seeds of one name share one id (the first's).
    forced : list of ((3,) int, str)
        Voxel index in the block and bone name of each seed inside the block.
    """
    if not seeds and label_map is None:
        return None, []
    hints = np.zeros(shape, np.int32)
    forced = []
    inv = np.linalg.inv(np.asarray(affine, float))
    grid = np.indices(shape, sparse=True)
    ids: dict[str, int] = {}
    for j, s in enumerate(seeds or [], start=1):
        i = ids.setdefault(s.name, j)
        ijk = np.asarray(s.point, float) @ inv[:3, :3].T + inv[:3, 3]
        c = np.rint(ijk).astype(int)
        if np.any(c < 0) or np.any(c >= np.asarray(shape)):
            continue  # a seed of the other foot
        r2 = sum(((g - ci) * sp) ** 2 for g, ci, sp in zip(grid, c, spacing, strict=True))
        hints[(r2 <= s.radius_mm**2) & (hints == 0)] = i  # earlier (deeper) seeds win
        forced.append((c, s.name))
    if label_map is not None:
        lm = np.asarray(label_map)[box]
        if not np.issubdtype(lm.dtype, np.integer):
            raise InputError(f"label map must be integer, got {lm.dtype}")
        base = len(seeds or [])
        free = hints == 0
        hints[free & (lm > 0)] = base + lm[free & (lm > 0)].astype(np.int32)
    return (hints if hints.any() else None), forced
