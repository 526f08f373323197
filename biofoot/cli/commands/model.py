"""``biofoot model SEG_DIR --out DIR``: mesh a foot from bone STLs and skin (docs/foot_model.md)."""

from __future__ import annotations

import argparse
import sys

NAME = "model"
HELP = "build the foot FE mesh (bones, soft tissue, cartilage, insole) and springs from STLs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("seg_dir", metavar="SEG_DIR", help="folder with <bone>.stl, skin.stl")
    p.add_argument("--out", required=True, help="output folder (mesh.vtu, mesh.msh, model.json)")
    p.add_argument(
        "--preset",
        default="coarse",
        choices=("tiny", "coarse", "standard"),
        help="mesh size: tiny ~10k, coarse ~40k (default), standard ~200k tets",
    )
    p.add_argument("--insole-thickness", type=float, default=8.0, help="mm (default 8)")
    p.add_argument(
        "--support",
        default="bonded",
        choices=("bonded", "contact", "ground"),
        help="bonded insole (default), unilateral contact with an insole, or a rigid ground",
    )
    p.add_argument(
        "--contact-depth", type=float, default=1.5, help="mm, --support bonded only (default 1.5)"
    )
    p.add_argument("--tilt", type=float, default=0.0, help="support plane tilt, degrees")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot model output "
        "(only the files it writes are replaced)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot.guards import check_value
    from biofoot.io.outdir import check_out_dir, owned_dir
    from biofoot.model.build import MeshOptions, build_foot_model, write_model
    from biofoot.model.surfaces import read_surfaces
    from biofoot.pipeline.stages.mesh import PARAMS

    check_out_dir(Path(args.out), "model", force=args.force)
    for key, v in (
        ("insole_thickness", args.insole_thickness),
        ("contact_depth", args.contact_depth),
        ("tilt_deg", args.tilt),
    ):
        check_value(v, PARAMS[key], "biofoot model", key)
    bones, skin = read_surfaces(args.seg_dir)
    opts = MeshOptions(
        preset=args.preset,
        insole_thickness=args.insole_thickness,
        support=args.support,
        contact_depth=args.contact_depth,
        tilt_deg=args.tilt,
    )
    model = build_foot_model(bones, skin, opts)
    with owned_dir(Path(args.out), "model", force=args.force) as tmp:
        s = write_model(model, tmp)
    sys.stdout.write(
        f"{s['elements']} tets, {s['nodes']} nodes, min dihedral {s['min_dihedral_deg']} deg, "
        f"footprint {s['footprint_area_mm2'] / 100:.1f} cm2 -> {args.out}\n"
    )
    return 0
