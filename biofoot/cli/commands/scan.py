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


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    if args.scan_command == "patterns":
        from biofoot.scan import patterns as pt

        imgs = pt.fringe_patterns(
            *args.size, args.counts, args.steps, direction=args.direction, gamma=args.gamma
        )
        files = pt.write_png_sequence(imgs, args.out, "fringe_")
        if args.gray_bits:
            gc = pt.gray_code_patterns(
                *args.size, args.gray_bits, direction=args.direction, inverse=True
            )
            files += pt.write_png_sequence(gc, args.out, "gray_")
        sys.stdout.write(f"{len(files)} patterns written to {args.out}\n")
        return 0
    from biofoot.scan.fpp import run as run_fpp

    out = Path(args.out) if args.out else Path("out") / "scan" / Path(args.manifest).stem
    summary = run_fpp(args.manifest, out, root=args.root)
    keep = {k: v for k, v in summary.items() if k not in ("timing_s",)}
    sys.stdout.write(json.dumps(keep, indent=1) + f"\noutputs in {out}\n")
    return 0
