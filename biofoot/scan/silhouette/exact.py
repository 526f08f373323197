"""Containment-exact visual hull: an interval octree of nearest-pixel occupancy and a
piecewise-linear surface raised over every cell that may hold a point of the hull.

The hull is the set of points whose *nearest pixel* (``round(u), round(v)``) is in the
silhouette of every view whose image holds that pixel, seen by at least ``min_views``
images. For an axis-aligned cell, the numerator and the denominator of the projection
``u = (p0 . X + p03) / (p2 . X + p23)`` are linear in ``X``, so their ranges over the cell
are exact, and their ratio bounds ``u`` and ``v``; the pixels the cell's points can round
to are a rectangle, counted in one look-up of the mask's integral image. A cell is

- *empty* when one view sees all its pixels outside the silhouette (or fewer than
  ``min_views`` images can see any of it),
- *full* when every view sees it whole and wholly inside the silhouette, or not at all,
- else split into eight, down to ``fine`` mm; the fine cells left are kept (*may*).

Full and may cells together cover every point of the hull (no point is lost, by
construction). The surface is the zero set of a piecewise-linear field on the coarse
``voxel`` lattice (Kuhn tets, marching tetrahedra): the field is the tight silhouette
distance (zero half a pixel outside the silhouette's pixel centres, in mm at the sample's
depth), then raised so that it is > 0 at every corner of every kept cell finer than the
lattice. The fine lattice refines the coarse Kuhn triangulation, so the field is linear on
each fine tet and > 0 at a cell's corners means > 0 on the whole cell. The raise of a
corner point short by ``s`` lifts its tet's corners by ``s w_k om_k / sum(w om)`` (``om`` 1
for a corner already inside, ``PREFER_OUT`` for one outside: the surface moves little), the
largest over the points that share a corner; damped passes, then one full pass, which alone
fixes every point, since the field is monotone in its corner values. The kept cells in the
outermost layer of each face of the kept box are split ``box_levels`` times more: they set
the hull's bounding box.
"""

from __future__ import annotations

import logging
from itertools import permutations

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.camera import Camera
from biofoot.scan.silhouette.hull import Hull

log = logging.getLogger(__name__)

EPS_PX = 1e-6  # rounding of the projection (float64) against a pixel edge
DELTA = 1e-4  # mm, the field at every kept point is at least this (strictly inside)
RAISE_PASSES = 6  # damped least-norm passes before the full one
RAISE_DAMP = 0.5
PREFER_OUT = 0.05  # relative weight of the corners still outside in the raise
KUHN = np.array(  # (6, 4, 3): the tets of a unit cube along its main diagonal
    [
        np.cumsum([np.zeros(3, int), *np.eye(3, dtype=int)[list(p)]], axis=0)
        for p in permutations(range(3))
    ]
)


class _View:
    """A view's projection matrix ``P (3, 4)`` (pixels, no distortion), image size and the
    integral image ``S (h + 1, w + 1)`` of its silhouette."""

    def __init__(self, cam: Camera, mask: np.ndarray, k: int):
        import cv2

        if np.any(cam.dist):
            raise InputError(
                f"exact hull: view {k} has lens distortion {cam.dist.tolist()}; the interval "
                "projection needs an undistorted pinhole camera (undistort the images first)"
            )
        if tuple(mask.shape[::-1]) != cam.size:
            raise InputError(f"exact hull: view {k} mask is {mask.shape[::-1]}, camera {cam.size}")
        K = np.array([cam.K[0], cam.K[1], [0.0, 0.0, 1.0]])
        self.P = K @ np.column_stack([cam.R, cam.t])
        self.w, self.h = cam.size
        self.S = cv2.integral(np.asarray(mask, np.uint8)).astype(np.int64)


