"""Containment vs tightness of the Middlebury dino hull (issue #15; docs/scan.md).

The acceptance asks both: the hull's bounding box within 1 mm of the published one in x and z,
and every point of the published box inside all silhouettes (nearest pixel) inside the hull.
This script measures how far each way of extracting the surface gets, at 2 mm voxels:

- ``mc``: marching cubes of the carved field (the shipped route);
- ``mt``: marching tetrahedra (Kuhn split) of the same field, whose surface is exactly the
  zero set of the piecewise-linear interpolant (no marching-cubes corner cutting);
- ``mt+sag(s, eps)``: before ``mt``, the field is evaluated on ``s`` steps per voxel edge in
  every cell near the surface, and wherever the interpolant falls short of ``min(field, 0)``
  at a sub-sample with field >= -eps voxels, the four corners of its tet are raised by the
  shortfall (so the interpolant is >= min(field, 0) at every such sub-sample).

It prints, per variant, the sampled inside points outside the mesh (200k uniform points in
the published box, parity of +z ray crossings), the box minus the published box (mm), the
volume and its cost over ``mc``, and the extent of the inside set itself (0.05 mm steps).

    PYTHONPATH=. python benchmarks/silhouette_containment.py
"""

from __future__ import annotations

import time
from itertools import permutations

import numpy as np

BOX = np.array([[-0.061897, -0.018874, -0.057845], [0.010897, 0.068227, 0.015495]]) * 1000
KUHN = np.array(  # (6, 4, 3): the tets of a unit cube along its main diagonal
    [
        np.cumsum([np.zeros(3, int), *np.eye(3, dtype=int)[list(p)]], axis=0)
        for p in permutations(range(3))
    ]
)


def pl_interp(F, q):
    """Piecewise-linear (Kuhn) interpolant of grid ``F`` at fractional indices ``q (n, 3)``."""
    base = np.minimum(np.floor(q).astype(int), np.array(F.shape) - 2)
    x = q - base
    order = np.argsort(-x, axis=1, kind="stable")
    xs = np.take_along_axis(x, order, 1)
    w = np.stack([1 - xs[:, 0], xs[:, 0] - xs[:, 1], xs[:, 1] - xs[:, 2], xs[:, 2]], 1)
    v = base.copy()
    val = w[:, 0] * F[tuple(v.T)]
    for k in range(3):
        v[np.arange(len(v)), order[:, k]] += 1
        val += w[:, k + 1] * F[tuple(v.T)]
    return val


def marching_tets(field, origin, voxel, level=0.0):
    """Watertight surface of ``field > level`` (grid, positive inside): exactly the zero set
    of :func:`pl_interp` (padded with an outside layer)."""
    import trimesh

    f = np.pad(np.asarray(field, float), 1, constant_values=min(field.min(), level) - voxel) - level
    f[f == 0] = -1e-9 * voxel
    shp = np.array(f.shape)
    # cells with a sign change only
    c8 = np.stack(
        [
            f[a : shp[0] - 1 + a, b : shp[1] - 1 + b, d : shp[2] - 1 + d]
            for a in (0, 1)
            for b in (0, 1)
            for d in (0, 1)
        ],
        -1,
    )
    inside = c8 > 0
    mixed = inside.any(-1) & ~inside.all(-1)
    cells = np.argwhere(mixed)
    V = (cells[:, None, None, :] + KUHN[None]).reshape(-1, 4, 3)  # (n*6, 4, 3)
    val = f[tuple(V.reshape(-1, 3).T)].reshape(-1, 4)
    ins = val > 0
    k = ins.sum(1)
    keep = (k > 0) & (k < 4)
    V, val, ins, k = V[keep], val[keep], ins[keep], k[keep]
    lin = np.ravel_multi_index(tuple(V.reshape(-1, 3).T), shp).reshape(-1, 4)
    # order vertices: inside first
    order = np.argsort(~ins, axis=1, kind="stable")
    lin_o = np.take_along_axis(lin, order, 1)
    val_o = np.take_along_axis(val, order, 1)
    pos_o = np.take_along_axis(V, order[:, :, None], 1)

    def edge(i, j, sel):
        return lin_o[sel][:, [i, j]], val_o[sel][:, [i, j]], pos_o[sel][:, [i, j]]

    faces_e = []
    for kk, polys in (
        (1, [[(0, 1), (0, 2), (0, 3)]]),
        (3, [[(0, 3), (1, 3), (2, 3)]]),
        (2, [[(0, 2), (0, 3), (1, 3)], [(0, 2), (1, 3), (1, 2)]]),
    ):
        sel = k == kk
        if not sel.any():
            continue
        for poly in polys:
            faces_e.append((sel, poly))
    E_lin, E_val, E_pos = [], [], []
    nE = 0
    tris_all = []
    for sel, poly in faces_e:
        m = sel.sum()
        tri = []
        for i, j in poly:
            l, v, p = edge(i, j, sel)
            E_lin.append(l)
            E_val.append(v)
            E_pos.append(p)
            tri.append(np.arange(nE, nE + m))
            nE += m
        kin = k[sel]
        pin = pos_o[sel].astype(float)
        ins_o = np.arange(4)[None, :] < kin[:, None]
        cin = (pin * ins_o[..., None]).sum(1) / kin[:, None]
        cout = (pin * ~ins_o[..., None]).sum(1) / (4 - kin)[:, None]
        tris_all.append((np.stack(tri, 1), cout - cin))
    El = np.concatenate(E_lin)
    Ev = np.concatenate(E_val)
    Ep = np.concatenate(E_pos).astype(float)
    key = np.sort(El, 1)
    uniq, inv = np.unique(key[:, 0] * shp.prod() + key[:, 1], return_inverse=True)
    t = Ev[:, 0] / (Ev[:, 0] - Ev[:, 1])
    P = Ep[:, 0] + t[:, None] * (Ep[:, 1] - Ep[:, 0])
    verts = np.zeros((len(uniq), 3))
    verts[inv] = P
    faces, outs = [], []
    for tri, out in tris_all:
        faces.append(inv[tri])
        outs.append(out)
    faces = np.concatenate(faces)
    outs = np.concatenate(outs)
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    nrm = np.cross(b - a, c - a)
    flip = np.einsum("ij,ij->i", nrm, outs) < 0
    faces[flip] = faces[flip][:, ::-1]
    verts = (verts - 1) * voxel + np.asarray(origin, float)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    return mesh


