"""``biofoot capsules BONES_DIR --out DIR``: joint-space capsule solids between bone surfaces.

Reads every ``*.stl`` in ``BONES_DIR`` (a ``<bone>_rebuilt.stl`` from ``biofoot rebuild`` is
preferred over a ``<bone>.stl`` of the same bone), writes ``DIR/<joint>.stl`` per capsule and
``DIR/capsules.json`` (bones, volume, width range, contact areas, overlap check per capsule).
"""

from __future__ import annotations

import argparse
import logging

NAME = "capsules"
HELP = "joint capsules: solids filling the joint space between facing bone surfaces"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bones_dir", metavar="BONES_DIR", help="folder of bone STLs (mm)")
    p.add_argument("--out", default="out/capsules", metavar="DIR", help="output folder")
    p.add_argument(
        "--max-gap",
        type=float,
        default=3.0,
        help="fill the joint space where it is narrower than this (mm, default 3)",
    )
    p.add_argument("--pitch", type=float, default=0.3, help="grid pitch in mm (default 0.3)")
    p.add_argument(
        "--joints",
        choices=("main", "all"),
        default="main",
        help="main: talocrural, subtalar, talonavicular, calcaneocuboid, tarsometatarsal; "
        "all: every pair of bones closer than --max-gap",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot capsules output "
        "(only the files it writes are replaced)",
    )


def read_bones(folder) -> dict:
    """Bone name -> checked mesh for the STLs of a folder (``_rebuilt`` versions preferred)."""
    from pathlib import Path

    from biofoot.cli.commands.rebuild import bone_name
    from biofoot.errors import InputError
    from biofoot.geometry.checks import checked_mesh, load_surface

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder of bone STLs")
    paths: dict = {}
    for p in sorted(folder.glob("*.stl")):
        name = bone_name(p)
        if name not in paths or p.stem.endswith("_rebuilt"):
            paths[name] = p
    if len(paths) < 2:
        raise InputError(f"{folder}: needs at least two bone STLs, found {len(paths)}")
    bones = {}
    for name, p in paths.items():
        mesh, _ = checked_mesh(load_surface(p), name=name, intersections=False)
        mesh.metadata["name"] = name
        bones[name] = mesh
    return bones


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot.geometry.capsules import make_capsules
    from biofoot.io.atomic import write_json
    from biofoot.io.outdir import check_out_dir, owned_dir

    out = check_out_dir(Path(args.out), "capsules", force=args.force)
    bones = read_bones(args.bones_dir)
    caps = make_capsules(bones, max_gap=args.max_gap, pitch=args.pitch, joints=args.joints)
    with owned_dir(out, "capsules", force=args.force, stale="remove") as tmp:
        for name, cap in caps.items():
            cap.mesh.export(tmp / f"{name}.stl")
        _summary(tmp, args, bones, caps, write_json)
    log.info("%d capsules written to %s", len(caps), out)
    return 0


def _summary(tmp, args, bones, caps, write_json) -> None:
    from biofoot import __version__

    write_json(
        tmp / "capsules.json",
        {
            "biofoot_version": __version__,
            "max_gap_mm": args.max_gap,
            "pitch_mm": args.pitch,
            "bones": sorted(bones),
            "capsules": {name: {"file": f"{name}.stl", **c.summary()} for name, c in caps.items()},
        },
    )
