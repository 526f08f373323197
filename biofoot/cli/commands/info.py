"""``biofoot info CT_DIR``: what a DICOM folder holds."""

from __future__ import annotations

import argparse
import sys

NAME = "info"
HELP = "list the DICOM series in a folder and summarise one (shape, spacing, extent, HU range)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("ct_dir", metavar="CT_DIR", help="folder of DICOM files")
    p.add_argument("--series", default=None, help="series index or SeriesInstanceUID")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument(
        "--allow-non-ct", action="store_true", help="read a series whose modality is not CT"
    )


def run(args: argparse.Namespace) -> int:
    import json

    from biofoot.imaging.dicom import list_series, read_ct
    from biofoot.imaging.summary import format_summary, volume_summary

    series = list_series(args.ct_dir)
    out = sys.stdout
    if not args.json:
        out.write(f"{args.ct_dir}: {len(series)} series\n")
        for i, s in enumerate(series):
            out.write(f"  [{i}] {s.label()}\n")
    if len(series) > 1 and args.series is None:
        out.write("choose a series with --series INDEX|UID for details\n")
        return 0
    vol = read_ct(args.ct_dir, series=args.series, allow_non_ct=args.allow_non_ct)
    summary = volume_summary(vol)
    out.write(json.dumps(summary, indent=2) + "\n" if args.json else format_summary(summary))
    return 0