def inside_mesh(mesh, pts, bucket=None):
    """``(n,) bool``: points inside a watertight mesh, by the parity of +z ray crossings
    (triangles bucketed on a 2-D grid; trimesh's ``contains`` takes minutes here)."""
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


def main():
    from biofoot.scan.silhouette import hull as H
    from biofoot.scan.silhouette import pipeline
    from tests.conftest import ROOT

    m = pipeline.load(ROOT / "examples/scans/middlebury_dino.toml")
    masks, hull, mc_mesh, _ = pipeline.reconstruct(m, voxel=2.0)

    def inside(g):
        ins = np.ones(len(g), bool)
        for v, mk in zip(m.views, masks, strict=True):
            uv, _ = v.camera.project(g)
            ui = np.round(uv).astype(int)
            h, w = mk.shape
            seen = (ui[:, 0] >= 0) & (ui[:, 0] < w) & (ui[:, 1] >= 0) & (ui[:, 1] < h)
            ins &= ~seen | mk[ui[:, 1].clip(0, h - 1), ui[:, 0].clip(0, w - 1)]
        return ins

    for ax in (0, 2):  # the inside set's own extent vs the published box
        for side in (0, 1):
            a = [np.arange(BOX[0, i] - 3, BOX[1, i] + 3, 0.5) for i in range(3)]
            a[ax] = np.arange(BOX[side, ax] - 3, BOX[side, ax] + 3, 0.05)
            g = np.stack(np.meshgrid(*a, indexing="ij"), -1).reshape(-1, 3)
            v = g[inside(g), ax]
            ext = v.min() if side == 0 else v.max()
            which = ("min", "max")[side]
            print(f"inside set, axis {'xyz'[ax]} {which}: {ext - BOX[side, ax]:+.2f} mm")
    rng = np.random.default_rng(0)
    g = BOX[0] + rng.random((200000, 3)) * (BOX[1] - BOX[0])
    P = g[inside(g)]
    v0 = mc_mesh.volume

    def report(name, mesh, extra=""):
        out = int((~inside_mesh(mesh, P)).sum())
        d = np.round(mesh.bounds - BOX, 2)
        print(
            f"{name}: outside {out} of {len(P)}, box - published min {d[0].tolist()} max "
            f"{d[1].tolist()}, volume {mesh.volume:.0f} mm3 ({100 * (mesh.volume / v0 - 1):+.1f} %)"
            f", watertight {mesh.is_watertight} {extra}",
            flush=True,
        )

    report("mc", mc_mesh)
    F = hull.field.astype(float)
    h = hull.voxel
    report("mt", marching_tets(F, hull.origin, h))
    sds = [(v.camera, H.signed_distance_px(mk)) for v, mk in zip(m.views, masks, strict=True)]
    n = F.shape
    c = np.stack(
        [
            F[a : n[0] - 1 + a, b : n[1] - 1 + b, d : n[2] - 1 + d]
            for a in (0, 1)
            for b in (0, 1)
            for d in (0, 1)
        ],
        -1,
    )
    ci = np.argwhere((c.min(-1) < 0) & (c.max(-1) > -0.9 * h))
    for s in (2, 3):
        t = time.perf_counter()
        ts = np.linspace(0, 1, s + 1)
        off = np.stack(np.meshgrid(ts, ts, ts, indexing="ij"), -1).reshape(-1, 3)
        off = off[~np.isin(off, [0, 1]).all(1)]
        q = (ci[:, None, :] + off[None]).reshape(-1, 3)
        fq = np.clip(H.field_at(sds, hull.origin + q * h, 2), -2 * h, 2 * h)
        interp = pl_interp(F, q)
        te = time.perf_counter() - t
        corners = tet_corners(F, q)
        for eps in (0.0, 0.1, 0.2, 0.3):
            need = np.where(fq >= -eps * h, np.minimum(fq, 0) - interp, 0)
            k = need > 0
            D = np.zeros_like(F)
            for cv in corners:  # raise the 4 corners of each short sub-sample's tet
                np.maximum.at(D, tuple(cv[k].T), need[k])
            report(
                f"mt+sag(s={s}, eps={eps})",
                marching_tets(F + D, hull.origin, h),
                f"({len(q)} sub-samples, {te:.1f} s)",
            )


def tet_corners(F, q):
    """The four grid corners ``4 x (n, 3)`` of the Kuhn tet holding each ``q (n, 3)``."""
    base = np.minimum(np.floor(q).astype(int), np.array(F.shape) - 2)
    order = np.argsort(-(q - base), axis=1, kind="stable")
    out = [base.copy()]
    v = base.copy()
    for k in range(3):
        v[np.arange(len(v)), order[:, k]] += 1
        out.append(v.copy())
    return out


if __name__ == "__main__":
    main()
