"""Field of view: which bones the scan holds whole, which it cuts, which it misses.

A cone-beam CT of a standing foot (16 x 16 x 13 cm) leaves the toes, the metatarsal heads and
most of the tibia and fibula outside; a clinical CT may stop above the toes or below the
ankle. A bone whose label reaches a face of the volume is *truncated* there (the face is the
cut plane: a point on it and its outward normal, patient LPS mm); an expected bone without a
label is *absent*; every other bone is *complete*. None of these is an error.
"""

from __future__ import annotations

import numpy as np

from biofoot.imaging.segment.naming import ALL_NAMES

#: A bone is cut by a face when at least this many of its voxels lie on that face.
MIN_CUT_VOXELS = 4
FACE_NAMES = ((("inferior", "superior")), ("anterior", "posterior"), ("right", "left"))


def cut_planes(mask: np.ndarray, affine: np.ndarray) -> list[dict]:
    """The faces of the volume a bone mask reaches.

    Parameters
    ----------
    mask : (planes, rows, cols) bool
        The bone, on the full CT grid.
    affine : (4, 4) float
        Voxel → patient LPS mm.

    Returns
    -------
    list of dict
        One per face reached: ``axis`` (array axis), ``end`` ("first" / "last" index),
        ``voxels`` on the face, ``point_mm`` (the centroid of the bone's face voxels) and
        ``normal`` (unit, outward, patient LPS).
    """
    a = np.asarray(affine, float)
    out = []
    for ax in range(3):
        n = mask.shape[ax]
        for end, i in (("first", 0), ("last", n - 1)):
            face = np.take(mask, i, axis=ax)
            count = int(face.sum())
            if count < MIN_CUT_VOXELS:
                continue
            idx = np.argwhere(face).mean(axis=0)
            ijk = np.insert(idx, ax, i)
            d = a[:3, ax] * (1.0 if end == "last" else -1.0)
            out.append(
                {
                    "axis": ax,
                    "end": end,
                    "voxels": count,
                    "point_mm": [round(float(v), 2) for v in a[:3, :3] @ ijk + a[:3, 3]],
                    "normal": [round(float(v), 4) for v in d / np.linalg.norm(d)],
                }
            )
    return out


def status_of(mask: np.ndarray, affine: np.ndarray) -> tuple[str, list[dict]]:
    """``("complete", [])`` or ``("truncated", cut planes)`` of a present bone."""
    cuts = cut_planes(mask, affine)
    return ("truncated" if cuts else "complete"), cuts


def absent_bones(names, sides) -> list[str]:
    """Expected bones (:data:`.naming.ALL_NAMES` per foot) without a label.

    Parameters
    ----------
    names : iterable of str
        The bone names present (``right_``/``left_`` prefixed for two feet).
    sides : tuple of str
        The feet segmented; two feet → prefixed names.
    """
    have = set(names)
    prefixes = [f"{s}_" for s in sides] if len(sides) > 1 else [""]
    return [p + n for p in prefixes for n in ALL_NAMES if p + n not in have]
