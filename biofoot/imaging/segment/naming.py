"""Anatomical names for bone regions, from position and size in a foot frame.

1. **Leg bones**: of the regions reaching within :data:`LEG_TOP_MM` of the most superior bone
   (patient +z), the largest is the tibia and the next one beside it the fibula.
2. **Foot frame** from the other bones: ``forward`` = their principal axis, pointing away
   from the tibia (toes are farther from the ankle than the heel); ``up`` = the direction to
   the tibia, orthogonal to it. The fibula is lateral, so for a right foot it lies along
   ``forward x up`` (LPS, right-handed) — that tells the side of a lone foot.
3. **Assignment**: region centroids in the frame (origin and length scale from the tarsals and
   metatarsals) are matched to a template (:data:`TEMPLATE`, the biofoot phantom's anatomy)
   by minimum cost (Hungarian), cost = squared normalised distance + squared log volume
   ratio; a region may stay unnamed at cost :data:`UNNAMED_COST`.
4. **Leftovers**: unnamed regions distal to the metatarsal bases are phalanges, grouped by ray
   into ``phalanges_1..5`` along the chains of articulations (:func:`toe_rays`); other unnamed
   pieces merge into the named bone they share the longest border with.

Before all this, every region is split into its connected parts: a part detached from its
region's main body (a piece of a toe flooded from a metatarsal, a fragment near a joint) is
named on its own as a leftover instead of making its bone two pieces.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.optimize import linear_sum_assignment

from biofoot.anatomy import BONE_NAMES, LEG_BONES, PHALANX_GROUPS
from biofoot.errors import InputError
from biofoot.imaging.segment.regions import border_stats

log = logging.getLogger(__name__)

#: Every name the segmentation can give, in label order (phalanges by ray after the bones).
ALL_NAMES = (*BONE_NAMES, *PHALANX_GROUPS)
#: A distal leftover smaller than this is no phalanx piece of its own (mm^3): it joins the bone
#: it touches (a phalanx too) or is dropped — specks a toe marker leaves after the surface peel.
MIN_TOE_PIECE_MM3 = 30.0
#: Leg-bone candidates reach within this distance of the top of the skeleton (mm).
LEG_TOP_MM = 25.0
#: Smallest leg bone (mm^3).
MIN_LEG_MM3 = 1500.0
#: Tibia and fibula centroids are at least this far apart across the leg (mm).
MIN_LEG_APART_MM = 10.0
#: Template of the foot bones: centroid (forward, medial, up) in units of the frame length,
#: and volume in units of length^3. Measured on the truth of ``make_phantom()`` by
#: ``foot_frame`` + ``_normalised`` below (origin/length from these 12 bones).
TEMPLATE = {
    "calcaneus": ((-0.467, 0.027, -0.129), 0.01238),
    "talus": ((-0.343, 0.029, 0.102), 0.00480),
    "navicular": ((-0.137, 0.076, 0.096), 0.00133),
    "cuboid": ((-0.186, -0.082, -0.056), 0.00126),
    "medial_cuneiform": ((-0.025, 0.137, 0.060), 0.00082),
    "intermediate_cuneiform": ((-0.031, 0.048, 0.086), 0.00038),
    "lateral_cuneiform": ((-0.072, -0.025, 0.039), 0.00043),
    "metatarsal_1": ((0.268, 0.153, 0.018), 0.00323),
    "metatarsal_2": ((0.277, 0.050, 0.026), 0.00157),
    "metatarsal_3": ((0.225, -0.042, 0.001), 0.00136),
    "metatarsal_4": ((0.117, -0.111, -0.054), 0.00119),
    "metatarsal_5": ((0.068, -0.177, -0.100), 0.00127),
}
#: Position tolerance of the template (frame lengths) and of log volume.
SIGMA_POS = 0.06
SIGMA_LOGV = 0.8
#: Cost of leaving a region unnamed.
UNNAMED_COST = 25.0
#: Share of a metatarsal's points (the most distal along its axis) whose mean is its tip, the
#: centre of the head's articular end that a proximal phalanx meets end-on.
TIP_FRACTION = 0.02


def split_fragments(labels: np.ndarray) -> np.ndarray:
    """Regions (same shape, int32) with every detached part of a region made a new region.

    The largest 26-connected part of each region keeps its id; the other parts get new ids
    above the largest one.
    """
    from scipy import ndimage

    out = np.asarray(labels).astype(np.int32, copy=True)
    nxt = int(out.max()) + 1
    objs = ndimage.find_objects(out)
    for k, sl in enumerate(objs, start=1):
        if sl is None:
            continue
        cc, n = ndimage.label(out[sl] == k, np.ones((3, 3, 3), bool))
        if n < 2:
            continue
        sizes = np.bincount(cc.ravel())[1:]
        keep = int(np.argmax(sizes)) + 1
        view = out[sl]
        for j in range(1, n + 1):
            if j != keep:
                view[cc == j] = nxt
                nxt += 1
    return out


def region_features(labels: np.ndarray, affine: np.ndarray, spacing) -> dict[int, dict]:
    """Volume (mm^3), centroid (3,) mm, voxel sample (k, 3) mm and top z (mm) per region."""
    idx = np.argwhere(labels > 0)
    lab = labels[tuple(idx.T)]
    xyz = idx @ np.asarray(affine)[:3, :3].T + np.asarray(affine)[:3, 3]
    voxel = float(np.prod(spacing))
    order = np.argsort(lab, kind="stable")
    lab, xyz = lab[order], xyz[order]
    cuts = np.flatnonzero(np.diff(lab)) + 1
    out = {}
    for pts, k in zip(np.split(xyz, cuts), lab[np.r_[0, cuts]], strict=True):
        step = max(1, len(pts) // 4000)
        out[int(k)] = {
            "volume": len(pts) * voxel,
            "centroid": pts.mean(axis=0),
            "points": pts[::step],
            "top": float(pts[:, 2].max()),
        }
    return out


def leg_bones(feat: dict[int, dict]) -> tuple[int | None, int | None]:
    """Region ids of the tibia and fibula (None when absent)."""
    top = max(f["top"] for f in feat.values())
    cand = [
        k for k, f in feat.items() if f["top"] >= top - LEG_TOP_MM and f["volume"] >= MIN_LEG_MM3
    ]
    cand.sort(key=lambda k: -feat[k]["volume"])
    if not cand:
        return None, None
    tib = cand[0]
    for k in cand[1:]:
        d = feat[k]["centroid"][:2] - feat[tib]["centroid"][:2]
        if np.hypot(*d) >= MIN_LEG_APART_MM:
            return tib, k
    return tib, None


def foot_frame(points: np.ndarray, tibia_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit ``forward`` and ``up`` (3,) of the foot from its bone points (n, 3) mm."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    fwd = vt[0]
    to_tib = tibia_c - c
    if np.dot(to_tib, fwd) > 0:
        fwd = -fwd
    up = to_tib - np.dot(to_tib, fwd) * fwd
    return fwd, up / np.linalg.norm(up)


def _normalised(points: np.ndarray, fwd, med, up):
    """Frame origin (3,) and length (mm) from bone points (n, 3): centroid, 2–98 % extent."""
    c = points.mean(axis=0)
    s = (points - c) @ fwd
    return c, float(np.percentile(s, 98) - np.percentile(s, 2))


def _assign(feat, ids, basis, origin, length):
    if not ids:
        return {}
    names = list(TEMPLATE)
    tpos = np.array([TEMPLATE[n][0] for n in names])
    tvol = np.array([TEMPLATE[n][1] for n in names])
    q = np.array([(feat[k]["centroid"] - origin) @ basis.T / length for k in ids])
    v = np.array([feat[k]["volume"] / length**3 for k in ids])
    d2 = ((q[:, None, :] - tpos[None]) ** 2).sum(-1) / SIGMA_POS**2
    lv = (np.log(v[:, None] / tvol[None]) / SIGMA_LOGV) ** 2
    cost = np.hstack([d2 + lv, np.full((len(ids), len(ids)), UNNAMED_COST)])
    rows, cols = linear_sum_assignment(cost)
    return {ids[r]: names[c] for r, c in zip(rows, cols, strict=True) if c < len(names)}


def name_regions(
    labels: np.ndarray,
    affine: np.ndarray,
    spacing,
    *,
    side: str | None = None,
    forced: dict[int, str] | None = None,
) -> tuple[np.ndarray, dict[int, str], str]:
    """Name bone regions and renumber them in :data:`ALL_NAMES` order.

    Parameters
    ----------
    labels : (planes, rows, cols) int
        Regions 1..n.
    affine : (4, 4) float
        Voxel → patient LPS mm.
    spacing : (3,) float
    side : {"right", "left"}, optional
        Known side (from a two-foot split); otherwise decided from the fibula.
    forced : dict, optional
        region -> name given by the user (seed points); kept as they are.

    Returns
    -------
    labels : (planes, rows, cols) uint8
        Label ``ALL_NAMES.index(name) + 1`` per named bone, 0 elsewhere.
    names : dict
        label -> name, for the labels present.
    side : str
    """
    labels = split_fragments(labels)
    feat = region_features(labels, affine, spacing)
    if not feat:
        raise InputError("no bone regions to name")
    forced = dict(forced or {})
    tib, fib = leg_bones(feat)
    named: dict[int, str] = {}
    for k, n in forced.items():
        if n in LEG_BONES:
            named[k] = n
    inv = {n: k for k, n in named.items()}
    tib = inv.get("tibia", tib)
    fib = inv.get("fibula", fib) if fib not in forced else inv.get("fibula")
    if tib is not None:
        named.setdefault(tib, "tibia")
    if fib is not None and fib != tib:
        named.setdefault(fib, "fibula")
    rest = [k for k in feat if k not in named]
    if tib is None or not rest:
        raise InputError("no tibia and foot bones found: is this a foot CT?")
    pts = np.vstack([feat[k]["points"] for k in rest])
    fwd, up = foot_frame(pts, feat[tib]["centroid"])
    lat_if_right = np.cross(fwd, up)
    if side is None:
        if fib is None:
            raise InputError("cannot tell the side of a lone foot without a fibula")
        d = feat[fib]["centroid"] - feat[tib]["centroid"]
        side = "right" if np.dot(d, lat_if_right) > 0 else "left"
    med = -lat_if_right if side == "right" else lat_if_right
    basis = np.vstack([fwd, med, up])
    origin, length = _normalised(pts, fwd, med, up)
    auto = [k for k in rest if k not in forced]
    fixed = {k: n for k, n in forced.items() if n not in LEG_BONES}
    for _ in range(2):  # re-estimate the frame from the bones named in the first pass
        got = _assign(feat, auto, basis, origin, length)
        got = {k: n for k, n in got.items() if n not in fixed.values()}
        core = [k for k in (*got, *fixed)]
        if core:
            origin, length = _normalised(np.vstack([feat[k]["points"] for k in core]), fwd, med, up)
    named.update(fixed)
    named.update(got)
    out = _leftovers(labels, feat, named, basis)
    lut = np.zeros(int(labels.max()) + 1, np.uint8)
    dropped = [k for k in feat if k not in out]
    if dropped:
        log.info(
            "%d detached fragments touching no bone dropped (%.0f mm^3)",
            len(dropped),
            sum(feat[k]["volume"] for k in dropped),
        )
    for k, n in out.items():
        lut[k] = ALL_NAMES.index(n) + 1
    final = lut[labels]
    present = sorted(set(out.values()), key=ALL_NAMES.index)
    names = {ALL_NAMES.index(n) + 1: n for n in present}
    log.info("named %d bones (%s foot): %s", len(names), side, ", ".join(present))
    return final, names, side


def toe_rays(pieces: dict[int, np.ndarray], mts: dict[int, tuple]) -> dict[int, int]:
    """Ray (1..5) of each phalanx piece, following the chains of articulations.

    A graph whose nodes are the metatarsal tips (mean of the distal :data:`TIP_FRACTION` of
    each metatarsal's points along its axis) and the pieces, with edges weighted by the gap
    (mm): tip to the nearest point of a piece, piece to piece between their point sets. Each
    piece joins the ray of the tip nearest to it along the graph (shortest path, summed gaps).
    So a proximal phalanx joins the metatarsal it meets end-on (a phalanx lying beside the
    neighbouring head is as close to that head's surface, but not to its tip), the middle and
    distal ones the phalanx before them — robust to curled or deviated toes, where a straight
    line along the metatarsal misses them, and to a toe touching its neighbour's tip (a detour
    costs the gaps of the whole chain).

    Parameters
    ----------
    pieces : dict
        piece id -> (n, 3) points (mm).
    mts : dict
        ray -> ((m, 3) points of the metatarsal (mm), (3,) unit axis pointing distally).

    Returns
    -------
    dict
        piece id -> ray.
    """
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    if not pieces or not mts:
        return {}
    rays = list(mts)
    tips = []
    for ray in rays:
        p, a = mts[ray]
        s = (p - p.mean(axis=0)) @ a
        tips.append(p[s >= np.quantile(s, 1.0 - TIP_FRACTION)].mean(axis=0, keepdims=True))
    ids = list(pieces)
    sets = tips + [pieces[k] for k in ids]
    trees = [cKDTree(q) for q in sets]
    n, r = len(sets), len(rays)
    w = np.zeros((n, n))
    for i in range(n):
        for j in range(max(i + 1, r), n):  # no head-to-head edges
            w[i, j] = w[j, i] = max(float(trees[j].query(sets[i])[0].min()), 1e-3)
    _, _, src = dijkstra(w, indices=np.arange(r), min_only=True, return_predecessors=True)
    return {k: rays[int(src[r + i])] for i, k in enumerate(ids)}


def _cut_shaft_pieces(labels, ids, metatarsals, contacts) -> set:
    """The pieces of ``ids`` that reach a face of the block and touch a metatarsal.

    In a view that cuts the metatarsals (a cone-beam CT: heads and toes out of view) such a
    piece is the end of a shaft the flood left detached at the face, not a toe; it is merged
    into its neighbour like any other unnamed piece. (A toe the view cuts right beyond its
    metatarsal head would be merged too: the issue's cone-beam views hold no toes.)
    ``contacts()`` gives the shared borders of ``labels`` (:func:`.regions.border_stats`).
    """
    lab = np.asarray(labels)
    on_face = set()
    for ax in range(3):
        for end in (0, lab.shape[ax] - 1):
            on_face |= {int(v) for v in np.unique(np.take(lab, end, axis=ax))}
    want = {k for k in ids if k in on_face}
    if not want or not metatarsals:
        return set()
    return {
        k
        for a, b in contacts()
        for k, other in ((a, b), (b, a))
        if k in want and other in metatarsals
    }


def _leftovers(labels, feat, named, basis) -> dict[int, str]:
    """Phalanges by ray, and other unnamed pieces merged into their best named neighbour."""
    out = dict(named)
    fwd = basis[0]
    stats: dict = {}

    def contacts():  # the shared borders of the regions, computed once when first needed
        if not stats:
            stats.update(border_stats(labels, np.ones(labels.shape, np.float32)))
        return stats

    mts = {n: k for k, n in named.items() if n.startswith("metatarsal_")}
    left = [k for k in feat if k not in named]
    if mts and left:
        base = np.mean([feat[k]["centroid"] @ fwd for k in mts.values()])
        axes = {}
        for n, k in mts.items():
            p = feat[k]["points"]
            _, _, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
            axes[int(n.split("_")[1])] = (p, vt[0] if vt[0] @ fwd > 0 else -vt[0])
        cut = _cut_shaft_pieces(labels, left, set(mts.values()), contacts)
        toes = {
            k: feat[k]["points"]
            for k in left
            if feat[k]["centroid"] @ fwd > base
            and feat[k]["volume"] >= MIN_TOE_PIECE_MM3
            and k not in cut
        }
        for k, ray in toe_rays(toes, axes).items():
            out[k] = f"phalanges_{ray}"
    rest = [k for k in feat if k not in out]
    if rest:
        for k in sorted(rest, key=lambda k: -feat[k]["volume"]):
            best, share = None, 0
            for (a, b), (_, c) in contacts().items():
                other = b if a == k else a if b == k else None
                if other is not None and other in out and c > share:
                    best, share = other, c
            small = feat[k]["volume"] < MIN_TOE_PIECE_MM3
            if best is not None and (small or not out[best].startswith("phalanges")):
                out[k] = out[best]
    return out
