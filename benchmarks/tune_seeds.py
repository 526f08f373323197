"""Tune seed points of a seed file by the joint evidence on the region borders (on demand).

Run: ``.venv/bin/python benchmarks/tune_seeds.py CT_DIR SEEDS.toml [--bones a,b,...]
[--step 3] [--rounds 1]``; prints the score after every accepted move and the tuned
``[points]`` lines (paste them into the seed file).

The one-seed-per-bone flood (:func:`biofoot.imaging.segment.regions.seeded_flood`) is a race
where a joint space does not show on the CT: the border then falls about halfway between two
seeds, whatever the anatomy. Where the joint does show, a border on it has a high gated
sheetness, a border through a bone's interior a low one. The score of a seed set is, over
the borders between two seeded regions (pass 1 of the flood, no toe markers), the number of
faces weighted by ``min(mean sheetness, 60) / 60`` minus the faces of borders whose mean is
below 20 (a border through bone). Each bone of ``--bones`` in turn, its seed is moved by
``--step`` mm to one of its 26 neighbours while that raises the score, keeping it at least
2 mm inside the filled bone and every region above half its starting volume.

This is how ``cases/vhf_right_seeds.toml`` and ``cases/vhf_left_seeds.toml`` were finished
(docs/segment.md); it is a developer's aid, not part of the segmentation.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import numpy as np

DEFAULT_CT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ct" / "vhf-feet"
#: Mean border sheetness below which a border runs through bone, not along a joint.
THROUGH_BONE = 20.0
#: Mean border sheetness at which a border counts fully as a joint.
FULL_JOINT = 60.0


def foot_block(ct_dir: str, side: str):
    """(filled, gated sheetness, block affine, spacing) of one foot, as the segmenter has them."""
    from biofoot.imaging import read_ct
    from biofoot.imaging.segment.feet import split_feet
    from biofoot.imaging.segment.joints import sheetness
    from biofoot.imaging.segment.masks import BONE_HU, bone_mask, skin_mask

    vol = read_ct(ct_dir)
    foot = next(f for f in split_feet(vol, bone_hu=BONE_HU) if f.side == side)
    hu = np.asarray(vol.hu[foot.box], np.float32)
    affine = np.array(vol.affine, float)
    affine[:3, 3] = vol.index_to_patient([[s.start for s in foot.box]])[0]
    skin = skin_mask(hu, foot.mask)
    _, _, filled = bone_mask(hu, skin, vol.spacing, bone_hu=BONE_HU)
    _, sheet = sheetness(hu, vol.spacing, mask=filled)
    return filled, sheet, affine, tuple(vol.spacing)


def score(filled, sheet, affine, spacing, points: dict) -> tuple[float, np.ndarray]:
    """Border score (module docstring) and region volumes (voxels) of a seed set."""
    from biofoot.imaging.segment.regions import border_stats, seeded_flood
    from biofoot.imaging.segment.seeds import Seed, seed_markers

    seeds = [Seed(n, tuple(p)) for n, p in points.items()]
    hints, _ = seed_markers(filled.shape, affine, spacing, seeds, None, None)
    regions = seeded_flood(filled, sheet, spacing, hints)
    total = 0.0
    for s, c in border_stats(regions, sheet).values():
        m = s / c
        total += c * min(m, FULL_JOINT) / FULL_JOINT - c * (m < THROUGH_BONE)
    return total, np.bincount(regions.ravel(), minlength=int(hints.max()) + 1)[1:]


def main() -> None:
    from scipy import ndimage

    from biofoot.imaging.segment.seeds import read_seeds

    ap = argparse.ArgumentParser()
    ap.add_argument("ct_dir", nargs="?", default=str(DEFAULT_CT))
    ap.add_argument("seeds")
    ap.add_argument("--bones", default="calcaneus,talus,cuboid,navicular")
    ap.add_argument("--step", type=float, default=3.0, help="mm")
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    seeds, side = read_seeds(args.seeds)
    t0 = time.perf_counter()
    filled, sheet, affine, spacing = foot_block(args.ct_dir, side or "right")
    depth = ndimage.distance_transform_edt(filled, sampling=spacing)
    inv = np.linalg.inv(affine)
    pts = {s.name: np.asarray(s.point, float) for s in seeds}
    best, vol0 = score(filled, sheet, affine, spacing, pts)
    print(f"start score {best:.1f} ({time.perf_counter() - t0:.1f} s)")
    moves = [np.array(d, float) for d in itertools.product((-1, 0, 1), repeat=3) if any(d)]
    for r in range(args.rounds):
        for name in args.bones.split(","):
            better = True
            while better:
                better = False
                for d in moves:
                    q = pts[name] + args.step * d
                    ijk = np.rint(q @ inv[:3, :3].T + inv[:3, 3]).astype(int)
                    if np.any(ijk < 0) or np.any(ijk >= filled.shape) or depth[tuple(ijk)] < 2:
                        continue
                    trial = {**pts, name: q}
                    s, vol = score(filled, sheet, affine, spacing, trial)
                    if s > best and np.all(vol >= 0.5 * vol0):
                        best, pts, better = s, trial, True
                        print(f"round {r} {name:24s} -> {np.round(q, 1)} score {s:.1f}")
    print(f"tuned in {time.perf_counter() - t0:.1f} s; [points]:")
    for name, p in pts.items():
        print(f"{name} = [{p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}]")


if __name__ == "__main__":
    main()
