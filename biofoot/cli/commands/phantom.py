"""``biofoot phantom OUT_DIR``: write the synthetic foot CT as DICOM plus its truth."""

from __future__ import annotations

import argparse
import logging

NAME = "phantom"
HELP = "build the synthetic foot CT phantom and write it as a DICOM series with its truth"

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("out_dir", metavar="OUT_DIR", help="output folder (dicom/, truth.json, ...)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--spacing", type=float, default=1.0, help="voxel size in mm (default 1.0)")
    p.add_argument(
        "--side", choices=("right", "left"), default="right", help="which foot (default right)"
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write into an existing folder that is not a biofoot phantom output "
        "(only the files it writes are replaced)",
    )


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from biofoot.guards import check_value
    from biofoot.imaging.dicom import write_ct
    from biofoot.imaging.phantom import make_phantom
    from biofoot.io.atomic import write_json
    from biofoot.io.nifti import write_labels
    from biofoot.io.outdir import check_out_dir, owned_dir
    from biofoot.pipeline.stages.ct import PARAMS

    out = check_out_dir(Path(args.out_dir), "phantom", force=args.force)
    check_value(args.spacing, PARAMS["spacing"], "biofoot phantom", "spacing")
    ph = make_phantom(seed=args.seed, spacing=args.spacing, side=args.side)
    with owned_dir(out, "phantom", force=args.force) as tmp:
        _write(ph, tmp, args, write_ct, write_labels, write_json)
    log.info("wrote %d DICOM slices to %s", ph.volume.shape[0], out / "dicom")
    return 0


def _write(ph, tmp, args, write_ct, write_labels, write_json) -> None:
    write_ct(
        ph.volume,
        tmp / "dicom",
        series_description=f"biofoot phantom {args.seed}",
        uid_seed=f"phantom-{args.seed}-{args.spacing}-{args.side}",
    )
    write_labels(tmp / "labels_truth.nii.gz", ph.labels, ph.volume.affine)
    write_json(
        tmp / "truth.json",
        {
            "side": ph.side,
            "bones": [
                {"label": k, "name": n, "volume_mm3": round(ph.volumes_mm3[n], 3)}
                for k, n in ph.names.items()
            ],
        },
    )
