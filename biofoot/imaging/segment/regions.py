"""Individual bones from the filled bone mask: joint-aware markers, watershed, merging.

1. **Markers**: the filled bone minus the joint sheets (sheetness above ``joint``) is eroded
   at decreasing depths (:data:`MARKER_DEPTHS_MM`); a piece found at a smaller depth that
   holds no deeper marker becomes a new marker (the h-maxima of the depth map), so large
   bones get one robust marker and small ones still get theirs.
2. **Watershed** of the sheetness inside the filled bone: region borders run along the joint
   sheets.
3. **Merging** by boundary evidence on the region adjacency graph: neighbours whose shared
   border has a mean sheetness below ``merge`` (no joint between them) are merged, weakest
   border first; pieces smaller than :data:`MIN_REGION_MM3` merge into their best neighbour.
"""

from __future__ import annotations

import heapq

import numpy as np
from scipy import ndimage

#: Sheetness above which a voxel is joint space, not bone interior (HU, see joints.py).
JOINT_SHEET = 35.0
#: Mean border sheetness below which two neighbouring regions are one bone (HU).
MERGE_SHEET = 30.0
#: Erosion depths for the markers, deepest first (mm).
MARKER_DEPTHS_MM = (4.0, 3.0, 2.5, 2.0, 1.5)
#: Smallest marker kept (voxels).
MIN_MARKER_VOX = 8
#: Regions smaller than this merge into a neighbour when they have one (mm^3).
MIN_REGION_MM3 = 300.0

_KEY = np.int64(1 << 20)


def markers(
    filled: np.ndarray,
    sheet: np.ndarray,
    spacing,
    *,
    joint: float = JOINT_SHEET,
    depths_mm=MARKER_DEPTHS_MM,
) -> np.ndarray:
    """Marker labels (planes, rows, cols) int32, 0 = none; see the module docstring."""
    core = filled & (sheet < joint)
    depth = ndimage.distance_transform_edt(core, sampling=spacing)
    out = np.zeros(filled.shape, np.int32)
    n = 0
    for r in depths_mm:
        lab, m = ndimage.label(depth > r)
        if m == 0:
            continue
        has = np.zeros(m + 1, bool)
        has[np.unique(lab[out > 0])] = True
        sizes = np.bincount(lab.ravel(), minlength=m + 1)
        new = np.flatnonzero(~has & (sizes >= MIN_MARKER_VOX))
        new = new[new > 0]
        lut = np.zeros(m + 1, np.int32)
        lut[new] = np.arange(n + 1, n + 1 + new.size, dtype=np.int32)
        add = lut[lab]
        out = np.where(add > 0, add, out)
        n += new.size
    return out


