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


def sharpened(hu: np.ndarray, deblur_mm: float, spacing) -> np.ndarray:
    """``2 hu - G(hu)``, the first-order inverse of a Gaussian of ``deblur_mm`` (mm); ``hu`` as
    it is for 0."""
    if deblur_mm <= 0:
        return hu
    hu = np.asarray(hu, np.float32)
    sigma = deblur_mm / np.asarray(spacing, float)
    return 2.0 * hu - ndimage.gaussian_filter(hu, sigma, mode="nearest")


def refine_surface(
    regions: np.ndarray,
    hu: np.ndarray,
    spacing,
    *,
    bone_hu: float,
    deblur_mm: float = 0.0,
) -> np.ndarray:
    """Put each region's surface at the half-maximum edge of its cortex.

    Up to :data:`PEEL_LAYERS` times, the voxels on a region's outside (a 6-neighbour is
    background or another region) are removed when their HU is below half way between soft
    tissue and the local cortical peak (maximum within :data:`PEAK_MM`) — the usual
    half-maximum edge of a thin cortex. Peeling stops at the cortex, so the low-HU
    cancellous interior under it is never exposed; it removes the partial-volume rim the
    low threshold and the closing add, and the joint-space voxels between two bones.

    A CT blurrier than the one the levels were set on (``deblur_mm`` > 0: the extra Gaussian
    sigma, from :func:`.calibrate.edge_sigma_mm`) is first sharpened by it for this decision
    only, ``2 hu - G(hu)`` (the first-order inverse of the Gaussian): blur lowers a thin
    cortex's peak and raises the tissue just outside it, so the blurred edge level falls
    under the voxel a sharp CT peels, and every surface grew by a voxel (docs/segment.md).

    Returns
    -------
    (planes, rows, cols) int32
        Refined regions, each reduced to its largest connected piece.
    """
    sp = np.asarray(spacing, float)
    hu = sharpened(hu, deblur_mm, sp)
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


def fill_region_holes(regions: np.ndarray, skin: np.ndarray, *, rounds: int = 4) -> np.ndarray:
    """Each region takes the unlabelled voxels it alone encloses.

    Where blur lowers a thin cortex under the bone threshold (a resampled, rotated or
    denoised CT) the shell opens, and the union of the slice-wise hole fillings of
    :func:`.masks.bone_mask` leaves box-shaped parts of the cancellous interior out of the
    bone mask (the calcaneus of the VHF resampled to 0.6 mm: 77 % of it in the mask). Filled
    region by region (3-D, then slice-wise along the three axes, repeated to a fixed point or
    ``rounds`` times), a bone closes on itself where the mask did not; a voxel enclosed by two
    bones (a joint space) is enclosed by neither alone and stays out. Largest regions first; a
    voxel already taken stays with its region.

    Parameters
    ----------
    regions : (planes, rows, cols) int
        Region ids, 0 = none.
    skin : (planes, rows, cols) bool
        Voxels a region may take.
    rounds : int
        Most repetitions of the 3-D + slice-wise filling per region.

    Returns
    -------
    (planes, rows, cols) int32
    """
    from biofoot.imaging.segment.masks import fill_closed, fill_slices

    out = np.asarray(regions, np.int32).copy()
    boxes = ndimage.find_objects(out)
    sizes = [0 if b is None else int(np.prod([x.stop - x.start for x in b])) for b in boxes]
    for i in np.argsort(sizes, kind="stable")[::-1]:
        b = boxes[i]
        if b is None:
            continue
        box = tuple(slice(max(x.start - 2, 0), x.stop + 2) for x in b)
        sub = out[box]
        own = sub == i + 1
        grown = own
        for _ in range(rounds):
            again = fill_slices(fill_closed(grown))
            if np.array_equal(again, grown):
                break
            grown = again
        sub[grown & (sub == 0) & skin[box]] = i + 1
    return out


#: A metatarsal's head is looked for at least this far beyond its base (mm, along heel →
#: metatarsals): past the base's own thickness, whatever the seed's place on the bone.
HEAD_BEYOND_BASE_MM = 25.0
#: A metatarsal's base is the thickest part of this proximal stretch of its ray (mm).
BASE_WINDOW_MM = 20.0
#: Bin width of a ray's thickness profile along heel → metatarsals (mm).
PROFILE_BIN_MM = 5.0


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


