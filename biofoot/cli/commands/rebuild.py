"""``biofoot rebuild STL... --out DIR``: bone STLs → smooth B-spline solids, STEP and a report.

Writes ``DIR/<bone>.step``, ``DIR/<bone>_rebuilt.stl``, ``DIR/<bone>_deviation.png`` and
``DIR/deviation.json`` (per bone: ``within_0.3mm``, ``max_abs_mm``, ``rms_mm``,
``volume_error_pct``, the histogram, both directions). The bone name is the STL file name
without its suffix (and without a trailing ``_rebuilt``).
"""

from __future__ import annotations

import argparse
import logging

NAME = "rebuild"
HELP = "rebuild bone STLs as smooth B-spline solids (STEP, STL) with a two-way deviation report"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("stl", nargs="+", metavar="STL", help="closed bone surfaces (mm)")
    p.add_argument("--spacing", type=float, default=1.0, help="section spacing in mm (default 1)")
    p.add_argument("--out", default="out/rebuild", metavar="DIR", help="output folder")
    p.add_argument(
        "--tolerance",
        type=float,
        default=0.05,
        help="chord tolerance (mm) of the rebuilt STL for the mesher (default 0.05)",
    )
    p.add_argument(
        "--axis",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="long-axis direction for every bone (default: smallest-moment principal axis)",
    )
    p.add_argument(
        "--units",
        choices=("auto", "mm", "m"),
        default="auto",
        help="units of the STLs (auto: warn and convert when extents suggest metres)",
    )
    p.add_argument("--no-png", action="store_true", help="skip the deviation pictures")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot rebuild output "
        "(only the files it writes are replaced)",
    )


def bone_name(path) -> str:
    """Bone name of an STL path: its stem without a trailing ``_rebuilt``."""
    from pathlib import Path

    stem = Path(path).stem
    return stem[: -len("_rebuilt")] if stem.endswith("_rebuilt") else stem


def _previous(out) -> dict:
    """The per-bone records of an earlier ``deviation.json`` in ``out`` (merged, never lost)."""
    import json

    try:
        old = json.loads((out / "deviation.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    bones = old.get("bones") if isinstance(old, dict) else None
    return dict(bones) if isinstance(bones, dict) else {}


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot import __version__
    from biofoot.errors import BiofootError, InputError
    from biofoot.geometry.checks import load_surface
    from biofoot.geometry.rebuild import rebuild_bone, write_rebuild
    from biofoot.io.atomic import write_json
    from biofoot.io.outdir import check_out_dir, owned_dir
    from biofoot.progress import track

    out = check_out_dir(Path(args.out), "rebuild", force=args.force)
    if not (args.spacing > 0 and args.spacing < float("inf")):
        raise InputError(f"--spacing must be > 0 mm, got {args.spacing}")
    for path in args.stl:
        if not Path(path).is_file():
            raise InputError(f"{path}: no such STL file")
    bones = _previous(out)
    failed: list[str] = []
    with owned_dir(out, "rebuild", force=args.force, stale="keep") as tmp:
        for path in track(args.stl, desc="rebuild", total=len(args.stl)):
            name = bone_name(path)
            try:
                mesh = load_surface(path)
                rb = rebuild_bone(
                    mesh,
                    args.spacing,
                    name=name,
                    direction=args.axis,
                    tolerance=args.tolerance,
                    units=args.units,
                )
                bones[name] = write_rebuild(rb, tmp, png=not args.no_png)
                r = bones[name]
                log.info(
                    "%s: %.1f %% within ±0.3 mm, max |d| %.2f mm, volume error %+.3f %%",
                    name,
                    100 * r["within_0.3mm"],
                    r["max_abs_mm"],
                    r["volume_error_pct"],
                )
            except BiofootError as exc:
                entry = {"name": name, "error": str(exc), "source": str(path)}
                prev = bones.get(name)
                if isinstance(prev, dict) and "error" not in prev:
                    entry["previous"] = prev  # its files from that run are still there
                bones[name] = entry
                failed.append(f"{name}: {exc}")
                log.error("%s", failed[-1])
        write_json(
            tmp / "deviation.json",
            {"biofoot_version": __version__, "spacing_mm": args.spacing, "bones": bones},
        )
    if failed:
        raise BiofootError(f"{len(failed)} of {len(args.stl)} bones failed: " + "; ".join(failed))
    return 0