def classify(lo: np.ndarray, size: float, views: list[_View], min_views: int):
    """``(may, full)`` of cubes ``[lo, lo + size]`` (``lo (n, 3)`` mm).

    ``may``: some point of the cube may be in the hull; ``full``: every point is.
    """
    n = len(lo)
    c = lo + size / 2
    may = np.ones(n, bool)
    full = np.ones(n, bool)
    touch = np.zeros(n, np.int16)
    whole = np.zeros(n, np.int16)
    for v in views:
        idx = np.flatnonzero(may)
        if not len(idx):
            break
        num = c[idx] @ v.P[:, :3].T + v.P[:, 3]
        ext = size / 2 * np.abs(v.P[:, :3]).sum(1)
        nlo, nhi = num - ext, num + ext
        front = nlo[:, 2] > 0
        dlo = np.where(front, nlo[:, 2], 1.0)
        dhi = nhi[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            ulo = np.minimum(nlo[:, 0] / dlo, nlo[:, 0] / dhi)
            uhi = np.maximum(nhi[:, 0] / dlo, nhi[:, 0] / dhi)
            vlo = np.minimum(nlo[:, 1] / dlo, nlo[:, 1] / dhi)
            vhi = np.maximum(nhi[:, 1] / dlo, nhi[:, 1] / dhi)
        # the pixels round() can give inside [ulo, uhi] x [vlo, vhi]
        i0 = np.ceil(ulo - 0.5 - EPS_PX)
        i1 = np.floor(uhi + 0.5 + EPS_PX)
        j0 = np.ceil(vlo - 0.5 - EPS_PX)
        j1 = np.floor(vhi + 0.5 + EPS_PX)
        inside = front & (i0 >= 0) & (j0 >= 0) & (i1 <= v.w - 1) & (j1 <= v.h - 1)
        off = front & ((i1 < 0) | (i0 > v.w - 1) | (j1 < 0) | (j0 > v.h - 1))
        a0 = np.where(inside, i0, 0).astype(np.int64)
        a1 = np.where(inside, i1, 0).astype(np.int64) + 1
        b0 = np.where(inside, j0, 0).astype(np.int64)
        b1 = np.where(inside, j1, 0).astype(np.int64) + 1
        cnt = v.S[b1, a1] - v.S[b0, a1] - v.S[b1, a0] + v.S[b0, a0]
        area = (a1 - a0) * (b1 - b0)
        may[idx] = ~inside | (cnt > 0)
        full[idx] &= (inside & (cnt == area)) | off
        touch[idx] += ~off
        whole[idx] += inside
    may &= touch >= min_views
    full &= may & (whole >= min_views)
    return may, full


def tight_distance_px(mask: np.ndarray) -> np.ndarray:
    """``(rows, cols) float32``: signed distance (px, positive inside) to the nearest-pixel
    boundary: half a pixel from the pixel centres on either side of the outline."""
    import cv2

    m = np.asarray(mask, np.uint8)
    d_in = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d_out = cv2.distanceTransform(1 - m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return np.where(m > 0, d_in - 0.5, 0.5 - d_out).astype(np.float32)


def _tight_field(views, sds, pts, min_views):
    """Hull field (mm) from the tight distance maps; ``-inf`` where too few views see."""
    from biofoot.scan.silhouette.hull import field_at

    return field_at([(cam, sd) for (cam, _), sd in zip(views, sds, strict=True)], pts, min_views)


def pl_eval(G: np.ndarray, q: np.ndarray):
    """Piecewise-linear (Kuhn) interpolant of grid ``G`` at fractional indices ``q (n, 3)``:
    values ``(n,)``, the tet's corners ``(n, 4, 3)`` int and weights ``(n, 4)``."""
    base = np.minimum(np.floor(q).astype(np.int64), np.array(G.shape) - 2)
    x = q - base
    order = np.argsort(-x, axis=1, kind="stable")
    xs = np.take_along_axis(x, order, 1)
    w = np.stack([1 - xs[:, 0], xs[:, 0] - xs[:, 1], xs[:, 1] - xs[:, 2], xs[:, 2]], 1)
    corners = np.empty((len(q), 4, 3), np.int64)
    v = base.copy()
    corners[:, 0] = v
    rows = np.arange(len(v))
    for k in range(3):
        v[rows, order[:, k]] += 1
        corners[:, k + 1] = v
    val = (w * G[tuple(corners.reshape(-1, 3).T)].reshape(-1, 4)).sum(1)
    return val, corners, w


def marching_tets(field: np.ndarray, origin, voxel: float):
    """Watertight surface of ``field > 0`` (grid, positive inside, sample ``(i, j, k)`` at
    ``origin + (i, j, k) * voxel`` mm): exactly the zero set of the Kuhn piecewise-linear
    interpolant, padded with an outside layer."""
    import trimesh

    f = np.pad(np.asarray(field, float), 1, constant_values=-abs(voxel))
    f[f == 0] = -1e-9 * voxel
    shp = np.array(f.shape)
    ins = f > 0
    anyin = np.zeros(shp - 1, bool)
    allin = np.ones(shp - 1, bool)
    for a in (0, 1):
        for b in (0, 1):
            for d in (0, 1):
                s = ins[a : shp[0] - 1 + a, b : shp[1] - 1 + b, d : shp[2] - 1 + d]
                anyin |= s
                allin &= s
    cells = np.argwhere(anyin & ~allin)
    if not len(cells):
        raise InputError("exact hull: the field has no inside sample (empty solid)")
    V = (cells[:, None, None, :] + KUHN[None]).reshape(-1, 4, 3)
    val = f[tuple(V.reshape(-1, 3).T)].reshape(-1, 4)
    vin = val > 0
    k = vin.sum(1)
    keep = (k > 0) & (k < 4)
    V, val, vin, k = V[keep], val[keep], vin[keep], k[keep]
    lin = np.ravel_multi_index(tuple(V.reshape(-1, 3).T), shp).reshape(-1, 4)
    order = np.argsort(~vin, axis=1, kind="stable")  # inside corners first
    lin_o = np.take_along_axis(lin, order, 1)
    val_o = np.take_along_axis(val, order, 1)
    pos_o = np.take_along_axis(V, order[:, :, None], 1).astype(float)
    polys = {
        1: [[(0, 1), (0, 2), (0, 3)]],
        3: [[(0, 3), (1, 3), (2, 3)]],
        2: [[(0, 2), (0, 3), (1, 3)], [(0, 2), (1, 3), (1, 2)]],
    }
    E_lin, E_val, E_pos, tris, outs = [], [], [], [], []
    nE = 0
    for kk, plist in polys.items():
        sel = np.flatnonzero(k == kk)
        if not len(sel):
            continue
        pin = pos_o[sel]
        first = np.arange(4)[None, :] < kk
        cin = pin[:, first[0]].mean(1)
        cout = pin[:, ~first[0]].mean(1)
        for poly in plist:
            tri = []
            for i, j in poly:
                E_lin.append(lin_o[sel][:, [i, j]])
                E_val.append(val_o[sel][:, [i, j]])
                E_pos.append(pin[:, [i, j]])
                tri.append(np.arange(nE, nE + len(sel)))
                nE += len(sel)
            tris.append(np.stack(tri, 1))
            outs.append(cout - cin)
    El = np.concatenate(E_lin)
    Ev = np.concatenate(E_val)
    Ep = np.concatenate(E_pos)
    key = np.sort(El, 1)
    _, first_of, inv = np.unique(
        key[:, 0] * int(shp.prod()) + key[:, 1], return_index=True, return_inverse=True
    )
    # one position per edge, computed from its (inside, outside) ordering: identical bytes
    t = Ev[first_of, 0] / (Ev[first_of, 0] - Ev[first_of, 1])
    P = Ep[first_of, 0] + t[:, None] * (Ep[first_of, 1] - Ep[first_of, 0])
    faces = inv.reshape(-1)[np.concatenate(tris)]
    outs = np.concatenate(outs)
    a, b, c = P[faces[:, 0]], P[faces[:, 1]], P[faces[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), outs) < 0
    faces[flip] = faces[flip][:, ::-1]
    verts = (P - 1) * voxel + np.asarray(origin, float)
    return trimesh.Trimesh(verts, faces, process=False)


def exact_hull(
    views: list[tuple[Camera, np.ndarray]],
    bounds: np.ndarray,
    voxel: float,
    fine: float,
    *,
    levels: int = 3,
    min_views: int = 2,
    box_levels: int = 3,
):
    """Containment-exact hull of silhouettes inside ``bounds``.

    Parameters
    ----------
    views : list of (camera, mask (rows, cols) bool); undistorted cameras
    bounds : (2, 3) float, mm, search box
    voxel : float, mm, the surface's lattice
    fine : float, mm, the finest octree cell (``voxel / fine`` a power of two, 1..256)
    levels : octree levels above ``voxel`` (top cells of ``2**levels`` voxels)
    min_views : a point seen by fewer images is not in the hull
    box_levels : extra octree levels for the kept cells in the outermost layer of each face
        of the kept box (they set the hull's bounding box)

    Returns
    -------
    hull : Hull, the raised field on the ``voxel`` lattice
    mesh : trimesh.Trimesh, watertight, holds every point of every kept cell
    stats : dict, cell counts and the largest raise (mm)
    """
    bounds = np.asarray(bounds, float)
    ratio = voxel / fine
    r = round(float(np.log2(ratio))) if ratio >= 1 else -1
    if r < 0 or r > 8 or abs(2**r - ratio) > 1e-9 * ratio:
        raise InputError(
            f"exact hull: voxel / fine must be a power of two 1..256, got {voxel} / {fine}"
        )
    vs = [_View(cam, mk, k) for k, (cam, mk) in enumerate(views)]
    origin = bounds[0]
    top = levels + r  # cell sizes fine * 2**top ... fine
    n_top = np.ceil((bounds[1] - bounds[0]) / (fine * 2**top) - 1e-9).astype(int)
    n_c = n_top * 2**levels  # coarse cells per axis
    cells = np.indices(tuple(n_top)).reshape(3, -1).T.astype(np.int64)
    status = np.full(tuple(n_c), -1, np.int8)  # coarse cells: -1 empty, 1 full, 0 finer
    counts = []
    corner8 = np.indices((2, 2, 2)).reshape(3, -1).T

    def children(c):
        return (c[:, None, :] * 2 + corner8[None]).reshape(-1, 3)

    def test(c, k):
        size = fine * 2**k
        lo = origin + c * size
        may, full = classify(lo, size, vs, min_views)
        may &= ~(lo >= bounds[1] - 1e-9).any(1)  # wholly past the search box
        full &= may & ~(lo + size > bounds[1] + 1e-9).any(1)
        return may, full

    # 1. cells down to the coarse lattice: status per coarse cell
    for k in range(top, r - 1, -1):
        may, full = test(cells, k)
        split = may & ~full
        counts.append((fine * 2**k, len(cells), int(full.sum()), int(split.sum())))
        s = 2 ** (k - r)
        mark = np.full(tuple(n_c // s), 2, np.int8)
        mark[tuple(cells.T)] = -1
        mark[tuple(cells[full].T)] = 1
        mark[tuple(cells[split].T)] = 0
        if s > 1:
            mark = mark.repeat(s, 0).repeat(s, 1).repeat(s, 2)
        status = np.where(mark != 2, mark, status)
        cells = cells[split]
        if k > r:
            cells = children(cells)
    # 2. field on the coarse lattice: tight distance near the surface (its sign exact at the
    # samples: > 0 where the sample may be in the hull), +-2 voxels elsewhere
    from scipy.ndimage import binary_dilation

    nv = n_c + 1
    pad = np.pad(status, 1, constant_values=-1)
    near = {}
    for val in (-1, 0, 1):
        acc = np.zeros(tuple(nv), bool)
        for a in corner8:
            acc |= pad[a[0] : a[0] + nv[0], a[1] : a[1] + nv[1], a[2] : a[2] + nv[2]] == val
        near[val] = acc
    need = binary_dilation(near[0] | (near[1] & near[-1]), np.ones((3, 3, 3), bool))
    G = np.where(near[1] & ~near[-1] & ~near[0], 2 * voxel, -2 * voxel).astype(float)
    idx = np.argwhere(need)
    if len(idx):
        x = origin + idx * voxel
        sds = [tight_distance_px(mk) for _, mk in views]
        f = np.clip(_tight_field(views, sds, x, min_views), -2 * voxel, 2 * voxel)
        may0, _ = classify(x, 0.0, vs, min_views)
        G[tuple(idx.T)] = np.where(may0, np.maximum(f, DELTA), np.minimum(f, -DELTA))
    G[near[1]] = np.maximum(G[near[1]], DELTA)  # corners of full coarse cells
    # 3. finer cells: the corners of every kept cell finer than the lattice must be > 0
    # (the field is linear on each fine tet, so the whole cell is then inside)
    pts = []  # (corner indices on the lattice fine / 2**e, e)
    finest = cells[:0]
    cells = children(cells) if r > 0 else cells[:0]
    for k in range(r - 1, -1, -1):
        if not len(cells):
            break
        may, full = test(cells, k)
        split = may & ~full
        counts.append((fine * 2**k, len(cells), int(full.sum()), int(split.sum())))
        if k == 0:
            finest = cells[full | split]
        else:
            pts.append(((cells[full][:, None, :] + corner8[None]).reshape(-1, 3) * 2**k, 0))
        cells = children(cells[split]) if k > 0 else cells[:0]
    # 3b. the kept cells in the outermost layer of the kept box, on each of its six faces,
    # split box_levels times more (the hull's bounding box is then set by cells of
    # fine / 2**box_levels there)
    groups = {0: finest}
    for e in range(box_levels):
        c = groups[e]
        if not len(c):
            break
        blo = np.min([g.min(0) / 2**j for j, g in groups.items() if len(g)], 0)
        bhi = np.max([(g.max(0) + 1) / 2**j for j, g in groups.items() if len(g)], 0)
        # a face on the search box is set by the box, not by the silhouettes: left alone
        free_lo = origin + blo * fine > bounds[0] + 1e-9
        free_hi = origin + bhi * fine < bounds[1] - 1e-9
        lo_c, hi_c = c / 2**e, (c + 1) / 2**e
        edge = ((lo_c <= blo + 0.5 / 2**e) & free_lo | (hi_c >= bhi - 0.5 / 2**e) & free_hi).any(1)
        ch = children(c[edge])
        may, _ = test(ch, -(e + 1))
        groups[e] = c[~edge]
        groups[e + 1] = ch[may]
        counts.append((fine / 2 ** (e + 1), len(ch), 0, int(may.sum())))
    E = max(groups)
    for e, c in groups.items():
        pts.append(((c[:, None, :] + corner8[None]).reshape(-1, 3), e))
    pts = [p * 2 ** (E - e) for p, e in pts if len(p)]
    if pts:  # corners shared by neighbouring cells once (sorted: deterministic)
        p = np.concatenate(pts)
        shape = tuple(n_c * 2 ** (r + E) + 1)
        key = np.sort(np.ravel_multi_index(tuple(p.T), shape))
        key = key[np.r_[True, key[1:] != key[:-1]]]
        pts = [np.array(np.unravel_index(key, shape)).T / 2 ** (r + E)]
    # 4. raise: a few damped least-norm passes (less over-raise where points share corners),
    # then one full pass, which alone fixes every point
    raised = 0.0
    q = np.concatenate(pts) if pts else np.zeros((0, 3))
    n_pts = len(q)
    if n_pts:
        kept_lo = origin + q.min(0) * voxel
        kept_hi = origin + q.max(0) * voxel
        qq = q
        for it in range(RAISE_PASSES + 1):
            val, corners, w = pl_eval(G, qq)
            short = DELTA - val
            bad = short > 0
            if not bad.any():
                break
            qq = qq[bad]
            damp = 1.0 if it == RAISE_PASSES else RAISE_DAMP
            # raise mostly the corners already inside (a corner that turns from outside to
            # inside moves the surface by a whole part of an edge): weights w * omega,
            # omega = 1 inside, PREFER_OUT outside; sum(w * raise) = the shortfall
            wb = w[bad]
            gc = G[tuple(corners[bad].reshape(-1, 3).T)].reshape(-1, 4)
            om = wb * np.where(gc > 0, 1.0, PREFER_OUT)
            rk = damp * short[bad, None] * om / (wb * om).sum(1, keepdims=True)
            D = np.zeros_like(G)
            np.maximum.at(D, tuple(corners[bad].reshape(-1, 3).T), rk.reshape(-1))
            G += D
            raised = max(raised, float(D.max()))
        val, _, _ = pl_eval(G, q)
        if not (val > 0).all():  # the full pass is exact; a failure here is a bug
            raise RuntimeError(f"exact hull: {int((val <= 0).sum())} kept points not raised")
    mesh = marching_tets(G, origin, voxel)
    stats = {
        "levels_mm_cells_full_split": counts,
        "fine_points": n_pts,
        "max_raise_mm": raised,
        "kept_box_mm": [kept_lo.tolist(), kept_hi.tolist()] if n_pts else None,
    }
    log.info("exact hull: %d fine corner points, largest raise %.3f mm", n_pts, raised)
    return Hull(G.astype(np.float32), origin, float(voxel), int(len(idx) + n_pts)), mesh, stats


def inside_silhouettes(views, masks, points: np.ndarray) -> np.ndarray:
    """``(n,) bool``: points ``(n, 3)`` mm whose nearest pixel lies in the silhouette of every
    view that sees them (a view the point projects outside of does not count) — the set the
    exact hull contains by construction.

    Parameters
    ----------
    views : list
        Calibrated views (``view.camera.project(points) -> (uv (n, 2) px, depth)``).
    masks : list of (h, w) bool
        Silhouette of each view.
    points : (n, 3) float
        Points, mm.
    """
    points = np.asarray(points, float)
    inside = np.ones(len(points), bool)
    for v, mk in zip(views, masks, strict=True):
        uv, _ = v.camera.project(points)
        ui = np.round(uv).astype(int)
        h, w = mk.shape
        seen = (ui[:, 0] >= 0) & (ui[:, 0] < w) & (ui[:, 1] >= 0) & (ui[:, 1] < h)
        inside &= ~seen | mk[ui[:, 1].clip(0, h - 1), ui[:, 0].clip(0, w - 1)]
    return inside


def contains(mesh, pts: np.ndarray, bucket: float | None = None) -> np.ndarray:
    """``(n,) bool``: points ``(n, 3)`` inside a watertight mesh, by the parity of +z ray
    crossings (triangles bucketed on a 2-D grid of ``bucket`` mm; trimesh's ``contains``
    takes minutes on a hull of a million triangles)."""
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces)
    tri = v[f]  # (m,3,3)
    pts = np.asarray(pts, float)
    if bucket is None:
        bucket = float(np.median(np.ptp(tri[:, :, :2], axis=1))) * 2 + 1e-9
    lo = tri[:, :, :2].min(1)
    hi = tri[:, :, :2].max(1)
    o = np.minimum(lo.min(0), pts[:, :2].min(0))
    blo = np.floor((lo - o) / bucket).astype(int)
    bhi = np.floor((hi - o) / bucket).astype(int)
    ncol = int(max(bhi[:, 1].max(), np.floor((pts[:, 1].max() - o[1]) / bucket))) + 1
    nx = bhi[:, 0] - blo[:, 0] + 1
    ny = bhi[:, 1] - blo[:, 1] + 1
    cnt = nx * ny
    tid = np.repeat(np.arange(len(f)), cnt)
    k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    bx = blo[tid, 0] + k // ny[tid]
    by = blo[tid, 1] + k % ny[tid]
    tb = bx * ncol + by
    order = np.argsort(tb, kind="stable")
    tb = tb[order]
    tid = tid[order]
    pb = np.floor((pts[:, 0] - o[0]) / bucket).astype(int) * ncol + np.floor(
        (pts[:, 1] - o[1]) / bucket
    ).astype(int)
    s = np.searchsorted(tb, pb, "left")
    e = np.searchsorted(tb, pb, "right")
    n = e - s
    pid = np.repeat(np.arange(len(pts)), n)
    j = s[pid] + np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    t = tri[tid[j]]
    p = pts[pid]
    a, b, c = t[:, 0], t[:, 1], t[:, 2]

    def cross2(u, w, q):
        return (w[:, 0] - u[:, 0]) * (q[:, 1] - u[:, 1]) - (w[:, 1] - u[:, 1]) * (q[:, 0] - u[:, 0])

    w0 = cross2(b, c, p)
    w1 = cross2(c, a, p)
    w2 = cross2(a, b, p)
    den = w0 + w1 + w2
    hit = ((w0 >= 0) & (w1 >= 0) & (w2 >= 0) | (w0 <= 0) & (w1 <= 0) & (w2 <= 0)) & (den != 0)
    z = (w0 * a[:, 2] + w1 * b[:, 2] + w2 * c[:, 2]) / np.where(den != 0, den, 1)
    hit &= z > p[:, 2]
    return np.bincount(pid[hit], minlength=len(pts)) % 2 == 1
