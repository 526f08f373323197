"""``biofoot validate``: an FE result against unloaded and/or loaded scans (docs/validate.md)."""

from __future__ import annotations

import argparse
import sys

NAME = "validate"
HELP = "compare FE displacements with optical scans (unloaded and/or loaded; PLY/STL/OBJ)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("case_dir", metavar="CASE_DIR", help="a solved case folder (out/<case>)")
    p.add_argument("--unloaded", default=None, metavar="SCAN", help="scan of the unloaded foot")
    p.add_argument("--loaded", default=None, metavar="SCAN", help="scan of the loaded foot")
    p.add_argument("--out", default=None, help="output folder (default CASE_DIR/validate)")
    p.add_argument(
        "--loaded-frame",
        default="unloaded",
        choices=("unloaded", "register", "model"),
        help="loaded scan in the unloaded scan's frame (default), fitted on its own, or "
        "already in model coordinates",
    )
    p.add_argument(
        "--no-field",
        "--no-cpd",
        dest="no_field",
        action="store_true",
        help="skip the measured displacement vector field (non-rigid registration)",
    )
    p.add_argument("--result", default=None, help="result.vtu (default CASE_DIR/solve/)")
    p.add_argument("--model", default=None, help="model.json (default CASE_DIR/mesh/)")
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot validate output "
        "(only the files it writes are replaced)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot.io.outdir import check_out_dir, owned_dir
    from biofoot.validate import validate

    case = Path(args.case_dir)
    final = Path(args.out) if args.out else case / "validate"
    check_out_dir(final, "validate", force=args.force)
    with owned_dir(final, "validate", force=args.force) as out:
        s = _validate(validate, args, case, out)
    out = final
    for part in ("unloaded", "loaded"):
        if part in s:
            r, d = s[part]["registration"], s[part]["distance"]["all"]
            flag = " MIRRORED (other foot?)" if r["mirrored"] else ""
            sys.stdout.write(
                f"{part}: {s[part]['points']} points ({s[part]['unit']}), overlap "
                f"{r['overlap']:.0%}, distance RMS {d['rms_mm']:.3f} mm{flag}\n"
            )
    if "normal_displacement" in s:
        a = s["normal_displacement"]["zones"]["all"]
        sys.stdout.write(
            f"measured vs FE normal displacement: RMS difference {a['rms_difference_mm']:.3f} "
            f"mm of {a['rms_fe_mm']:.3f} mm, correlation {a['correlation']:.3f}\n"
        )
    if "displacement" in s:
        a = s["displacement"]["zones"]["all"]
        sys.stdout.write(
            f"measured vs FE displacement: RMS difference {a['rms_difference_mm']:.3f} mm, "
            f"correlation {a['correlation']:.3f}\n"
        )
    sys.stdout.write(f"-> {out / 'validate.json'}\n")
    return 0


def _validate(validate, args: argparse.Namespace, case, out):
    from pathlib import Path

    return validate(
        Path(args.result) if args.result else case / "solve" / "result.vtu",
        Path(args.model) if args.model else case / "mesh" / "model.json",
        unloaded=args.unloaded,
        loaded=args.loaded,
        out=out,
        loaded_frame=args.loaded_frame,
        field=not args.no_field,
    )
