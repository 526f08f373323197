"""``biofoot segment CT_DIR``: CT to named bone STLs, skin, label map, bones.json and PNGs."""

from __future__ import annotations

import argparse
import logging

NAME = "segment"
HELP = "segment a foot CT into named bones and skin (STL, NIfTI labels, bones.json, PNGs)"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("ct_dir", metavar="CT_DIR", help="folder of one DICOM CT series")
    p.add_argument(
        "--side",
        choices=("auto", "right", "left", "both"),
        default="auto",
        help="which foot (default auto: every foot in the CT, a lone foot's side from its "
        "anatomy; LPS +x is the patient's left)",
    )
    p.add_argument("--out", default=None, help="output folder (default out/segment_<side>)")
    p.add_argument("--seeds", default=None, help="seed-point TOML file (docs/segment.md)")
    p.add_argument(
        "--labels",
        default=None,
        help="external label map hint (NIfTI .nii/.nii.gz or NRRD .nrrd, e.g. from 3D Slicer or "
        "TotalSegmentator; resampled onto the CT grid by its affine)",
    )
    p.add_argument("--series", default=None, help="series number or UID if CT_DIR holds several")
    p.add_argument(
        "--allow-non-ct", action="store_true", help="read a series whose modality is not CT"
    )
    p.add_argument(
        "--bone-hu",
        type=float,
        default=None,
        help="bone threshold in the CT's own values (default: 250 HU on the scale calibrated "
        "from the CT's histogram, docs/segment.md)",
    )
    p.add_argument(
        "--hollow",
        choices=("auto", "on", "off"),
        default="auto",
        help="fill the cavities of closed cortical shells before the joint filter (default auto "
        "= off; docs/segment.md)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG pictures")
    p.add_argument(
        "--no-atlas",
        action="store_true",
        help="without seeds: automatic markers only, no atlas seeds (docs/segment.md)",
    )
    p.add_argument(
        "--atlas",
        default="contralateral",
        choices=("contralateral", "vhf_right", "vhf_left", "phantom"),
        help="reference foot of the atlas seeds (default: the VHF foot of the other side, "
        "mirrored; docs/segment.md)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot segment output "
        "(only the files it writes are replaced)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot.errors import InputError
    from biofoot.imaging import read_ct
    from biofoot.imaging.segment import read_seeds, segment_ct
    from biofoot.imaging.segment.labelio import on_grid, read_label_map
    from biofoot.imaging.segment.output import write_segmentation
    from biofoot.io.outdir import check_out_dir, owned_dir

    out = Path(args.out) if args.out else Path("out") / f"segment_{args.side}"
    check_out_dir(out, "segment", force=args.force)
    series = args.series
    if series is not None and series.isdigit():
        series = int(series)
    vol = read_ct(args.ct_dir, series=series, allow_non_ct=args.allow_non_ct)
    seeds = None
    if args.seeds:
        seeds, seed_side = read_seeds(args.seeds)
        if seed_side and args.side != "both" and seed_side != args.side:
            raise InputError(
                f"{args.seeds}: seeds are for the {seed_side} foot, --side {args.side}"
            )
    label_map = None
    if args.labels:
        raw, aff = read_label_map(args.labels)
        label_map = on_grid(raw, aff, vol.shape, vol.affine)
        if not label_map.any():
            raise InputError(
                f"{args.labels}: no label of the map (grid {raw.shape}) lies on the CT grid "
                f"{vol.shape}: is it a label map of this CT?"
            )
    seg = segment_ct(
        vol,
        side=args.side,
        seeds=seeds,
        label_map=label_map,
        bone_hu=args.bone_hu,
        hollow={"auto": None, "on": True, "off": False}[args.hollow],
        atlas=False if args.no_atlas else args.atlas,
    )
    with owned_dir(out, "segment", force=args.force, stale="remove") as tmp:
        bones = write_segmentation(seg, vol, tmp, figures=not args.no_figures)
    log.info("%d bones written to %s", len(bones), out)
    return 0