def ray_heads(first: np.ndarray, spacing, affine, rays: dict, fwd) -> dict:
    """Head of each metatarsal ray of a seeded flood: where its toe pieces begin.

    A metatarsal's seeded flood (``first``, no toe markers) runs on through its toe. Along the
    heel → metatarsals direction ``fwd`` its thickness (the depth of the region, distance
    transform) is large at the base, small along the shaft, large again at the head (the
    thickest part of the ray distal of the base: a head is wider than the phalanx bases) and
    small along the toe. The head is the deepest voxel at least :data:`HEAD_BEYOND_BASE_MM`
    beyond the base (the thickest :data:`PROFILE_BIN_MM` bin of the ray's proximal
    :data:`BASE_WINDOW_MM`).

    Parameters
    ----------
    first : (planes, rows, cols) int
        Seeded flood, one region per seed id.
    spacing : (3,) float
        mm.
    affine : (4, 4) float
        Voxel → patient mm.
    rays : dict
        metatarsal name -> region id in ``first``.
    fwd : (3,) float
        Unit heel → metatarsals direction (patient mm axes).

    Returns
    -------
    dict
        name -> (t_head, r_head, centre, t_end): the head centre's coordinate along ``fwd``
        (mm, patient origin), its depth (mm), its (3,) position (patient mm) and the ray's
        distal end along ``fwd`` (mm); the joint with the toe lies near ``t_head + r_head``.
        Rays with no voxel that far beyond the base are left out.
    """
    return _heads(_ray_regions(first, spacing, affine, rays), fwd)


def _ray_regions(first: np.ndarray, spacing, affine, rays: dict) -> dict:
    """name -> (voxel indices (n, 3), positions (n, 3) mm, depths (n,) mm) of each ray's
    region in ``first``; depth = distance transform of the region."""
    aff = np.asarray(affine, float)
    boxes = ndimage.find_objects(np.asarray(first, np.int32))
    out = {}
    for name, rid in rays.items():
        if rid < 1 or rid > len(boxes) or boxes[rid - 1] is None:
            continue
        box = boxes[rid - 1]
        sub = first[box] == rid
        depth = ndimage.distance_transform_edt(sub, sampling=spacing)[sub]
        idx = np.argwhere(sub) + [b.start for b in box]
        out[name] = (idx, idx @ aff[:3, :3].T + aff[:3, 3], depth)
    return out


def _heads(regions: dict, fwd) -> dict:
    """:func:`ray_heads` of the regions of :func:`_ray_regions`."""
    out = {}
    for name, (_, xyz, depth) in regions.items():
        t = xyz @ np.asarray(fwd, float)
        lo = float(t.min())
        bins = np.floor((t - lo) / PROFILE_BIN_MM).astype(int)
        prof = np.full(bins.max() + 1, -1.0)
        np.maximum.at(prof, bins, depth)
        centres = lo + (np.arange(prof.size) + 0.5) * PROFILE_BIN_MM
        proximal = centres <= lo + BASE_WINDOW_MM
        t_base = centres[np.argmax(np.where(proximal, prof, -1.0))]
        beyond = t > t_base + HEAD_BEYOND_BASE_MM
        if not beyond.any():
            continue
        j = np.argmax(np.where(beyond, depth, -1.0))
        out[name] = (float(t[j]), float(depth[j]), xyz[j], float(t.max()))
    return out


#: A ray holds a toe only if its first flood runs on at least this far beyond the head (mm):
#: the VHF toes reach 30-50 mm beyond, the end of a toe-less metatarsal much less.
TOE_MIN_MM = 20.0
#: A shaft marker keeps this far from its metatarsal region's border (mm).
SHAFT_DEPTH_MM = 1.0
#: A shaft marker lies within this distance of the segment from the seed to the head (mm).
SHAFT_RADIUS_MM = 2.5


