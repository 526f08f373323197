"""``biofoot scan fpp MANIFEST.toml [--out DIR]`` and ``biofoot scan patterns``."""

from __future__ import annotations

import argparse
import sys

NAME = "scan"
HELP = "scanner reconstructions: fringe projection (fpp), projector patterns (patterns)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="scan_command", metavar="SCANNER", required=True)
    f = sub.add_parser(
        "fpp", help="fringe projection: manifest -> points.ply, depth.png, summary.json"
    )
    f.add_argument("manifest", metavar="MANIFEST.toml", help="scan manifest (docs/scan.md)")
    f.add_argument("--out", default=None, help="output folder (default out/scan/<manifest>)")
    f.add_argument("--root", default=None, help="data folder overriding the manifest's root")
    f.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot scan output "
        "(only the files it writes are replaced)",
    )
    g = sub.add_parser("patterns", help="write fringe / Gray-code patterns as PNG files")
    g.add_argument("out", metavar="OUT_DIR")
    g.add_argument("--size", type=int, nargs=2, default=(1280, 800), metavar=("W", "H"))
    g.add_argument("--counts", type=float, nargs="+", default=(1, 3, 9, 36, 72))
    g.add_argument("--steps", type=int, default=4)
    g.add_argument("--gamma", type=float, default=2.4)
    g.add_argument("--direction", choices=("vertical", "horizontal"), default="vertical")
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
        from biofoot.scan import patterns as pt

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
    from biofoot.scan.fpp import run as run_fpp

    out = Path(args.out) if args.out else Path("out") / "scan" / Path(args.manifest).stem
    check_out_dir(out, "scan fpp", force=args.force)
    with owned_dir(out, "scan fpp", force=args.force) as tmp:
        summary = run_fpp(args.manifest, tmp, root=args.root)
    keep = {k: v for k, v in summary.items() if k not in ("timing_s",)}
    sys.stdout.write(json.dumps(keep, indent=1) + f"\noutputs in {out}\n")
    return 0
