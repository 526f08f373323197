"""Naming helpers: detached fragments and the grouping of phalanges per toe."""

from __future__ import annotations

import numpy as np

from biofoot.imaging.segment.naming import _cut_shaft_pieces, split_fragments, toe_rays
from biofoot.imaging.segment.regions import border_stats


def _rod(a, b, r=2.0, step=0.5):
    """Points (n, 3) mm filling a rod of radius ``r`` from ``a`` to ``b``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    n = d / np.linalg.norm(d)
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    t = np.arange(0.0, np.linalg.norm(d) + 1e-9, step)
    g = np.arange(-r, r + 1e-9, step)
    u, v = np.meshgrid(g, g)
    keep = u**2 + v**2 <= r**2
    disc = u[keep][:, None] * e1 + v[keep][:, None] * e2
    return (a + t[:, None, None] * n + disc[None]).reshape(-1, 3)


def test_toe_rays_follow_curled_toes_not_metatarsal_lines():
    """Five metatarsals along +x, 12 mm apart; toe 2 deviates laterally (hallux-valgus-like
    drift) so its middle and distal phalanges lie nearer the line of metatarsal 3 than of
    metatarsal 2 (toe 3 drifts too, less) — a nearest-axis rule puts them in ray 3, the
    articulation chain in ray 2."""
    ys = {k: -12.0 * (k - 1) for k in range(1, 6)}  # medial (ray 1) at y = 0
    mts = {k: (_rod([0, y, 0], [60, y, 0], r=3.0), np.array([1.0, 0, 0])) for k, y in ys.items()}
    pieces, truth = {}, {}
    pid = 100
    for k, y in ys.items():
        # proximal phalanx starts 1.5 mm beyond the metatarsal head
        drift = {2: -7.0, 3: -4.0}.get(k, 0.0)  # toes 2 and 3 drift laterally (-y)
        p0 = np.array([64.5, y, 0.0])
        p1 = p0 + np.array([20.0, drift * 0.5, 0.0])
        p2 = p1 + np.array([2.5, 0.0, 0.0])
        p3 = p2 + np.array([12.0, drift, 0.0])
        pieces[pid], truth[pid] = _rod(p0, p1, r=2.0), k
        pieces[pid + 1], truth[pid + 1] = _rod(p2, p3, r=1.5), k
        pid += 2
    got = toe_rays(pieces, mts)
    assert got == truth
    # the straight-line rule this replaces gets toe 2's middle phalanx wrong
    c = pieces[103].mean(axis=0)
    across = {k: abs(c[1] - y) for k, y in ys.items()}
    assert min(across, key=across.get) == 3


def test_split_fragments_gives_detached_parts_new_ids():
    lab = np.zeros((20, 20, 20), np.uint8)
    lab[2:10, 2:10, 2:10] = 1  # main body of region 1
    lab[15:17, 15:17, 15:17] = 1  # detached piece of region 1
    lab[2:6, 12:18, 2:6] = 2  # a one-piece region
    out = split_fragments(lab)
    assert (out[2:10, 2:10, 2:10] == 1).all()
    assert (out[15:17, 15:17, 15:17] == 3).all()
    assert (out[lab == 2] == 2).all()
    assert set(np.unique(out)) == {0, 1, 2, 3}
    # diagonal (26-) neighbours stay one part
    lab2 = np.zeros((5, 5, 5), np.uint8)
    lab2[1, 1, 1] = lab2[2, 2, 2] = 4
    assert set(np.unique(split_fragments(lab2))) == {0, 4}
    # the input is not modified
    assert (lab[15:17, 15:17, 15:17] == 1).all()


def test_a_piece_at_the_face_beside_a_metatarsal_is_its_cut_shaft_not_a_toe():
    # a metatarsal (4) running to the block's face at row 0 with a detached piece (7) of
    # shaft between it and the face; a toe (8) beyond a head inside the view; a piece (9) at
    # the face that touches no metatarsal
    lab = np.zeros((20, 30, 20), np.int32)
    lab[8:12, 4:20, 8:12] = 4
    lab[8:12, 0:4, 8:12] = 7
    lab[2:5, 0:3, 2:5] = 9
    lab[8:12, 22:28, 14:18] = 8  # two voxels from the metatarsal: beyond a joint space
    lab[8:12, 20:22, 14:18] = 0
    contacts = lambda: border_stats(lab, np.ones(lab.shape, np.float32))  # noqa: E731
    assert _cut_shaft_pieces(lab, [7, 8, 9], {4}, contacts) == {7}
    assert _cut_shaft_pieces(lab, [7, 8, 9], set(), contacts) == set()