def border_stats(labels: np.ndarray, value: np.ndarray) -> dict[tuple[int, int], tuple]:
    """Shared borders of a label map: ``{(a, b): (sum of value, face count)}``, a < b.

    The value of a face between two voxels is the larger of the two voxel values; ``value``
    may be a list of three arrays, one per face direction (axis 0, 1, 2).
    """
    keys, vals = [], []
    for ax in range(3):
        a = np.moveaxis(labels, ax, 0)
        v = np.moveaxis(value[ax] if isinstance(value, list | tuple) else value, ax, 0)
        x, y = a[:-1], a[1:]
        m = (x != y) & (x > 0) & (y > 0)
        p = np.minimum(x[m], y[m]).astype(np.int64)
        q = np.maximum(x[m], y[m]).astype(np.int64)
        keys.append(p * _KEY + q)
        vals.append(np.maximum(v[:-1][m], v[1:][m]))
    k = np.concatenate(keys)
    w = np.concatenate(vals).astype(float)
    u, inv = np.unique(k, return_inverse=True)
    s = np.bincount(inv, w)
    c = np.bincount(inv)
    return {
        (int(a // _KEY), int(a % _KEY)): (float(si), int(ci))
        for a, si, ci in zip(u, s, c, strict=True)
    }


def merge_regions(
    labels: np.ndarray,
    sheet: np.ndarray,
    voxel_mm3: float,
    *,
    merge: float = MERGE_SHEET,
    min_region_mm3: float = MIN_REGION_MM3,
    keep_apart: dict[int, int] | None = None,
) -> np.ndarray:
    """Greedy region-adjacency merging by border sheetness (see the module docstring).

    Parameters
    ----------
    labels : (planes, rows, cols) int
        Over-segmented regions, 0 = background.
    sheet : (planes, rows, cols) float
        Sheetness.
    voxel_mm3 : float
    merge : float
        Border mean sheetness below which neighbours merge.
    min_region_mm3 : float
        Smaller regions merge into the neighbour with the weakest border.
    keep_apart : dict, optional
        region -> group id; two regions with different group ids never merge (user seeds).

    Returns
    -------
    (planes, rows, cols) int32
        Merged labels, renumbered 1..n.
    """
    stats = border_stats(labels, sheet)
    n = int(labels.max())
    sizes = np.bincount(labels.ravel(), minlength=n + 1).astype(float) * voxel_mm3
    group = dict(keep_apart or {})
    parent = np.arange(n + 1)
    adj: dict[int, dict[int, list]] = {}
    for (a, b), (s, c) in stats.items():
        e = [s, c]
        adj.setdefault(a, {})[b] = e
        adj.setdefault(b, {})[a] = e

    def score(a: int, b: int) -> float:
        ga, gb = group.get(a), group.get(b)
        if ga is not None and gb is not None and ga != gb:
            return np.inf
        s, c = adj[a][b]
        m = s / c
        if min(sizes[a], sizes[b]) < min_region_mm3:
            m = -1.0 / c  # tiny piece: merge, into the neighbour it shares most with
        return m

    heap = [(score(a, b), a, b) for (a, b) in stats]
    heapq.heapify(heap)
    while heap:
        m, a, b = heapq.heappop(heap)
        if parent[a] != a or parent[b] != b or b not in adj.get(a, {}):
            continue
        if score(a, b) != m:
            continue
        if m >= merge:
            break
        if sizes[b] > sizes[a]:
            a, b = b, a
        parent[b] = a
        sizes[a] += sizes[b]
        if group.get(b) is not None:
            group[a] = group[b]
        for nb, e in adj.pop(b).items():
            if nb == a:
                continue
            del adj[nb][b]
            if nb in adj[a]:
                adj[a][nb][0] += e[0]
                adj[a][nb][1] += e[1]
            else:
                adj[a][nb] = e
                adj[nb][a] = e
        adj[a].pop(b, None)
        for nb in adj[a]:
            heapq.heappush(heap, (score(a, nb), a, nb))
    # resolve parents (union-find with full path compression)
    for i in range(n + 1):
        r = i
        while parent[r] != r:
            r = parent[r]
        parent[i] = r
    roots = np.unique(parent[1:])
    lut = np.zeros(n + 1, np.int32)
    lut[roots] = np.arange(1, roots.size + 1, dtype=np.int32)
    lut = lut[parent]
    lut[0] = 0
    return lut[labels]


def separate(
    filled: np.ndarray,
    sheet: np.ndarray,
    spacing,
    *,
    seeds: np.ndarray | None = None,
    joint: float = JOINT_SHEET,
    merge: float = MERGE_SHEET,
    core: np.ndarray | None = None,
    min_region_mm3: float = MIN_REGION_MM3,
) -> np.ndarray:
    """Individual bone regions of a filled bone mask.

    Parameters
    ----------
    filled : (planes, rows, cols) bool
    sheet : (planes, rows, cols) float, or a (raw, gated) pair of them
        Sheetness (:func:`biofoot.imaging.segment.joints.sheetness`): the raw one makes the
        markers and the watershed relief, the two-sided gated one decides the merging.
    spacing : (3,) float
        mm.
    seeds : (planes, rows, cols) int, optional
        Hint markers (user seed balls or an external label map), label k > 0 per bone; each
        is one marker, automatic markers overlapping it are dropped, and regions of different
        hints never merge.
    core : (planes, rows, cols) bool, optional
        Conservative bone mask the markers are taken from (default ``filled``).
    min_region_mm3 : float
        Size prior: smaller regions merge into their best neighbour.

    Returns
    -------
    (planes, rows, cols) int32
        Regions 1..n (0 = no bone).
    """
    from skimage.segmentation import watershed

    raw, gated = sheet if isinstance(sheet, tuple) else (sheet, sheet)
    mk = markers(filled if core is None else core & filled, raw, spacing, joint=joint)
    keep_apart = None
    if seeds is not None and seeds.any():
        hit = np.unique(mk[seeds > 0])
        mk[np.isin(mk, hit[hit > 0])] = 0
        base = int(mk.max())
        mk = np.where(seeds > 0, base + seeds.astype(np.int32), mk)
        keep_apart = {base + int(k): int(k) for k in np.unique(seeds) if k > 0}
    ws = watershed(raw, mk, mask=filled)
    voxel = float(np.prod(spacing))
    return merge_regions(
        ws, gated, voxel, merge=merge, keep_apart=keep_apart, min_region_mm3=min_region_mm3
    )


#: Soft-tissue CT number the cortical edge is taken halfway to (HU).
SOFT_HU = 40.0
#: Where between soft tissue and the cortical peak the edge lies: 0.5 is the half maximum;
#: 0.55 makes the phantom's voxel volumes unbiased (its edge is box- and PSF-blurred).
EDGE_FRACTION = 0.55
#: Neighbourhood in which the local cortical peak is found (mm).
PEAK_MM = 2.0
#: Voxel layers peeled from each region's outside at most (1 mm voxels: the partial-volume
#: rim of a low threshold plus the closing).
PEEL_LAYERS = 2


def refine_surface(regions: np.ndarray, hu: np.ndarray, spacing, *, bone_hu: float) -> np.ndarray:
    """Put each region's surface at the half-maximum edge of its cortex.

    Up to :data:`PEEL_LAYERS` times, the voxels on a region's outside (a 6-neighbour is
    background or another region) are removed when their HU is below half way between soft
    tissue and the local cortical peak (maximum within :data:`PEAK_MM`) — the usual
    half-maximum edge of a thin cortex. Peeling stops at the cortex, so the low-HU
    cancellous interior under it is never exposed; it removes the partial-volume rim the
    low threshold and the closing add, and the joint-space voxels between two bones.

    Returns
    -------
    (planes, rows, cols) int32
        Refined regions, each reduced to its largest connected piece.
    """
    sp = np.asarray(spacing, float)
    size = tuple(int(2 * np.ceil(PEAK_MM / s) + 1) for s in sp)
    peak = ndimage.maximum_filter(hu, size=size)
    weak = hu < np.maximum(SOFT_HU + EDGE_FRACTION * (peak - SOFT_HU), bone_hu)
    out = regions.astype(np.int32)
    for _ in range(PEEL_LAYERS):
        border = np.zeros(out.shape, bool)
        for ax in range(3):
            d = np.diff(out, axis=ax) != 0
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            lo[ax] = slice(None, -1)
            hi[ax] = slice(1, None)
            border[tuple(lo)] |= d
            border[tuple(hi)] |= d
        out = np.where(border & weak & (out > 0), 0, out)
    # keep the largest piece of every region
    lab, n = ndimage.label(out > 0, structure=np.ones((3, 3, 3), bool))
    if n == 0:
        return out
    pair = out.astype(np.int64) * (n + 1) + lab
    u, c = np.unique(pair[out > 0], return_counts=True)
    reg, piece = u // (n + 1), u % (n + 1)
    best = {}
    for r, p, cnt in zip(reg, piece, c, strict=True):
        if cnt > best.get(r, (0, 0))[1]:
            best[r] = (p, cnt)
    keep_piece = np.zeros(n + 1, bool)
    keep_piece[[p for p, _ in best.values()]] = True
    return np.where(keep_piece[lab], out, 0).astype(np.int32)


#: With seed points for the metatarsals, automatic markers farther than this beyond the seed of
#: their ray (the metatarsal seed nearest across heel → metatarsals) along that direction are
#: kept as phalanx markers (mm): a metatarsal seed sits mid-shaft, ~30–40 mm from its head.
PHALANX_BEYOND_MM = 50.0


def seeded_flood(
    filled: np.ndarray,
    sheet: np.ndarray,
    spacing,
    seeds: np.ndarray,
    *,
    extra: np.ndarray | None = None,
) -> np.ndarray:
    """Seed-controlled watershed: every seed grows its own region, no automatic merging.

    The automatic markers of :func:`separate` cut thin bones at their medullary canal (a
    dark 2–4 mm tube reads as a joint sheet at 1 mm), and merging cannot repair it when the
    canal border is as strong as a tight joint. With one seed per bone the seeds are the
    only markers: the flood of the (gated) sheetness crosses a canal inside a bone long
    before a neighbour's flood crosses the joint, so each bone is reached from its own seed.

    Parameters
    ----------
    filled : (planes, rows, cols) bool
    sheet : (planes, rows, cols) float
        Gated sheetness (the relief).
    spacing : (3,) float
    seeds : (planes, rows, cols) int
        Seed marker id per voxel (0 = none).
    extra : (planes, rows, cols) int, optional
        Further markers (e.g. phalanges) where no seed is; they get ids above the seeds'.

    Returns
    -------
    (planes, rows, cols) int32
        Region id = seed id (extra markers: ``seeds.max() + their id``); 0 = not reached.
    """
    from skimage.segmentation import watershed

    mk = np.asarray(seeds, np.int32).copy()
    if extra is not None:
        base = int(mk.max())
        mk = np.where((mk == 0) & (extra > 0), base + extra.astype(np.int32), mk)
    return watershed(sheet, mk, mask=filled).astype(np.int32)


def phalanx_markers(
    core: np.ndarray, sheet: np.ndarray, spacing, affine, seed_points: dict
) -> np.ndarray | None:
    """Automatic markers (:func:`markers`) distal to the metatarsal seeds, for the toes.

    ``seed_points`` maps bone name -> (3,) patient mm; needs metatarsal seeds and a
    calcaneus or talus seed (else None). Kept: markers whose centroid lies more than
    :data:`PHALANX_BEYOND_MM` beyond the seed of their ray along heel → metatarsals.
    """
    mts = [np.asarray(p, float) for n, p in seed_points.items() if n.startswith("metatarsal_")]
    heel = [np.asarray(seed_points[n], float) for n in ("calcaneus", "talus") if n in seed_points]
    if not mts or not heel:
        return None
    mt = np.mean(mts, axis=0)
    fwd = mt - heel[0]
    fwd /= np.linalg.norm(fwd)
    am = markers(core, sheet, spacing)
    n = int(am.max())
    if n == 0:
        return None
    com = np.array(ndimage.center_of_mass(am > 0, am, range(1, n + 1)))
    aff = np.asarray(affine, float)
    xyz = com @ aff[:3, :3].T + aff[:3, 3]
    mtp = np.array(mts)
    r = xyz[:, None, :] - mtp[None]  # (markers, rays, 3)
    along = r @ fwd
    across = np.linalg.norm(r - along[..., None] * fwd, axis=2)
    ray = across.argmin(axis=1)
    keep = np.flatnonzero(along[np.arange(n), ray] > PHALANX_BEYOND_MM) + 1
    if keep.size == 0:
        return None
    lut = np.zeros(n + 1, np.int32)
    lut[keep] = np.arange(1, keep.size + 1, dtype=np.int32)
    return lut[am]
