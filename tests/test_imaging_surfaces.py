"""Label masks to bone surfaces: solid fill, volume-keeping iso-level, smoothness, thin parts."""

from __future__ import annotations

import numpy as np
import pytest

from biofoot.errors import InputError
from biofoot.imaging.surfaces import mask_surface, solid_fill

EYE = np.eye(4)


def ball_mask(radius: float = 10.0, n: int = 32) -> tuple[np.ndarray, np.ndarray]:
    g = np.mgrid[0:n, 0:n, 0:n] - (n - 1) / 2
    return np.sqrt((g**2).sum(axis=0)) <= radius, g


def test_ball_surface_is_smooth_and_keeps_the_voxel_volume():
    mask, _ = ball_mask()
    mesh = mask_surface(mask, EYE, name="ball")
    assert mesh.is_watertight and mesh.volume > 0 and mesh.body_count == 1
    assert mesh.volume == pytest.approx(mask.sum(), rel=0.01)
    # a 1-voxel staircase: the smoothed surface follows the true sphere within 0.25 voxel
    # (0.35-voxel blur at level 0.5, the former default: about 0.45 voxel off, and 7 % small)
    r = np.linalg.norm(mesh.vertices - 15.5, axis=1)
    assert np.abs(r - 10.0).max() < 0.25
    assert np.sqrt(np.mean((r - 10.0) ** 2)) < 0.1
    assert mesh.metadata["mask_volume_mm3"] == pytest.approx(mask.sum())


def test_thin_rod_keeps_its_volume():
    g = np.mgrid[0:40, 0:12, 0:12].astype(float)
    rod = ((g[1] - 5.5) ** 2 + (g[2] - 5.5) ** 2 <= 2.5**2) & (g[0] > 4) & (g[0] < 35)
    mesh = mask_surface(rod, EYE, name="rod")
    # at the plain 0.5 level the 1-voxel blur would lose ~25 % of this 5-voxel rod
    assert mesh.volume == pytest.approx(rod.sum(), rel=0.02)
    assert mesh.metadata["iso_level"] < 0.45


def test_solid_fill_fills_cavities_and_slice_holes_only():
    mask, g = ball_mask()
    r = np.sqrt((g**2).sum(axis=0))
    hollow = mask & (r >= 6)  # a closed shell: its cavity is filled
    assert np.array_equal(solid_fill(hollow), mask)
    cup = mask & (r >= 7) & (g[0] < 6)  # open at one end: each slice across is a ring
    filled = solid_fill(cup)
    assert filled[(r < 7) & (g[0] < 6)].all()
    assert not filled[~(mask & (g[0] < 6))].any()  # nothing outside the cup's hull
    groove = mask & ~((np.abs(g[1]) < 1.5) & (g[2] > 6))  # an open groove stays open
    assert not solid_fill(groove)[(np.abs(g[1]) < 1.5) & (g[2] > 6)].any()


def test_tiny_and_bad_masks():
    tiny = np.zeros((8, 8, 8), bool)
    tiny[3:5, 3:5, 2:5] = True  # 12 voxels: below 0.5 after the blur, still meshed
    mesh = mask_surface(tiny, EYE, name="tiny")
    assert mesh.is_watertight and 0 < mesh.volume
    with pytest.raises(InputError, match="too small"):
        mask_surface(tiny[:, :, :3], EYE, name="speck")
    with pytest.raises(InputError, match="must be >= 0"):
        mask_surface(tiny, EYE, sigma=-1.0)