def ray_markers(
    core: np.ndarray,
    sheet: np.ndarray,
    spacing,
    affine,
    seed_points: dict,
    first: np.ndarray,
    rays: dict,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Shaft markers of the metatarsals and automatic markers beyond their heads (toes).

    On a thin bone the seeded flood is a race: its joints leak (low-sheetness paths cross
    them), so a voxel goes to the seed nearest along the bone. A metatarsal seed near the base
    would lose the head and the distal shaft to the toe markers, a mid-shaft one the base to
    the cuneiforms. So each metatarsal's marker is extended from its seed to its head
    (:func:`ray_heads`): the voxels of its region in the first flood within
    :data:`SHAFT_RADIUS_MM` of the segment seed → head centre and at least
    :data:`SHAFT_DEPTH_MM` inside the region. The toe markers are the automatic markers
    (:func:`markers`) beyond the head.

    Parameters
    ----------
    core : (planes, rows, cols) bool
        Conservative bone mask the automatic markers come from.
    sheet : (planes, rows, cols) float
        Gated sheetness.
    spacing : (3,) float
        mm.
    affine : (4, 4) float
        Voxel → patient mm.
    seed_points : dict
        bone name -> (3,) patient mm; needs metatarsal seeds and a calcaneus or talus seed
        for the heel → metatarsals direction (else (None, None)).
    first : (planes, rows, cols) int
        The seeded flood without toe markers (:func:`seeded_flood`).
    rays : dict
        metatarsal name -> its region id in ``first`` (= its seed id).

    Returns
    -------
    shafts : (planes, rows, cols) int32 or None
        Seed id of the metatarsal whose shaft marker a voxel is in (0 = none).
    toes : (planes, rows, cols) int32 or None
        Toe markers 1..k: automatic markers lying mostly in a metatarsal's region of
        ``first`` with their centroid beyond its head (``t_head + r_head``).
    """
    mts = [np.asarray(p, float) for n, p in seed_points.items() if n.startswith("metatarsal_")]
    heel = [np.asarray(seed_points[n], float) for n in ("calcaneus", "talus") if n in seed_points]
    if not mts or not heel:
        return None, None
    fwd = np.mean(mts, axis=0) - heel[0]
    fwd /= np.linalg.norm(fwd)
    regions = _ray_regions(first, spacing, affine, rays)
    heads = _heads(regions, fwd)
    if not heads:
        return None, None
    aff = np.asarray(affine, float)
    shafts = np.zeros(first.shape, np.int32)
    for name, (_, _, centre, _) in heads.items():
        idx, xyz, depth = regions[name]
        deep = depth >= SHAFT_DEPTH_MM
        idx, xyz = idx[deep], xyz[deep]
        a = np.asarray(seed_points[name], float)
        ab = np.asarray(centre, float) - a
        u = np.clip((xyz - a) @ ab / max(float(ab @ ab), 1e-9), 0.0, 1.0)
        near = np.linalg.norm(xyz - a - u[:, None] * ab, axis=1) <= SHAFT_RADIUS_MM
        shafts[tuple(idx[near].T)] = rays[name]
    am = markers(core, sheet, spacing)
    n = int(am.max())
    if n == 0:
        return (shafts if shafts.any() else None), None
    com = np.array(ndimage.center_of_mass(am > 0, am, range(1, n + 1)))
    t = (com @ aff[:3, :3].T + aff[:3, 3]) @ fwd
    # the region of ``first`` each marker mostly lies in
    top = int(first.max()) + 1
    m = am > 0
    u, c = np.unique(am[m].astype(np.int64) * top + first[m], return_counts=True)
    best = np.zeros(n + 1, np.int64)
    cnt = np.zeros(n + 1, np.int64)
    for a, r, k in zip(u // top, u % top, c, strict=True):
        if k > cnt[a]:
            best[a], cnt[a] = r, k
    limit = np.full(top, np.inf)
    for name, (th, rh, _, end) in heads.items():
        if end - (th + rh) >= TOE_MIN_MM:  # else no toe behind the head (the phantom's)
            limit[rays[name]] = th + rh
    keep = np.flatnonzero(t > limit[best[1:]]) + 1
    toes = None
    if keep.size:
        lut = np.zeros(n + 1, np.int32)
        lut[keep] = np.arange(1, keep.size + 1, dtype=np.int32)
        toes = lut[am]
        toes[shafts > 0] = 0
    return (shafts if shafts.any() else None), toes
