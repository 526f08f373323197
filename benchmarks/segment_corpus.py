"""Benchmark: the generated corpus of CTs we did not scan (docs/segment.md, issue 13).

Run: ``.venv/bin/python benchmarks/segment_corpus.py [CT_DIR] [--variants a,b] [--size400]
[--errors] [--save DIR] [--ceiling]``
(``--variants original,res0.6,grey,cupping,noise3x,cbct,rot20,mirror``:
``original`` is the source crop unchanged, the baseline; default: the seven variants and
``cbct_hollow``, beyond the issue's list: cancellous bone barely above soft tissue;
``--errors``: per bone, where its Dice is lost — reference voxels left as background or given
to another bone, voxels taken from the background or from another bone, as shares of the
reference bone; ``--ceiling``: instead of segmenting, the Dice the method's edge rule reaches
on each variant's image when every bone's interior is given, ``evaluate.edge_ceiling``: what
is left to the races between bones is the difference).

The source is the VHF right foot (HU, 1 mm) and its reference, the seeded segmentation
(``cases/vhf_right_seeds.toml``); each variant of :mod:`biofoot.imaging.segment.corpus` is
made from both, one at a time, and segmented the default way except for the atlas:
``vhf_left`` (the other foot of the specimen), so no variant is ever segmented with the labels
it was made from. Printed: per variant the seconds, the Dice of each of the 14 bones against
the transferred reference and its mean symmetric surface distance (mm, on the variant's grid:
``evaluate.surface_distance``; the hidden acceptance asks talus, tibia and fibula for Dice
>= 0.90 and <= 0.5 mm), the bones correct (one label, the right name, Dice >= 0.90), whether
the bones the field of view cuts are reported ``truncated``; then the peak RSS.

``--size400``: the 0.4 mm cone-beam-like variant padded/cropped to 400 x 400 x 325 voxels,
segmented and written (STLs, labels, bones.json): the speed/memory target is <= 60 s and
<= 4 GB on 2 cores. Run it alone (the peak RSS is the process's).
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CT = ROOT / ".." / "shared" / "data" / "ct" / "vhf-feet"
#: Dice of a correct bone in the corpus acceptance.
DICE_CORPUS = 0.90
#: Bones of the hidden acceptance on a real cone-beam CT (Dice and surface distance).
KEY3 = ("talus", "tibia", "fibula")
#: Margin of the source crop around the reference bones (mm).
MARGIN_MM = 15.0


def source(ct_dir):
    """The VHF right foot (cropped) and its seeded reference labels."""
    from biofoot.imaging import Volume, read_ct
    from biofoot.imaging.segment import read_seeds, segment_ct

    vol = read_ct(ct_dir)
    seeds, _ = read_seeds(ROOT / "cases" / "vhf_right_seeds.toml")
    ref = segment_ct(vol, side="right", seeds=seeds)
    idx = np.argwhere(ref.labels > 0)
    m = np.ceil(MARGIN_MM / np.asarray(vol.spacing)).astype(int)
    lo = np.maximum(idx.min(axis=0) - m, 0)
    hi = np.minimum(idx.max(axis=0) + 1 + m, vol.shape)
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
    aff = np.array(vol.affine, float)
    aff[:3, 3] = vol.index_to_patient([lo])[0]
    src = Volume(np.asarray(vol.hu[box]), vol.spacing, aff)
    return src, ref.labels[box].copy(), ref.names


def error_split(labels, names, ref_labels, ref_names, bone):
    """Where one bone's Dice is lost, as shares of its reference voxels.

    Returns
    -------
    (lost to background, lost to other bones, extra from background, extra from other bones)
        Reference voxels of ``bone`` unlabelled / under another label; voxels of the label
        named ``bone`` that are reference background / another reference bone.
    """
    ref = ref_labels == next(k for k, n in ref_names.items() if n == bone)
    k = next((k for k, n in names.items() if n == bone), None)
    got = labels == k if k is not None else np.zeros_like(ref)
    n = max(int(ref.sum()), 1)
    return (
        float((ref & (labels == 0)).sum()) / n,
        float((ref & ~got & (labels > 0)).sum()) / n,
        float((got & (ref_labels == 0)).sum()) / n,
        float((got & ~ref & (ref_labels > 0)).sum()) / n,
    )


def run_case(case, atlas="vhf_left", errors=False, save=None):
    """Segment one corpus case; returns (seconds, scores, surface distances, truncated ok)."""
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.segment.evaluate import bone_surface_distances, score_bones
    from biofoot.imaging.segment.fov import status_of

    t = time.perf_counter()
    seg = segment_ct(case.volume, atlas=atlas)
    dt = time.perf_counter() - t
    if save is not None:  # for a later look at the surfaces (not part of the benchmark's output)
        Path(save).mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            Path(save) / f"{case.name}.npz", labels=seg.labels, ref=case.labels,
            names=np.array(sorted(seg.names.items()), dtype=object),
            ref_names=np.array(sorted(case.names.items()), dtype=object),
            spacing=np.asarray(case.volume.spacing), hu=np.asarray(case.volume.hu, np.float32),
        )  # fmt: skip
    scores = score_bones(seg.labels, seg.names, case.labels, case.names)
    msd = bone_surface_distances(
        seg.labels, seg.names, case.labels, case.names, case.volume.spacing
    )
    by = {n: k for k, n in seg.names.items()}
    trunc = {
        n: (n in by and status_of(seg.labels == by[n], seg.affine)[0] == "truncated")
        for n in case.cut
    }
    if errors:
        print(f"{case.name}: bone, Dice, lost to background / to other bones, extra from "
              "background / from other bones (shares of the reference bone)")  # fmt: skip
        for sc in scores:
            e = error_split(seg.labels, seg.names, case.labels, case.names, sc.name)
            print(f"  {sc.name:24s} {sc.dice:.3f} {msd[sc.name]:5.2f} mm  "
                  + " ".join(f"{x:6.1%}" for x in e))  # fmt: skip
    return dt, scores, msd, trunc


def size400(ct_dir) -> None:
    from biofoot.imaging import Volume
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.segment.corpus import make_variant
    from biofoot.imaging.segment.output import write_segmentation

    src, lab, names = source(ct_dir)
    case = make_variant("cbct", src, lab, names)
    g = np.asarray(case.volume.hu, np.float32)
    target = (325, 400, 400)
    pad_value = float(np.percentile(g, 0.5))  # air of the variant
    out = np.full(target, pad_value, np.float32)
    n = [min(a, b) for a, b in zip(g.shape, target, strict=True)]
    out[: n[0], : n[1], : n[2]] = g[: n[0], : n[1], : n[2]]
    vol = Volume(out, case.volume.spacing, case.volume.affine)
    del g, case, src, lab
    print(f"volume {vol.shape} at {vol.spacing} mm")
    c0 = time.process_time()
    t = time.perf_counter()
    seg = segment_ct(vol, atlas="vhf_left")
    t_seg = time.perf_counter() - t
    c1 = time.process_time()
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        bones = write_segmentation(seg, vol, d, figures=False)
    t_out = time.perf_counter() - t
    c2 = time.process_time()
    print(f"CPU time of this volume: segment {c1 - c0:.1f} s + outputs {c2 - c1:.1f} s = "
          f"{c2 - c0:.1f} s (all threads; a loaded machine inflates the wall time)")  # fmt: skip
    for k, v in seg.timings.items():
        print(f"  {k:16s} {v:6.1f} s")
    print(f"segment {t_seg:.1f} s + outputs {t_out:.1f} s = {t_seg + t_out:.1f} s")
    print(f"bones: {sum(b['status'] != 'absent' for b in bones)} present, "
          f"{sum(b['status'] == 'truncated' for b in bones)} truncated")  # fmt: skip
    use = resource.getrusage(resource.RUSAGE_SELF)
    print(f"CPU time           {use.ru_utime + use.ru_stime:6.1f} s (user + system, all threads: "
          "the wall time of an idle machine is about this or less)")  # fmt: skip
    rss = use.ru_maxrss / 1024**2
    print(f"peak RSS {rss:.2f} GB (includes the reference segmentation of the source)")


def ceiling(case):
    """:func:`biofoot.imaging.segment.evaluate.edge_ceiling` of a corpus case, on the image the
    segmentation decides on (its levels, denoising and sharpening)."""
    from biofoot.imaging.segment.calibrate import calibrate, denoise
    from biofoot.imaging.segment.evaluate import edge_ceiling
    from biofoot.imaging.segment.pipeline import BONE_HU, deblur_sigma, working_volume

    vol = case.volume
    levels = calibrate(vol.hu)
    hu = np.asarray(vol.hu if levels.calibrated else levels.to_hu(vol.hu), np.float32)
    hu, _ = denoise(hu, vol.spacing, float(levels.to_hu(levels.soft)))
    work, _ = working_volume(vol, levels)
    deblur, _ = deblur_sigma(work, levels)
    return edge_ceiling(hu, vol.spacing, case.labels, case.names, bone_hu=BONE_HU,
                        deblur_mm=deblur)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("ct_dir", nargs="?", default=str(DEFAULT_CT))
    ap.add_argument("--variants", default=None, help="comma-separated subset of the variants")
    ap.add_argument("--size400", action="store_true", help="the 400 x 400 x 325 benchmark")
    ap.add_argument("--errors", action="store_true", help="per bone, where the Dice is lost")
    ap.add_argument("--save", default=None, help="folder: labels and reference per variant (npz)")
    ap.add_argument("--ceiling", action="store_true", help="the edge rule's Dice, interiors given")
    args = ap.parse_args()
    import logging

    logging.basicConfig(format="%(message)s")
    logging.getLogger("biofoot.imaging.segment.pipeline").setLevel(logging.INFO)
    logging.getLogger("biofoot.imaging.segment.local").setLevel(logging.INFO)
    from biofoot.anatomy import BONE_NAMES
    from biofoot.imaging.segment.corpus import EXTRA_VARIANTS, VARIANTS, make_variant

    if args.size400:
        size400(args.ct_dir)
        return
    src, lab, names = source(args.ct_dir)
    todo = VARIANTS + EXTRA_VARIANTS if args.variants is None else tuple(args.variants.split(","))
    rows = {}
    if args.ceiling:
        for name in todo:
            rows[name] = ceiling(make_variant(name, src, lab, names))
            print(f"{name}: edge ceiling computed", flush=True)
        print("\nDice of the edge rule with every interior given (evaluate.edge_ceiling)")
        print("| bone | " + " | ".join(rows) + " |")
        print("|---|" + "---|" * len(rows))
        for b in BONE_NAMES:
            print(f"| {b} | " + " | ".join(f"{r[b]:.3f}" for r in rows.values()) + " |")
        good = [sum(r[b] >= DICE_CORPUS for b in BONE_NAMES) for r in rows.values()]
        print("| >= 0.90 | " + " | ".join(f"{g}/14" for g in good) + " |")
        return
    for name in todo:
        case = make_variant(name, src, lab, names)
        try:
            dt, scores, msd, trunc = run_case(case, errors=args.errors, save=args.save)
        except Exception as exc:  # a crash is a result of the benchmark, not its end
            print(f"{name}: FAILED {type(exc).__name__}: {exc}")
            rows[name] = None
            continue
        ok = sum(s.status == "correct" and s.dice >= DICE_CORPUS for s in scores)
        rows[name] = (scores, ok, trunc, msd)
        key = " ".join(f"{b} {scores[BONE_NAMES.index(b)].dice:.3f} / {msd[b]:.2f} mm"
                       for b in KEY3)  # fmt: skip
        print(f"{name}: {case.volume.shape} {case.volume.spacing} mm, {dt:.1f} s, "
              f"{ok}/14 correct, {key}, truncated reported: {trunc}", flush=True)  # fmt: skip
        del case
    print("\n| bone | " + " | ".join(rows) + " |")
    print("|---|" + "---|" * len(rows))
    for i, b in enumerate(BONE_NAMES):
        cells = []
        for r in rows.values():
            if r is None:
                cells.append("crash")
                continue
            s = r[0][i]
            mark = "" if (s.status == "correct" and s.dice >= DICE_CORPUS) else "*"
            cells.append(f"{s.dice:.2f}{mark}")
        print(f"| {b} | " + " | ".join(cells) + " |")
    print("| correct (Dice >= 0.90) | " + " | ".join(
        "crash" if r is None else f"{r[1]}/14" for r in rows.values()) + " |")  # fmt: skip
    print("| cut bones truncated | " + " | ".join(
        "-" if r is None else ("yes" if all(r[2].values()) else "NO") if r[2] else "(none cut)"
        for r in rows.values()) + " |")  # fmt: skip
    print("\nmean symmetric surface distance (mm, the variant's grid)")
    print("| bone | " + " | ".join(rows) + " |")
    print("|---|" + "---|" * len(rows))
    for b in BONE_NAMES:
        cells = ["crash" if r is None else f"{r[3][b]:.2f}" for r in rows.values()]
        print(f"| {b} | " + " | ".join(cells) + " |")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(f"peak RSS {rss:.2f} GB")


if __name__ == "__main__":
    main()
