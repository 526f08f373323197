"""The four scanners on the same virtual foot (docs/scan.md comparison table).

Each virtual rig renders its raw images of the same foot-sized solid with the noise stated in
docs/scan.md, the scanner's own route reconstructs it, and ``biofoot.scan.compare`` scores
the result against the exact surface. Repeatability: five re-scans with the foot re-posed
(rotated about z by a few degrees and shifted), std of each dimension.

    PYTHONPATH=. python benchmarks/scan_compare.py [--out out/bench/scan_compare] [--quick]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def _posed(solid, k):
    m = solid.copy()
    if k:
        from scipy.spatial.transform import Rotation

        rng = np.random.default_rng(k)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("z", rng.uniform(-5, 5), degrees=True).as_matrix()
        T[:2, 3] = rng.uniform(-5, 5, 2)
        m.apply_transform(T)
    return m


def scan_silhouette(solid, folder):
    from biofoot.scan.silhouette import pipeline
    from biofoot.scan.virtual import views

    cams = views.ring(12, size=(320, 240), fov_deg=32.0)
    cams += views.ring(6, size=(320, 240), fov_deg=32.0, height=-250.0, start_deg=30.0)
    man = views.write_silhouette_dataset(folder, solid, cams, voxel=QUICK.get("voxel", 1.0))
    pipeline.run(man, folder / "out")
    return folder / "out" / "mesh.ply"


def scan_stereo(solid, folder):
    from biofoot.scan.stereo import pipeline
    from biofoot.scan.virtual import markers, views

    size = QUICK.get("stereo_size", (400, 300))
    cams = views.ring(12, size=size, fov_deg=34.0, radius=500, height=350)
    # a second, low ring sees the toe, the heel and the sides (the upper ring alone sees the
    # top only: length 182 mm of 250)
    cams += views.ring(12, size=size, fov_deg=34.0, radius=500, height=60, start_deg=15.0)
    mk = markers.marker_points(solid, 300, min_z=solid.bounds[0][2] + 10)
    man = markers.write_marker_dataset(folder, solid, cams, mk)
    pipeline.run(man, folder / "out")
    return folder / "out" / "points.ply"


def scan_mirrors(solid, folder):
    """Two snapshots of the foot between two mirrors (the example's rigs, 480 x 360 px)."""
    import importlib.util

    from biofoot.scan.silhouette import mirrors_pipeline
    from biofoot.scan.virtual import mirrors

    path = Path(__file__).resolve().parents[1] / "examples" / "scan_mirrors.py"
    spec = importlib.util.spec_from_file_location("scan_mirrors", path)
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    m = solid.copy()
    m.apply_translation((260.0, 0.0, 0.0))  # 260 mm out on the wedge's bisector
    man = mirrors.write_mirror_dataset(folder, m, ex.rigs(), voxel=QUICK.get("voxel", 1.0))
    mirrors_pipeline.run(man, folder / "out")
    return folder / "out" / "mesh.ply"


def scan_laser(solid, folder):
    """Two cameras, one on each side of the light sheet (toe and heel ends: one camera
    alone sees the slopes facing it only), each calibrated and swept on its own; one cloud."""
    import dataclasses

    import trimesh

    from biofoot.scan.camera import Camera, look_at
    from biofoot.scan.laser import pipeline
    from biofoot.scan.virtual import laser

    scene = trimesh.util.concatenate([solid, laser.stage()])
    rig = laser.standard_rig(size=QUICK.get("laser_size", (320, 240)))
    R, t = look_at((-260.0, 0.0, 480.0), (0.0, 0.0, 30.0), up=(0.0, 0.0, 1.0))
    other = dataclasses.replace(rig, cam=Camera(rig.cam.K, rig.cam.size, R, t))
    step = 1.37 * QUICK.get("laser_coarser", 4)  # thesis: 1.37 mm slice spacing; coarser here
    frames = int(np.ceil(270.0 / step))
    from biofoot.scan.cloud import PointCloud, read_ply, write_ply

    clouds = []
    for j, r in enumerate((rig, other)):
        sub = folder / f"camera_{j}"
        man = laser.write_laser_dataset(sub, scene, r, frames=frames, step=step, start=-135.0)
        pipeline.run(man, sub / "out")
        clouds.append(read_ply(sub / "out" / "points.ply").points)
    write_ply(folder / "points.ply", PointCloud(np.vstack(clouds)))
    return _above_stage(folder / "points.ply", folder / "foot_points.ply")


def scan_fpp(solid, folder):
    from biofoot.scan import fpp
    from biofoot.scan.virtual import fringe, rig, synth

    lo, hi = solid.bounds
    c = (lo + hi) / 2
    cam, proj = rig.thesis_rig(QUICK.get("fpp_size", (640, 480)), target=(c[0], c[1], lo[2]))
    scene = [fringe.Plane((0.0, 0.0, lo[2] - 0.01)), fringe.Mesh(solid)]
    imgs, _ = synth.capture(scene, cam, proj)
    man = synth.write_dataset(folder, imgs, cam, proj)
    fpp.run(man, folder / "out")  # procam points are in the camera frame: back to the world
    from biofoot.scan.cloud import PointCloud, read_ply, write_ply

    p = (read_ply(folder / "out" / "points.ply").points - cam.t) @ cam.R
    write_ply(folder / "world_points.ply", PointCloud(p))
    return _above_stage(folder / "world_points.ply", folder / "foot_points.ply", lo[2] + 1.0)


def _above_stage(src, dst, z0=1.0):
    from biofoot.scan.cloud import PointCloud, read_ply, write_ply

    p = read_ply(src).points
    write_ply(dst, PointCloud(p[p[:, 2] > z0]))
    return dst


#: lighter rigs for ``--quick`` (repeatability runs): silhouette 2 mm voxels, stereo 256 x 192
#: px, laser 256 x 192 px at 10 x the thesis slice spacing, FPP 320 x 240 px
QUICK_RIGS = {
    "voxel": 2.0,
    "stereo_size": (256, 192),
    "laser_size": (256, 192),
    "laser_coarser": 10,
    "fpp_size": (320, 240),
}
QUICK: dict = {}

SCANNERS = {
    "stereo": scan_stereo,
    "silhouette": scan_silhouette,
    "mirrors": scan_mirrors,
    "laser": scan_laser,
    "fpp": scan_fpp,
}


def main():
    from biofoot.scan import compare
    from biofoot.scan.virtual.views import foot_solid

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/bench/scan_compare")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", nargs="*", default=list(SCANNERS), choices=list(SCANNERS))
    ap.add_argument("--quick", action="store_true", help="lighter rigs (QUICK_RIGS)")
    args = ap.parse_args()
    if args.quick:
        QUICK.update(QUICK_RIGS)
    out = Path(args.out)
    solid = foot_solid()
    solid.apply_translation((0, 0, -solid.bounds[0][2]))  # resting on z = 0
    scanners = {n: f for n, f in SCANNERS.items() if n in args.only}
    rows = {name: [] for name in scanners}
    for k in range(args.repeats):  # every scanner once before any repeat
        posed = _posed(solid, k)
        for name, fn in scanners.items():
            t = time.perf_counter()
            path = fn(posed, out / name / f"pose_{k}")
            pts, _ = compare.load_points(path)
            row, _ = compare.compare_one(pts, posed)
            row["seconds"] = time.perf_counter() - t
            rows[name].append(row)
            print(name, k, {a: round(b, 3) for a, b in row.items()}, flush=True)
            (out / "rows.json").write_text(json.dumps(rows, indent=1))
    results = {
        n: {"first": r[0], "repeatability": compare.repeatability(r)} for n, r in rows.items()
    }
    ref = compare.dimensions(
        np.asarray(solid.vertices), compare.foot_frame(np.asarray(solid.vertices))
    )
    print(compare.table(ref, {n: r["first"] for n, r in results.items()}))
    text = compare.table(
        ref,
        {n: r["first"] for n, r in results.items()},
        repeat={n: r["repeatability"] for n, r in results.items()},
    )
    print(text)
    (out / "table.md").write_text(text)
    for n, r in results.items():
        rep = r["repeatability"]
        print(n, " ".join(f"{k} {v['mean']:.1f} +/- {v['std']:.2f}" for k, v in rep.items()))
    (out / "results.json").write_text(json.dumps({"reference": ref, **results}, indent=1))


if __name__ == "__main__":
    main()
