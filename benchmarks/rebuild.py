"""Benchmark and acceptance table of the bone-axis loft rebuild (issue 4).

Run: ``.venv/bin/python benchmarks/rebuild.py [BONES_DIR] [--spacing 1] [--out DIR]
[--bones talus calcaneus ...] [--capsules] [--no-refine]``. Without ``BONES_DIR`` the phantom's
bones are used. Prints, per bone, the share of surface within ±0.3 mm and max |d| both ways,
RMS, the volume error, the sections (regular planes + added half-way planes), the multi-loop
planes, the self-intersecting triangles of the loft's own tessellation and, for the fold-free
mesher surface, its self-intersecting triangles and rms / 99th-percentile distance (mm) to the
solid, the STEP round trip (with
``--out``) and the time (section + fit + solid + tessellation + report);
targets: >= 97 %, <= 2.5 mm, <= 0.5 %, <= 10 s per bone on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ACCEPT = ("talus", "calcaneus", *(f"metatarsal_{i}" for i in range(1, 6)))


def phantom_bones() -> dict:
    from biofoot.imaging import make_phantom
    from biofoot.imaging.surfaces import mask_surface

    ph = make_phantom(seed=0)
    return {n: mask_surface(ph.labels == k, ph.volume.affine, name=n) for k, n in ph.names.items()}


def folder_bones(folder: Path) -> dict:
    import trimesh

    skip = {"skin"}
    return {
        p.stem: trimesh.load(p, force="mesh")
        for p in sorted(folder.glob("*.stl"))
        if p.stem not in skip and not p.stem.startswith("phalanges")
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("bones_dir", nargs="?")
    ap.add_argument("--spacing", type=float, default=1.0)
    ap.add_argument("--out", help="also write STEP/STL/PNG and deviation.json here")
    ap.add_argument("--bones", nargs="*", help="only these bones")
    ap.add_argument("--capsules", action="store_true", help="also build the capsules")
    ap.add_argument(
        "--no-refine", action="store_true", help="regular planes only (no half-way planes)"
    )
    args = ap.parse_args()
    from biofoot.errors import BiofootError
    from biofoot.geometry import make_capsules, rebuild_bone, write_rebuild
    from biofoot.geometry.checks import self_intersections

    bones = folder_bones(Path(args.bones_dir)) if args.bones_dir else phantom_bones()
    # warm-up on a small ellipsoid: loads the compiled libraries (OpenCASCADE, VTK, MeshFix)
    # once, outside the per-bone times
    import trimesh

    warm = trimesh.creation.icosphere(subdivisions=3, radius=6.0)
    warm.apply_scale((2.0, 1.0, 1.0))
    rebuild_bone(warm, args.spacing, name="warm-up")
    if args.bones:
        bones = {k: v for k, v in bones.items() if k in args.bones}
    print(
        f"{'bone':24s} {'o→r ±0.3':>9s} {'r→o ±0.3':>9s} {'max o→r':>7s} {'max r→o':>7s} "
        f"{'rms':>6s} {'dV %':>7s} {'planes':>7s} {'multi':>5s} {'self-x':>6s} {'mesher':>14s} "
        f"{'step %':>7s} "
        f"{'time s':>6s} {'cpu s':>5s}  accept"
    )
    rows, rebuilt = {}, {}
    for name, mesh in bones.items():
        t0 = time.perf_counter()
        try:
            rb = rebuild_bone(mesh, args.spacing, name=name, refine=not args.no_refine)
            dt = time.perf_counter() - t0
            r = write_rebuild(rb, args.out) if args.out else rb.report
            # the loft's own tessellation folds at ledges: counted here, outside the timing (the
            # mesher gets the fold-free surface, whose count is in the report)
            loft_x = self_intersections(rb.loft_mesh.vertices, rb.loft_mesh.faces)
        except BiofootError as exc:
            print(f"{name:24s} failed: {exc}")
            continue
        rebuilt[name] = rb.mesh
        a, b = r["original_to_rebuilt"], r["rebuilt_to_original"]
        ok = (
            min(a["within_0.3mm"], b["within_0.3mm"]) >= 0.97
            and r["max_abs_mm"] <= 2.5
            and abs(r["volume_error_pct"]) <= 0.5
        )
        flag = ("PASS" if ok else "FAIL") if name in ACCEPT else ("ok" if ok else "-")
        step = r.get("step_roundtrip", {}).get("error_pct", float("nan"))
        ms = r["mesher_surface"]
        planes = f"{r['planes']}+{r['refined_planes']}"
        print(
            f"{name:24s} {100 * a['within_0.3mm']:8.2f}% {100 * b['within_0.3mm']:8.2f}% "
            f"{a['max_abs_mm']:7.2f} {b['max_abs_mm']:7.2f} {r['rms_mm']:6.3f} "
            f"{r['volume_error_pct']:+7.3f} {planes:>7s} {r['multi_loop_planes']:5d} "
            f"{loft_x:6d} "
            f"{ms['self_intersecting_triangles']:3d} {ms['distance_to_solid_rms_mm']:.3f}/"
            f"{ms['distance_to_solid_p99_mm']:.2f} {step:+7.3f} {dt:6.1f} "
            f"{r['timing']['cpu_s']:5.1f}  {flag}"
        )
        rows[name] = {k: v for k, v in r.items() if k not in ("axis",)} | {
            "wall_s": dt,
            "loft_self_intersecting_triangles": loft_x,
        }
    if args.out:
        from biofoot.io.atomic import write_json

        write_json(Path(args.out) / "deviation.json", {"spacing_mm": args.spacing, "bones": rows})
    if args.capsules:
        t0 = time.perf_counter()
        caps = make_capsules(rebuilt)
        print(f"capsules ({time.perf_counter() - t0:.1f} s):")
        for name, c in caps.items():
            t = c.thickness_mm
            print(
                f"  {name:22s} {'-'.join(c.bones):34s} {c.volume_mm3:8.1f} mm^3 "
                f"width {t['min']:.2f}..{t['median']:.2f}..{t['max']:.2f} mm "
                f"overlap {c.overlap_mm3:.1e} mm^3"
            )
    print(json.dumps({"bones": len(rows)}))


if __name__ == "__main__":
    main()
