"""Closed section loops of a triangle surface cut by parallel planes.

All planes are cut in one vectorised pass: a mesh edge crosses plane ``h`` when its end heights
``t_a <= h < t_b`` (a vertex exactly on a plane counts as below it, so every crossing face has
exactly one upward and one downward crossing edge). Each crossing face links the node of its
downward edge to the node of its upward edge; following these links gives the loops, oriented
counter-clockwise about the plane normal for an outward-oriented surface (holes run clockwise).

Multi-loop planes (e.g. a plane through two tubercles) are handled by :func:`select_loops`:
the loop continuing the main body is kept, secondary loops close to it (or large branches a
little farther) are bridged to it, farther ones dropped, holes filled, and all of it is reported.
:func:`loop_jumps` measures how far consecutive sections lie apart, for the plane refinement of
:func:`biofoot.geometry.rebuild.refined_sections`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

#: Points of a loop closer than this to their predecessor are merged (mm).
MERGE_MM = 1e-7
#: Share of planes with far loops / holes above which the report flags a suspect surface.
SUSPECT_FRACTION = 0.1
#: Width of the bridge joining a secondary loop to the main one (mm).
BRIDGE_WIDTH_MM = 1.0
#: Secondary loops closer than this (mm) to a plane's main loop are bridged to it, not dropped.
MERGE_GAP_MM = 2.0
#: A farther secondary loop is still bridged (up to :data:`BRANCH_GAP_MM` away) when its area
#: is at least this share of the main loop's: a branch of the bone (a forked end, a process)
#: rather than a fragment; dropping it would lose its material.
BRANCH_AREA_RATIO = 0.25
BRANCH_GAP_MM = 4.0


def slice_loops(
    vertices: np.ndarray, faces: np.ndarray, origin, normal, heights: np.ndarray
) -> list[list[np.ndarray]]:
    """Closed loops of the surface in each plane ``(p - origin) . normal = h``.

    Parameters
    ----------
    vertices : (n, 3) float
        Surface vertices (mm).
    faces : (m, 3) int
        Triangles of a closed (watertight) surface.
    origin : (3,) float
        A point of the axis (mm).
    normal : (3,) float
        Unit plane normal (the axis).
    heights : (k,) float
        Plane heights along ``normal`` from ``origin`` (mm), increasing.

    Returns
    -------
    list of list of (p, 3) float
        Per plane, its loops as ordered points (not repeating the first at the end).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    h = np.asarray(heights, float)
    t = (v - np.asarray(origin, float)) @ np.asarray(normal, float)
    # directed edges of each face: (a -> b) for a in v0, v1, v2
    a = f
    b = np.roll(f, -1, axis=1)
    ta, tb = t[a], t[b]
    # plane range crossed by each directed edge: [lo, hi) in plane indices
    s_a = np.searchsorted(h, ta, side="left")
    s_b = np.searchsorted(h, tb, side="left")
    up = tb > ta  # upward edge crosses planes j with ta <= h_j < tb
    lo = np.minimum(s_a, s_b)
    hi = np.maximum(s_a, s_b)
    # an undirected edge appears twice (once per face); key it by sorted vertex pair
    key = np.minimum(a, b) * len(v) + np.maximum(a, b)
    ukey, inv = np.unique(key.ravel(), return_inverse=True)
    inv = inv.reshape(f.shape)
    n_edge = len(ukey)
    e_lo = np.zeros(n_edge, np.int64)
    e_hi = np.zeros(n_edge, np.int64)
    e_lo[inv.ravel()] = lo.ravel()
    e_hi[inv.ravel()] = hi.ravel()
    count = e_hi - e_lo
    offset = np.concatenate([[0], np.cumsum(count)])
    # crossing points of every (edge, plane) node
    e_idx = np.repeat(np.arange(n_edge), count)
    j_idx = np.arange(offset[-1]) - offset[e_idx] + e_lo[e_idx]
    ea = ukey // len(v)
    eb = ukey % len(v)
    pa, pb = v[ea[e_idx]], v[eb[e_idx]]
    qa, qb = t[ea[e_idx]], t[eb[e_idx]]
    w = (h[j_idx] - qa) / (qb - qa)
    nodes = pa + w[:, None] * (pb - pa)
    # each face crossing plane j links its downward edge node to its upward edge node
    f_lo = np.min(np.stack([s_a, s_b], 0), axis=0).min(axis=1)
    f_hi = np.max(np.stack([s_a, s_b], 0), axis=0).max(axis=1)
    fc = f_hi - f_lo
    f_idx = np.repeat(np.arange(len(f)), fc)
    fj = np.arange(fc.sum()) - np.repeat(np.cumsum(fc) - fc, fc) + f_lo[f_idx]
    crosses = (lo[f_idx] <= fj[:, None]) & (fj[:, None] < hi[f_idx])  # (c, 3)
    is_up = crosses & up[f_idx]
    is_dn = crosses & ~up[f_idx]
    k_up = np.argmax(is_up, axis=1)
    k_dn = np.argmax(is_dn, axis=1)
    rows = np.arange(len(f_idx))
    e_up = inv[f_idx, k_up]
    e_dn = inv[f_idx, k_dn]
    n_up = offset[e_up] + fj - e_lo[e_up]
    n_dn = offset[e_dn] + fj - e_lo[e_dn]
    del rows
    nxt = np.full(len(nodes), -1, np.int64)
    nxt[n_dn] = n_up
    return _chain(nodes, nxt, j_idx, len(h))


