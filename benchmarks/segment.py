"""Benchmark: one foot of the VHF CT (or the phantom) to labelled bones + STLs.

Run: ``.venv/bin/python benchmarks/segment.py [CT_DIR] [--side right] [--atlas NAME]
[--evaluate]``; prints per-stage times and the peak RSS. Target (issue 3): <= 60 s and <= 4 GB
on 2 cores. ``--evaluate`` (VHF only) also segments the foot with its seed file
(``cases/vhf_<side>_seeds.toml``) and prints the bone-by-bone score of the automatic result
against it (:mod:`biofoot.imaging.segment.evaluate`); the peak RSS then covers both runs.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

DEFAULT_CT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ct" / "vhf-feet"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("ct_dir", nargs="?", default=str(DEFAULT_CT))
    ap.add_argument("--side", default="right")
    ap.add_argument("--atlas", default="contralateral", help="atlas name, or 'none'")
    ap.add_argument("--evaluate", action="store_true", help="score against the seeded result")
    args = ap.parse_args()
    from biofoot.imaging import make_phantom, read_ct
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.segment.output import write_segmentation

    t0 = time.perf_counter()
    if Path(args.ct_dir).exists():
        vol = read_ct(args.ct_dir)
    else:
        print(f"{args.ct_dir} absent: using the phantom")
        vol = make_phantom().volume
    t_read = time.perf_counter() - t0
    t = time.perf_counter()
    seg = segment_ct(vol, side=args.side, atlas=False if args.atlas == "none" else args.atlas)
    t_seg = time.perf_counter() - t
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        bones = write_segmentation(seg, vol, d, figures=False)
    t_out = time.perf_counter() - t
    print(f"read CT            {t_read:6.1f} s")
    for k, v in seg.timings.items():
        print(f"  {k:16s} {v:6.1f} s")
    print(f"segment (total)    {t_seg:6.1f} s")
    print(f"STLs + labels      {t_out:6.1f} s  ({len(bones)} bones)")
    print(f"one foot total     {t_seg + t_out:6.1f} s (without reading the CT)")
    use = resource.getrusage(resource.RUSAGE_SELF)
    print(f"CPU time           {use.ru_utime + use.ru_stime:6.1f} s (user + system, all threads: "
          "the wall time of an idle machine is about this or less)")  # fmt: skip
    rss = use.ru_maxrss / 1024**2
    print(f"peak RSS           {rss:6.2f} GB")
    if args.evaluate:
        from biofoot.imaging.segment import read_seeds
        from biofoot.imaging.segment.evaluate import format_scores, score_bones

        root = Path(__file__).resolve().parents[1]
        seeds, _ = read_seeds(root / "cases" / f"vhf_{args.side}_seeds.toml")
        ref = segment_ct(vol, side=args.side, seeds=seeds)
        print(f"atlas {args.atlas!r} vs seeded ({args.side} foot):")
        print(format_scores(score_bones(seg.labels, seg.names, ref.labels, ref.names)))


if __name__ == "__main__":
    main()
