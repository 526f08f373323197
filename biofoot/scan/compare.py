"""Scans against a reference surface: ICP registration, signed distances, foot dimensions
(thesis Tables 2.1-2.6 form) and repeatability.

``biofoot scan compare REF SCAN...`` writes ``compare.json``, ``compare.md`` (the table),
one signed-distance map per scan (``<scan>_distance.png``, plantar and medial views) and
``histogram.png``.

Dimensions are measured in the reference's principal frame (length along the first
principal axis, width along the second, height along the third; the forefoot is the wider
half): foot length and width are the extents, ball girth is the perimeter of the convex
hull of the section 0.7 L from the heel (a tape measure spans the concavities). A scan is
cut at the reference's ball section (not at 0.7 of its own, possibly partial, length), and
its girth is reported only where the section closes around the foot (no angular gap wider
than :data:`MAX_GAP_DEG` about the section's centre): the hull of a partial section (one
side, the upper half) is a chord-closed arc, not a girth.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.io.atomic import write_json, write_text

log = logging.getLogger(__name__)

MAX_POINTS = 20000  # scan points compared (evenly strided) - distances are O(n) closest points
BALL_FRACTION = 0.7  # ball section, fraction of foot length from the heel
SLAB_MM = 1.5  # half-thickness of the section slab, mm
MAX_GAP_DEG = 60.0  # widest angular gap (about the section's centre) of a closed section
WITHIN_MM = (0.5, 1.0, 2.0)


def load_points(path: str | os.PathLike[str]):
    """Vertices ``(n, 3)`` mm of a mesh or point cloud (STL/PLY/OBJ) and the mesh or None."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: scan file not found")
    try:
        g = trimesh.load(str(path))
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise InputError(f"{path}: not a readable mesh or point cloud ({exc})") from exc
    if isinstance(g, trimesh.Scene):
        g = g.dump(concatenate=True)
    pts = np.asarray(g.vertices, float)
    if len(pts) < 10:
        raise InputError(f"{path}: only {len(pts)} points")
    return pts, g if isinstance(g, trimesh.Trimesh) and len(g.faces) else None


