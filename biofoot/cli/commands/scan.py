"""``biofoot scan fpp|stereo|silhouette|mirrors|laser MANIFEST.toml [--out DIR]``,
``biofoot scan compare REF SCAN...`` and ``biofoot scan patterns``."""

from __future__ import annotations

import argparse
import sys

NAME = "scan"
HELP = "scanner reconstructions (fpp, stereo, silhouette, mirrors, laser), compare, patterns"

#: scanner route -> (module with ``run(manifest, out, root=...)``, help)
ROUTES = {
    "stereo": ("biofoot.scan.stereo.pipeline", "multi-camera markers: points.ply, mesh, summary"),
    "silhouette": ("biofoot.scan.silhouette.pipeline", "visual hull: mesh.ply/stl, masks"),
    "mirrors": (
        "biofoot.scan.silhouette.mirrors_pipeline",
        "two mirrors, one uncalibrated camera: self-calibration + visual hull",
    ),
    "laser": ("biofoot.scan.laser.pipeline", "laser stripe sweep: points.ply, mesh, summary"),
}


def _force(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot scan output "
        "(only the files it writes are replaced)",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="scan_command", metavar="SCANNER", required=True)
    f = sub.add_parser(
        "fpp", help="fringe projection: manifest -> points.ply, depth.png, summary.json"
    )
    f.add_argument("manifest", metavar="MANIFEST.toml", help="scan manifest (docs/scan.md)")
    f.add_argument("--out", default=None, help="output folder (default out/scan/<manifest>)")
    f.add_argument("--root", default=None, help="data folder overriding the manifest's root")
    f.add_argument(
        "--save-phase",
        action="store_true",
        help="also write absolute phase, fringe order, modulation and mask (NPY + PNG)",
    )
    for name, (_, hlp) in ROUTES.items():
        r = sub.add_parser(name, help=hlp)
        r.add_argument("manifest", metavar="MANIFEST.toml", help="scan manifest (docs/scan.md)")
        r.add_argument("--out", default=None, help="output folder (default out/scan/<manifest>)")
        r.add_argument("--root", default=None, help="data folder overriding the manifest's root")
        _force(r)
    c = sub.add_parser("compare", help="scans vs a reference mesh: ICP, distance maps, table")
    c.add_argument("reference", metavar="REF", help="reference mesh (STL/PLY/OBJ), mm")
    c.add_argument("scans", metavar="SCAN", nargs="+", help="scan meshes or point clouds")
    c.add_argument("--out", default="out/scan/compare", help="output folder")
    c.add_argument("--no-icp", action="store_true", help="scans are already registered")
    c.add_argument(
        "--rescans",
        action="store_true",
        help="the scans are re-scans of one object: add mean ± std of each dimension",
    )
    _force(c)
    _force(f)
    g = sub.add_parser("patterns", help="write fringe / Gray-code patterns as PNG files")
    g.add_argument("out", metavar="OUT_DIR", help="folder for the pattern PNGs")
    g.add_argument(
        "--size",
        type=int,
        nargs=2,
        default=(1280, 800),
        metavar=("W", "H"),
        help="projector resolution in pixels (default 1280 800)",
    )
    g.add_argument(
        "--counts",
        type=float,
        nargs="+",
        default=(1, 3, 9, 36, 72),
        help="fringe periods across the image, one pattern set each (default 1 3 9 36 72)",
    )
    g.add_argument("--steps", type=int, default=4, help="phase steps per count (default 4)")
    g.add_argument(
        "--gamma", type=float, default=2.4, help="projector gamma pre-compensation (default 2.4)"
    )
    g.add_argument(
        "--direction",
        choices=("vertical", "horizontal"),
        default="vertical",
        help="fringe direction (default vertical)",
    )
    g.add_argument("--gray-bits", type=int, default=0, help="also write Gray code + inverses")
    g.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot patterns output",
    )


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from biofoot.io.outdir import check_out_dir, owned_dir

    if args.scan_command == "patterns":
        from biofoot.scan.fpp import patterns as pt

        check_out_dir(Path(args.out), "scan patterns", force=args.force)
        imgs = pt.fringe_patterns(
            *args.size, args.counts, args.steps, direction=args.direction, gamma=args.gamma
        )
        with owned_dir(Path(args.out), "scan patterns", force=args.force) as tmp:
            files = pt.write_png_sequence(imgs, tmp, "fringe_")
            if args.gray_bits:
                gc = pt.gray_code_patterns(
                    *args.size, args.gray_bits, direction=args.direction, inverse=True
                )
                files += pt.write_png_sequence(gc, tmp, "gray_")
        sys.stdout.write(f"{len(files)} patterns written to {args.out}\n")
        return 0
    if args.scan_command in ROUTES:
        import importlib

        mod = importlib.import_module(ROUTES[args.scan_command][0])
        out = Path(args.out) if args.out else Path("out") / "scan" / Path(args.manifest).stem
        cmd = f"scan {args.scan_command}"
        check_out_dir(out, cmd, force=args.force)
        with owned_dir(out, cmd, force=args.force) as tmp:
            summary = mod.run(args.manifest, tmp, root=args.root)
        keep = {k: v for k, v in summary.items() if k not in ("timing_s",)}
        sys.stdout.write(json.dumps(keep, indent=1) + f"\noutputs in {out}\n")
        return 0
    if args.scan_command == "compare":
        from biofoot.scan.compare import run as run_compare

        out = Path(args.out)
        check_out_dir(out, "scan compare", force=args.force)
        with owned_dir(out, "scan compare", force=args.force) as tmp:
            table = run_compare(
                args.reference, args.scans, tmp, icp=not args.no_icp, rescans=args.rescans
            )
        sys.stdout.write(table + f"\noutputs in {args.out}\n")
        return 0
    from biofoot.scan.fpp import run as run_fpp

    out = Path(args.out) if args.out else Path("out") / "scan" / Path(args.manifest).stem
    check_out_dir(out, "scan fpp", force=args.force)
    with owned_dir(out, "scan fpp", force=args.force) as tmp:
        summary = run_fpp(args.manifest, tmp, root=args.root, save_phase=args.save_phase)
    keep = {k: v for k, v in summary.items() if k not in ("timing_s",)}
    sys.stdout.write(json.dumps(keep, indent=1) + f"\noutputs in {out}\n")
    return 0