def _chain(nodes: np.ndarray, nxt: np.ndarray, plane: np.ndarray, n_planes: int):
    """Follow successor links into loops, grouped by plane (vectorised list ranking).

    Each closed chain starts at its smallest node index; loops of a plane come in the order of
    their start nodes. Open chains (only on a non-closed surface) and loops of fewer than 3
    points are dropped.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    out: list[list[np.ndarray]] = [[] for _ in range(n_planes)]
    n = len(nodes)
    if n == 0:
        return out
    valid = nxt >= 0
    src = np.flatnonzero(valid)
    pred = np.full(n, -1, np.int64)
    pred[nxt[src]] = src
    g = coo_matrix((np.ones(len(src)), (src, nxt[src])), shape=(n, n))
    n_comp, comp = connected_components(g, directed=False)
    bad = np.bincount(comp, weights=(~valid | (pred < 0)).astype(float), minlength=n_comp)
    closed = bad == 0
    root = np.full(n_comp, n, np.int64)
    np.minimum.at(root, comp, np.arange(n))
    is_root = np.zeros(n, bool)
    is_root[root[closed]] = True
    keep = closed[comp]
    # cut every closed loop before its root; rank = steps to the cut
    jump = np.where(keep & valid, nxt, -1)
    jump[keep & valid & is_root[np.maximum(nxt, 0)]] = -1
    dist = (jump >= 0).astype(np.int64)
    for _ in range(int(np.ceil(np.log2(n + 1))) + 1):
        has = np.flatnonzero(jump >= 0)
        if has.size == 0:
            break
        dist[has] += dist[jump[has]]
        jump[has] = jump[jump[has]]
    idx = np.flatnonzero(keep)
    idx = idx[np.lexsort((-dist[idx], root[comp[idx]]))]
    cuts = np.flatnonzero(np.diff(comp[idx])) + 1
    for loop in np.split(idx, cuts):
        if len(loop) < 3:
            continue
        pts = nodes[loop]
        step = np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)
        pts = pts[step > MERGE_MM]
        if len(pts) >= 3:
            out[plane[loop[0]]].append(pts)
    return out


def even_odd_fill(planes: list, shape: tuple) -> np.ndarray:
    """Voxels inside closed polygons by the even-odd rule, one scanline pass for all planes.

    Parameters
    ----------
    planes : list of list of (p, 2) float
        Per plane, its polygons as (column, row) coordinates in voxel units (voxel centres
        at integer coordinates).
    shape : (planes, rows, cols)

    Returns
    -------
    (planes, rows, cols) bool
        True where a voxel centre lies inside an odd number of polygons (holes and a fold's
        double cover come out empty).
    """
    k_all, a_all, b_all = [], [], []
    for k, polys in enumerate(planes):
        for p in polys:
            a_all.append(p)
            b_all.append(np.roll(p, -1, axis=0))
            k_all.append(np.full(len(p), k))
    out = np.zeros(shape, bool)
    if not a_all:
        return out
    a, b, kk = np.vstack(a_all), np.vstack(b_all), np.concatenate(k_all)
    y0, y1 = a[:, 1], b[:, 1]
    r0 = np.ceil(np.minimum(y0, y1)).astype(np.int64)  # rows with min <= r < max
    r1 = np.ceil(np.maximum(y0, y1)).astype(np.int64)
    cnt = np.maximum(r1 - r0, 0)
    e = np.repeat(np.arange(len(a)), cnt)
    r = r0[e] + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    t = (r - y0[e]) / (y1[e] - y0[e])
    x = a[e, 0] + t * (b[e, 0] - a[e, 0])
    plane = kk[e]
    order = np.lexsort((x, r, plane))
    x, r, plane = x[order], r[order], plane[order]
    # every closed polygon crosses a scanline an even number of times: pair them up in order
    xs, xe = x[0::2], x[1::2]
    rr, pp = r[0::2], plane[0::2]
    c0 = np.clip(np.ceil(xs).astype(np.int64), 0, shape[2])
    c1 = np.clip(np.ceil(xe).astype(np.int64), 0, shape[2])
    ok = (rr >= 0) & (rr < shape[1]) & (c1 > c0)
    diff = np.zeros((shape[0], shape[1], shape[2] + 1), np.int32)
    np.add.at(diff, (pp[ok], rr[ok], c0[ok]), 1)
    np.add.at(diff, (pp[ok], rr[ok], c1[ok]), -1)
    return np.cumsum(diff, axis=2)[..., :-1] > 0


def loop_area(points: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> float:
    """Signed area (mm^2) of a planar loop projected on ``(e1, e2)``; > 0 counter-clockwise."""
    x, y = points @ e1, points @ e2
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


@dataclass(frozen=True)
class Sections:
    """One loop per plane, ready for the curve fits.

    Attributes
    ----------
    heights : (k,) float
        Plane heights along the axis from the axis origin (mm).
    loops : list of (p, 3) float
        The kept loop of each plane, counter-clockwise about the axis.
    areas : (k,) float
        Area of each kept loop (mm^2).
    multi_loop_planes : list of int
        Indices of planes that had more than one loop.
    dropped_area_mm2 : float
        Total area of the loops that were dropped.
    bridged : int
        Number of secondary loops bridged to the kept loop.
    notes : list of str
        What was done, for the report.
    """

    heights: np.ndarray
    loops: list
    areas: np.ndarray
    multi_loop_planes: list = field(default_factory=list)
    dropped_area_mm2: float = 0.0
    bridged: int = 0
    notes: list = field(default_factory=list)


def _arc_index(loop: np.ndarray, i: int, length: float, sign: int) -> int:
    """Index of the point ``length`` mm of arc from point ``i`` of a closed loop (direction
    ``sign``), at most an eighth of the loop away."""
    seg = np.linalg.norm(np.roll(loop, -sign, axis=0) - loop, axis=1)
    order = (i + sign * np.arange(len(loop))) % len(loop)
    run = np.cumsum(seg[order])
    k = int(np.searchsorted(run, length)) + 1
    return int(order[min(k, max(1, len(loop) // 8))])


def bridge(main: np.ndarray, other: np.ndarray, width: float = BRIDGE_WIDTH_MM) -> np.ndarray:
    """One loop joining two disjoint counter-clockwise loops by a bridge about ``width`` wide.

    The bridge runs between their closest pair of points ``main[i]``, ``other[j]``: the
    result follows ``main`` up to ``width / 2`` before ``i``, crosses to ``width / 2`` after
    ``j``, follows ``other`` all the way round to ``width / 2`` before ``j``, crosses back to
    ``width / 2`` after ``i`` and goes on along ``main`` — counter-clockwise, not crossing
    itself.
    """
    d = np.linalg.norm(main[:, None, :] - other[None, :, :], axis=2)
    i, j = (int(x) for x in np.unravel_index(np.argmin(d), d.shape))
    i0, i1 = _arc_index(main, i, width / 2, -1), _arc_index(main, i, width / 2, 1)
    j0, j1 = _arc_index(other, j, width / 2, -1), _arc_index(other, j, width / 2, 1)
    main_part = np.roll(main, -i1, axis=0)[: (i0 - i1) % len(main) + 1]  # i1 .. i0, the long way
    other_part = np.roll(other, -j1, axis=0)[: (j0 - j1) % len(other) + 1]  # j1 .. j0
    return np.vstack([main_part, other_part])


def loop_jumps(loops: list, e1: np.ndarray, e2: np.ndarray, step: float = 0.25) -> np.ndarray:
    """How far (mm) each loop lies from the next one, seen along the axis: (k - 1,) float.

    For consecutive loops ``A``, ``B`` the symmetric Hausdorff distance of their projections
    on the plane ``(e1, e2)`` (both resampled every ``step`` mm): the largest radial step the
    surface takes between the two planes. Large where the surface runs nearly parallel to the
    planes (a ledge, a branch joining, a pit wall).
    """
    from scipy.spatial import cKDTree

    frame = np.stack([e1, e2], axis=1)
    flat = []
    for p in loops:
        closed = np.vstack([p, p[:1]]) @ frame
        seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        q = np.arange(0.0, s[-1], step)
        flat.append(np.stack([np.interp(q, s, closed[:, 0]), np.interp(q, s, closed[:, 1])], 1))
    trees = [cKDTree(f) for f in flat]
    out = np.zeros(max(len(loops) - 1, 0))
    for k in range(len(out)):
        out[k] = max(trees[k + 1].query(flat[k])[0].max(), trees[k].query(flat[k + 1])[0].max())
    return out


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2).min())


def select_loops(
    raw: list[list[np.ndarray]], heights: np.ndarray, e1, e2, merge_gap: float = MERGE_GAP_MM
) -> Sections:
    """One outer loop per plane, continuing the main body of the bone.

    The plane with the largest loop is the seed; walking outwards from it, each plane keeps the
    outer (counter-clockwise) loop that best continues the main loop of the previous plane:
    the largest ``area / (1 + (d / r)^2)``, with ``d`` its centroid's distance from that loop's
    and ``r`` that loop's equivalent radius (nearest-centroid alone follows a small lobe where
    a loop splits, since the main part's centroid moves away when the lobe leaves it).
    Other outer loops of that plane closer than ``merge_gap`` to it (a ridge or tubercle
    cut off in this plane), or branches of at least :data:`BRANCH_AREA_RATIO` of its area within
    :data:`BRANCH_GAP_MM` (a forked end), are joined to it by a :func:`bridge`; the others are
    dropped. Inner (clockwise) loops — holes, tunnels — are filled. Planes without a loop at the
    ends are trimmed.

    Parameters
    ----------
    raw : list of list of (p, 3) float
        Output of :func:`slice_loops`.
    heights : (k,) float
        The plane heights (mm).
    e1, e2 : (3,) float
        In-plane frame (counter-clockwise about the axis).
    merge_gap : float
        Largest gap (mm) bridged between a secondary loop and the kept one.

    Returns
    -------
    Sections
    """
    areas = [[loop_area(p, e1, e2) for p in loops] for loops in raw]
    outer = [[i for i, a in enumerate(ar) if a > 0] for ar in areas]
    if not any(outer):
        return Sections(np.zeros(0), [], np.zeros(0))
    best = [max(areas[k][i] for i in outer[k]) if outer[k] else 0.0 for k in range(len(raw))]
    seed = int(np.argmax(best))
    keep: dict[int, int] = {seed: max(outer[seed], key=lambda i: areas[seed][i])}
    for step in (1, -1):
        prev = seed
        k = seed + step
        while 0 <= k < len(raw) and outer[k]:
            c_prev = raw[prev][keep[prev]].mean(axis=0)
            r2 = max(areas[prev][keep[prev]], 1e-9) / np.pi
            keep[k] = max(
                outer[k],
                key=lambda i, k=k: (
                    areas[k][i] / (1.0 + np.sum((raw[k][i].mean(axis=0) - c_prev) ** 2) / r2)
                ),
            )
            prev = k
            k += step
    ks = sorted(keep)
    loops, kept_area = [], []
    n_multi = n_bridged = n_dropped = n_holes = 0
    dropped = 0.0
    for k in ks:
        loop = raw[k][keep[k]]
        others = [i for i in outer[k] if i != keep[k]]
        n_holes += len(raw[k]) - len(outer[k])
        n_multi += bool(others)
        gaps = {i: _gap(loop, raw[k][i]) for i in others}
        for i in sorted(others, key=gaps.get):
            gap = gaps[i]
            branch = areas[k][i] >= BRANCH_AREA_RATIO * areas[k][keep[k]] and gap <= BRANCH_GAP_MM
            if gap <= merge_gap or branch:
                loop = bridge(loop, raw[k][i])
                n_bridged += 1
            else:
                dropped += areas[k][i]
                n_dropped += 1
        loops.append(loop)
        kept_area.append(loop_area(loop, e1, e2))
    notes = []
    if n_multi:
        notes.append(
            f"{n_multi} of {len(ks)} planes had several outer loops: {n_bridged} loops within "
            f"{merge_gap:g} mm (or branches within {BRANCH_GAP_MM:g} mm) bridged to the main "
            f"loop, {n_dropped} others dropped "
            f"({dropped:.1f} mm^2)"
        )
    if n_holes:
        notes.append(f"{n_holes} inner loops (holes) filled")
    n_far = sum(
        any(_gap(raw[k][keep[k]], raw[k][i]) > merge_gap for i in outer[k] if i != keep[k])
        for k in ks
    )
    if n_far > SUSPECT_FRACTION * len(ks):
        notes.append(
            f"far secondary loops on {n_far} of {len(ks)} planes: the surface may hold more "
            "than one bone"
        )
    n_hole_planes = sum(len(raw[k]) > len(outer[k]) for k in ks)
    if n_hole_planes > SUSPECT_FRACTION * len(ks):
        notes.append(
            f"holes on {n_hole_planes} of {len(ks)} planes: the surface may be a hollow shell "
            "(the rebuilt solid is filled)"
        )
    if ks[0] > 0 or ks[-1] < len(raw) - 1:
        notes.append(f"planes {ks[0]}..{ks[-1]} of 0..{len(raw) - 1} used (gap in the sections)")
    return Sections(
        heights=np.asarray(heights, float)[ks],
        loops=loops,
        areas=np.array(kept_area),
        multi_loop_planes=[k for k in ks if len(outer[k]) > 1],
        dropped_area_mm2=float(dropped),
        bridged=n_bridged,
        notes=notes,
    )
