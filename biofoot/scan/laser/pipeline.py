"""``biofoot scan laser MANIFEST.toml``: laser-stripe frames -> sub-pixel stripe centres ->
light plane (given, or calibrated from a flat target at known poses) -> triangulation ->
sweep into the object frame -> points.ply, mesh.ply/stl (profiles stitched frame to
frame), stripes.png, summary.json.

Manifest tables: ``[images] files``; ``[calibration] file, keys`` (camera FileStorage);
``[stripe] min_peak, saturation, max_saturated_px, half_window, gap_px,
double_peak_ratio, method``; ``[sweep] kind = "linear" (step_mm, start_mm, direction) |
"turntable" (step_deg, axis_point, axis_dir), allow_empty``; ``[laser] plane = [nx, ny,
nz, d]`` or ``[[laser.targets]] image, plane``; ``[surface] max_edge_mm``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from biofoot.config import Table
from biofoot.errors import ConfigError, InputError
from biofoot.scan import calibio, surface
from biofoot.scan.camera import Camera
from biofoot.scan.laser import geometry as geo
from biofoot.scan.laser.stripe import centres
from biofoot.scan.views import ManifestReader, check_camera, read_image


def _plane(v, where):
    if not isinstance(v, list) or len(v) != 4 or not all(isinstance(x, int | float) for x in v):
        raise ConfigError(f"{where}: expected [nx, ny, nz, d] (n . X = d, mm), got {v!r}")
    n = np.asarray(v[:3], float)
    if np.linalg.norm(n) == 0:
        raise ConfigError(f"{where}: the plane normal is zero")
    s = np.linalg.norm(n)
    return n / s, float(v[3]) / s


def load(path, root=None) -> dict:
    """Parse and check a laser manifest into a dict of checked values."""
    rd = ManifestReader(path, root)
    path = rd.path
    frames, _ = rd.images()
    ct = rd.section("calibration")
    cal = ct.path("file")
    keys = ct.raw("keys", {})
    unknown = sorted(set(keys) - set(calibio.CAMERA_KEYS)) if isinstance(keys, dict) else ["?"]
    if unknown:
        raise ConfigError(f"{path} [calibration] keys: unknown role(s) {unknown}")
    ct.done()
    st = rd.section("stripe", optional=True)
    pos = {"check": lambda v: v > 0, "expect": "> 0"}
    stripe = {
        "min_peak": st.number("min_peak", 40.0, **pos),
        "saturation": st.number("saturation", 255.0, **pos),
        "max_saturated_px": st.number(
            "max_saturated_px", 2, integer=True, check=lambda v: v >= 0, expect=">= 0"
        ),
        "half_window": st.number("half_window", 4, integer=True, **pos),
        "gap_px": st.number("gap_px", 6, integer=True, **pos),
        "double_peak_ratio": st.number("double_peak_ratio", 0.5, **pos),
        "method": st.string("method", "gaussian", choices=("gaussian", "com")),
    }
    st.done()
    wt = rd.section("sweep")
    kind = wt.string("kind", choices=("linear", "turntable"))
    sweep = {"kind": kind, "allow_empty": wt.boolean("allow_empty", False)}
    if kind == "linear":
        sweep.update(
            step=wt.number("step_mm", **pos),
            start=wt.number("start_mm", 0.0),
            direction=wt.vector("direction", 3),
        )
    else:
        sweep.update(
            step=wt.number("step_deg"),
            axis_point=wt.vector("axis_point", 3),
            axis_dir=wt.vector("axis_dir", 3),
        )
    wt.done()
    lt = rd.section("laser")
    if lt.has("plane") == lt.has("targets"):
        raise ConfigError(f"{path} [laser]: give exactly one of 'plane' or [[laser.targets]]")
    laser = {}
    if lt.has("plane"):
        laser["plane"] = _plane(lt.raw("plane"), f"{path} [laser] plane")
    else:
        tg = lt.raw("targets")
        if not isinstance(tg, list) or not tg:
            raise ConfigError(f"{path} [[laser.targets]]: expected tables with image and plane")
        laser["targets"] = []
        for k, row in enumerate(tg):
            tt = Table(row, f"{path} [[laser.targets]] #{k + 1}", rd.base)
            laser["targets"].append(
                (tt.path("image", must_exist=True), _plane(tt.raw("plane"), f"{tt.where} plane"))
            )
            tt.done()
    lt.done()
    ft = rd.section("surface", optional=True)
    max_edge = ft.number("max_edge_mm", 10.0, **pos)
    ft.done()
    rd.done()
    return {
        "path": path,
        "frames": frames,
        "calibration": cal,
        "keys": keys,
        "stripe": stripe,
        "sweep": sweep,
        "laser": laser,
        "max_edge": max_edge,
    }


def _stripe(path: Path, params: dict, cam: Camera, manifest: Path):
    img = read_image(path, str(manifest))
    check_camera(cam.size, cam.K, (img.shape[1], img.shape[0]), f"{path}")
    return img, *centres(img, **params)


def run(manifest, out_dir, *, root=None) -> dict:
    """Reconstruct a laser sweep; writes the outputs, returns the summary."""
    m = manifest if isinstance(manifest, dict) else load(manifest, root)
    out = Path(out_dir)
    times = {}
    K, dist, R, tv, size = calibio.read_camera(m["calibration"], m["keys"])
    if size is None:
        size = (int(2 * K[0, 2] + 1), int(2 * K[1, 2] + 1))
    cam = Camera(K, size, R, tv, dist)
    t0 = time.perf_counter()
    summary = {"scanner": "laser", "frames": len(m["frames"])}
    if "plane" in m["laser"]:
        plane = m["laser"]["plane"]
    else:
        tg = m["laser"]["targets"]
        stripes = [_stripe(p, m["stripe"], cam, m["path"])[1] for p, _ in tg]
        n, d, rms, _ = geo.calibrate_plane(
            cam, stripes, [pl for _, pl in tg], [str(p) for p, _ in tg]
        )
        plane = (n, d)
        summary["plane_fit_rms_mm"] = rms
    times["light_plane"] = round(time.perf_counter() - t0, 4)
    summary["light_plane"] = [*np.round(plane[0], 9).tolist(), round(plane[1], 6)]
    t0 = time.perf_counter()
    cols = cam.size[0]
    grid = np.full((len(m["frames"]), cols, 3), np.nan)
    rejected = dict.fromkeys(("no_peak", "saturated", "double_peak"), 0)
    shown = []
    sw = m["sweep"]
    for k, f in enumerate(m["frames"]):
        img, v, rej = _stripe(f, m["stripe"], cam, m["path"])
        for r, c in rej.items():
            rejected[r] += c
        ok = np.isfinite(v)
        if not ok.any():
            if not sw["allow_empty"]:
                raise InputError(
                    f"{f}: no laser stripe in this frame "
                    "(set [sweep] allow_empty = true to skip such frames)"
                )
            continue
        uv = np.column_stack([np.nonzero(ok)[0], v[ok]])
        X = geo.ray_plane(cam, uv, plane)
        if sw["kind"] == "linear":
            X = geo.linear_sweep(X, k, sw["step"], sw["direction"], sw["start"])
        else:
            X = geo.turntable_sweep(X, k, sw["step"], sw["axis_point"], sw["axis_dir"])
        grid[k, ok] = X
        if len(shown) < 8 and k % max(1, len(m["frames"]) // 8) == 0:
            shown.append((img, v))
    times["stripes+triangulate"] = round(time.perf_counter() - t0, 4)
    valid = np.isfinite(grid).all(axis=2)
    pts = grid[valid]
    mesh = _stitch(grid, valid, m["max_edge"])
    _stripes_png(out / "stripes.png", shown)
    summary.update(
        points=len(pts),
        rejected_columns=rejected,
        faces=0 if mesh is None else len(mesh.faces),
        timing_s=times,
    )
    return surface.write_outputs(out, pts, mesh, summary, m["path"])


def _stitch(grid: np.ndarray, valid: np.ndarray, max_edge: float):
    """Triangles between neighbouring columns of consecutive profiles (a range grid)."""
    import trimesh

    nf, nc = valid.shape
    idx = np.full((nf, nc), -1)
    idx[valid] = np.arange(valid.sum())
    a, b = idx[:-1, :-1], idx[:-1, 1:]
    c, d = idx[1:, :-1], idx[1:, 1:]
    tris = np.concatenate(
        [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    )
    tris = tris[(tris >= 0).all(axis=1)]
    pts = grid[valid]
    if not len(tris):
        return None
    e = np.linalg.norm(pts[tris] - pts[np.roll(tris, 1, axis=1)], axis=2).max(axis=1)
    tris = tris[e <= max_edge]
    return trimesh.Trimesh(pts, tris, process=False) if len(tris) else None


def _stripes_png(path: Path, shown) -> None:
    """A few frames with their stripe centres (red)."""
    import cv2

    from biofoot.io.atomic import atomic_path

    if not shown:
        return
    tiles = []
    for img, v in shown:
        im = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
        ok = np.isfinite(v)
        im[np.round(v[ok]).astype(int), np.nonzero(ok)[0]] = (0, 0, 255)
        tiles.append(im)
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + 4]) for i in range(0, len(tiles), 4)]
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), np.vstack(rows))