def foot_frame(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid ``(3,)`` and axes ``(3, 3)`` (rows: length, width, height) of a foot."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    ax = vt.copy()
    s = (points - c) @ ax[0]
    w = (points - c) @ ax[1]
    fore = s > 0
    if np.ptp(w[fore]) < np.ptp(w[~fore]):  # forefoot (wider half) at +length
        ax[0] = -ax[0]
    if ax[2] @ np.cross(ax[0], ax[1]) < 0:
        ax[1] = -ax[1]
    return c, ax


def dimensions(points: np.ndarray, frame, *, ball_at: float | None = None) -> dict:
    """Foot length, width, height and ball girth (mm) of ``points`` in ``frame``.

    ``ball_at``: position (mm along the frame's length axis) of the ball section; default
    :data:`BALL_FRACTION` of the points' own length from the heel. The girth is NaN where
    the section has fewer than three points or does not close around the foot.
    """
    from scipy.spatial import ConvexHull

    c, ax = frame
    q = (points - c) @ ax.T
    lo, hi = q.min(axis=0), q.max(axis=0)
    s_ball = lo[0] + BALL_FRACTION * (hi[0] - lo[0]) if ball_at is None else float(ball_at)
    sec = q[np.abs(q[:, 0] - s_ball) <= SLAB_MM][:, 1:]
    girth = float("nan")
    if len(sec) >= 3 and section_gap_deg(sec) <= MAX_GAP_DEG:
        girth = float(ConvexHull(sec).area)  # 2-D hull "area" is its perimeter
    return {
        "length_mm": float(hi[0] - lo[0]),
        "width_mm": float(hi[1] - lo[1]),
        "height_mm": float(hi[2] - lo[2]),
        "ball_girth_mm": girth,
        "ball_at_mm": float(s_ball),
    }


def section_gap_deg(sec: np.ndarray) -> float:
    """Widest angular gap (degrees) between the points ``(n, 2)`` mm of a section, seen from
    the centre of their bounding box (a closed outline: small; an arc: > 90)."""
    d = sec - (sec.min(axis=0) + sec.max(axis=0)) / 2
    a = np.sort(np.arctan2(d[:, 1], d[:, 0]))
    gaps = np.diff(np.concatenate([a, a[:1] + 2 * np.pi]))
    return float(np.degrees(gaps.max()))


ICP_POINTS = 2000  # scan points driving the registration
REF_SAMPLES = 200_000  # dense reference samples with normals (spacing well under 1 mm)


def reference_samples(reference, n: int = REF_SAMPLES, seed: int = 0):
    """Points ``(n, 3)`` and outward normals on the reference, with their KD-tree."""
    import trimesh
    from scipy.spatial import cKDTree

    p, f = trimesh.sample.sample_surface(reference, n, seed=seed)
    p = np.vstack([np.asarray(reference.vertices), p])
    nv = np.asarray(reference.vertex_normals)
    nrm = np.vstack([nv, reference.face_normals[f]])
    return p, nrm, cKDTree(p)


def register(points: np.ndarray, ref_samples, *, iterations: int = 40, tol: float = 1e-4):
    """Rigid point-to-point ICP (KD-tree + Kabsch) of ``points`` onto the reference samples,
    started from the principal frames (both length directions tried); stops when the mean
    squared distance changes by less than ``tol`` (relative).

    Returns the 4x4 transform scan -> reference.
    """
    rp, _, tree = ref_samples
    cs, axs = foot_frame(points)
    cr, axr = foot_frame(rp)
    sub = points[:: max(1, len(points) // ICP_POINTS)]
    best = None
    for flip in (np.eye(3), np.diag([-1.0, -1.0, 1.0])):  # the length axis may be reversed
        R = axr.T @ flip @ axs
        t = cr - R @ cs
        prev = np.inf
        for _ in range(iterations):
            q = sub @ R.T + t
            d, k = tree.query(q)
            keep = d <= max(3 * np.median(d), 1e-9)
            a, b = q[keep], rp[k[keep]]
            ca, cb = a.mean(axis=0), b.mean(axis=0)
            u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
            D = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
            dR = vt.T @ D @ u.T
            R, t = dR @ R, dR @ (t - ca) + cb
            err = float(np.mean(d**2))
            if prev - err < tol * err:  # relative change of the mean squared distance
                break
            prev = err
        if best is None or err < best[0]:
            best = (err, R, t)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = best[1], best[2]
    return T


def signed_distances(points: np.ndarray, ref_samples) -> np.ndarray:
    """Distance (mm) of points to the reference surface, positive outside (point-to-plane
    on the nearest dense reference sample)."""
    rp, nrm, tree = ref_samples
    _, k = tree.query(points)
    return np.einsum("ij,ij->i", points - rp[k], nrm[k])


def compare_one(
    points: np.ndarray, reference, *, icp: bool = True, samples=None
) -> tuple[dict, np.ndarray]:
    """Statistics of one scan vs the reference mesh; returns (row, (n, 4) registered points
    and signed distances). ``samples``: :func:`reference_samples` of it, reused."""
    samples = samples if samples is not None else reference_samples(reference)
    pts = points[:: max(1, len(points) // MAX_POINTS)]
    T = register(pts, samples) if icp else np.eye(4)
    reg = pts @ T[:3, :3].T + T[:3, 3]
    d = signed_distances(reg, samples)
    ad = np.abs(d)
    ref_pts = np.asarray(reference.vertices)
    frame = foot_frame(ref_pts)
    ball_at = dimensions(ref_pts, frame)["ball_at_mm"]  # the reference's ball section
    row = {
        "points": len(pts),
        "mean_mm": float(d.mean()),
        "std_mm": float(d.std()),
        "p95_abs_mm": float(np.percentile(ad, 95)),
        **{f"within_{w:g}_mm_pct": float(100 * (ad <= w).mean()) for w in WITHIN_MM},
        **dimensions(reg, frame, ball_at=ball_at),
    }
    return row, np.column_stack([reg, d])


def repeatability(rows: list[dict]) -> dict:
    """Standard deviation of each dimension over re-scans (thesis form: mean +- std).

    Scans without a value (NaN: a ball section with fewer than three points) are left out;
    ``n`` says how many re-scans gave one."""
    out = {}
    for k in DIMENSIONS:
        v = np.array([r[k] for r in rows], float)
        v = v[np.isfinite(v)]
        out[k] = {
            "mean": float(v.mean()) if v.size else float("nan"),
            "std": float(v.std(ddof=1)) if v.size > 1 else 0.0 if v.size else float("nan"),
            "n": int(v.size),
        }
    return out


DIMENSIONS = ("length_mm", "width_mm", "height_mm", "ball_girth_mm")


def _dim(r: dict, k: str, rep: dict | None) -> str:
    if rep is None:
        return f"{r[k]:.1f}" if np.isfinite(r[k]) else "–"
    d = rep[k]
    if not d["n"]:
        return "–"
    most = max(v["n"] for v in rep.values())
    return f"{d['mean']:.1f} ± {d['std']:.2f}" + (f" (n = {d['n']})" if d["n"] < most else "")


def table(ref_dims: dict, rows: dict[str, dict], repeat: dict[str, dict] | None = None) -> str:
    """Markdown table: deviation statistics and dimensions of every scan vs the reference.

    ``repeat`` (scan name -> :func:`repeatability`) turns the dimension columns into mean +-
    std over the re-scans (thesis form); the deviation columns stay those of ``rows``."""
    what = " (mean ± std over re-scans)" if repeat else ""
    head = (
        "| scan | points | mean mm | std mm | p95 mm | <=0.5 % | <=1 % | <=2 % | length mm"
        f"{what} | width mm{what} | ball girth mm{what} |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| reference | | | | | | | | {ref_dims['length_mm']:.1f} | {ref_dims['width_mm']:.1f} "
        f"| {ref_dims['ball_girth_mm']:.1f} |"
    ]
    for name, r in rows.items():
        rep = repeat.get(name) if repeat else None
        lines.append(
            f"| {name} | {r['points']} | {r['mean_mm']:+.2f} | {r['std_mm']:.2f} | "
            f"{r['p95_abs_mm']:.2f} | {r['within_0.5_mm_pct']:.0f} | {r['within_1_mm_pct']:.0f} "
            f"| {r['within_2_mm_pct']:.0f} | {_dim(r, 'length_mm', rep)} | "
            f"{_dim(r, 'width_mm', rep)} | {_dim(r, 'ball_girth_mm', rep)} |"
        )
    return head + "\n".join(lines) + "\n"


def repeat_table(rep: dict, n: int) -> str:
    """Markdown: each dimension of ``n`` re-scans as mean ± std (:func:`repeatability`)."""
    cells = " | ".join(
        f"{rep[k]['mean']:.1f} ± {rep[k]['std']:.2f}" if rep[k]["n"] else "–" for k in DIMENSIONS
    )
    return (
        "| re-scans | length mm | width mm | height mm | ball girth mm |\n|---|---|---|---|---|\n"
        f"| {n} | {cells} |\n"
    )


def run(reference, scans, out_dir, *, icp: bool = True, rescans: bool = False) -> str:
    """``biofoot scan compare``: writes compare.json, compare.md, PNGs; returns the table.

    ``rescans``: the scans are re-scans of one object; the repeatability of each dimension
    (mean ± std, thesis form) is added to the table and to compare.json."""
    ref_pts, ref = load_points(reference)
    if ref is None:
        raise InputError(f"{reference}: the reference must be a mesh with faces")
    out = Path(out_dir)
    frame = foot_frame(ref_pts)
    ref_dims = dimensions(ref_pts, frame)
    rows, dists = {}, {}
    samples = reference_samples(ref)
    for s in scans:
        name = Path(s).stem if Path(s).stem not in rows else str(s)
        pts, _ = load_points(s)
        rows[name], dists[name] = compare_one(pts, ref, icp=icp, samples=samples)
        log.info("compare %s: %s", name, rows[name])
    for name, pd in dists.items():
        distance_png(out / f"{name}_distance.png", pd, frame, f"{name}: signed distance")
    histogram_png(out / "histogram.png", dists)
    text = table(ref_dims, rows)
    result = {"reference": str(reference), "reference_dimensions": ref_dims, "scans": rows}
    if rescans:
        rep = repeatability(list(rows.values()))
        text += "\n" + repeat_table(rep, len(rows))
        result["repeatability"] = rep
    write_json(out / "compare.json", result)
    write_text(out / "compare.md", text)
    return text


def distance_figure(pd: np.ndarray, frame, title: str = ""):
    """Plantar and medial views of the registered points coloured by signed distance (mm).

    The colour range is symmetric and taken from the data
    (:func:`biofoot.viz.rules.colour_range`); a clipped side is marked on the colour bar.

    Parameters
    ----------
    pd : (n, 4) float
        Registered points (mm) and their signed distance to the reference (mm).
    frame : (c, axes)
        Foot frame of :func:`foot_frame`: centre (3,) and axes (3, 3) (length, width, height).
    title : str
        Figure title.
    """
    from biofoot.viz import rules

    c, ax = frame
    pd = np.asarray(pd, float)
    q = (pd[:, :3] - c) @ ax.T
    rng = rules.colour_range(pd[:, 3], symmetric=True)
    fig, axs = rules.new_figure(10, 4.0, ncols=2)
    views = (
        ((0, 1), "plantar", "length (mm)", "width (mm)"),
        ((0, 2), "medial", "length (mm)", "height (mm)"),
    )
    for a, ((i, j), name, xl, yl) in zip(axs, views, strict=True):
        order = np.argsort(q[:, 3 - i - j]) if (i, j) == (0, 1) else np.argsort(q[:, 1])
        sc = a.scatter(
            q[order, i],
            q[order, j],
            c=pd[order, 3],
            s=2,
            cmap="coolwarm",
            vmin=rng.vmin,
            vmax=rng.vmax,
        )
        a.set_aspect("equal")
        a.set_title(name)
        a.set(xlabel=xl, ylabel=yl)
    rules.colour_bar(
        fig, sc, axs, rng, "signed distance to reference", "mm", location="bottom", shrink=0.6
    )
    if title:
        fig.suptitle(title)
    return fig


def distance_png(path: Path, pd: np.ndarray, frame, title: str = "") -> Path:
    """Write :func:`distance_figure` to ``path`` (PNG, atomically, rule-checked)."""
    from biofoot.viz import rules

    return rules.save(distance_figure(pd, frame, title), path)


def histogram_figure(dists: dict[str, np.ndarray]):
    """Histogram of the signed distances of every scan (mm), over a symmetric range taken
    from the data (:func:`biofoot.viz.rules.colour_range`); values beyond it, if any, are
    counted in the outer bins and the axis label says so.

    Parameters
    ----------
    dists : dict
        scan name -> (n, 4) registered points (mm) and signed distances (mm).
    """
    from biofoot.viz import rules

    allv = np.concatenate([np.asarray(pd, float)[:, 3] for pd in dists.values()])
    rng = rules.colour_range(allv, symmetric=True)
    fig, a = rules.new_figure(6.4, 4.0)
    bins = np.linspace(rng.vmin, rng.vmax, 61)
    for name, pd in dists.items():
        v = np.asarray(pd, float)[:, 3]
        v = v[np.isfinite(v)]
        a.hist(np.clip(v, rng.vmin, rng.vmax), bins=bins, histtype="step", label=name, density=True)
    xl = "signed distance to reference (mm)"
    if rng.clipped_low or rng.clipped_high:
        ext = [f"min {rng.data_min:.4g}"] * rng.clipped_low + [f"max {rng.data_max:.4g}"] * (
            rng.clipped_high
        )
        xl += (
            f"\nbins {rng.vmin:.4g} to {rng.vmax:.4g} ({rng.basis});"
            f"\n{', '.join(ext)} clipped into the outer bins"
        )
    a.set_xlabel(xl)
    a.set_ylabel("density (1/mm)")
    a.legend(fontsize=7)
    return fig


def histogram_png(path: Path, dists: dict[str, np.ndarray]) -> Path:
    """Write :func:`histogram_figure` to ``path`` (PNG, atomically, rule-checked)."""
    from biofoot.viz import rules

    return rules.save(histogram_figure(dists), path)
