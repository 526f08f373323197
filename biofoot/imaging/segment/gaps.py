"""Open a gap between touching bone labels, so their surfaces can be meshed apart.

A tet mesher needs bone surfaces that do not touch or cross; segmented bones touch wherever the
joint space is thinner than a voxel. :func:`open_joint_gaps` removes, at every contact, the
boundary voxels of the label with the higher id, so that any two different labels end up at
least ``gap + 1`` voxels apart in the 26-neighbourhood (Chebyshev) sense.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

_BIG = np.iinfo(np.int32).max


def open_joint_gaps(labels: np.ndarray, gap: int = 1) -> np.ndarray:
    """Return a copy of ``labels`` (planes, rows, cols) int with touching labels pulled apart.

    Parameters
    ----------
    labels : (planes, rows, cols) int
        0 = background.
    gap : int
        Number of voxel layers removed from the higher label at each contact (0 = unchanged).

    Returns
    -------
    (planes, rows, cols) int
        Same dtype; only voxels at contacts between different labels are set to 0.
    """
    out = np.array(labels, copy=True)
    for _ in range(int(gap)):
        key = np.where(out > 0, out.astype(np.int64), _BIG)
        lowest = ndimage.minimum_filter(key, size=3, mode="constant", cval=_BIG)
        touching = (out > 0) & (lowest < out)
        if not touching.any():
            break
        out[touching] = 0
    return out
