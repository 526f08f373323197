"""Stage ``segment``: CT -> per-bone STLs, ``skin.stl`` and ``bones.json``.

Options (``[stages.segment]``)
------------------------------
method : "auto" | "truth" | "stl"
    ``auto`` (default) runs :func:`biofoot.imaging.segment.segment_ct` on the CT of stage
    ``ct``; ``truth`` uses the phantom's truth labels written by stage ``ct`` (no segmentation:
    a fallback for the demo); ``stl`` takes an existing segmentation folder (``path``) with
    ``<bone>.stl``, ``skin.stl`` and optionally ``bones.json``.
side : "right" | "left"
    Foot to segment (``auto``).
path : str
    Segmentation folder for ``method = "stl"`` (relative to the case file).
skin_faces : int
    Faces of the skin surface made from the truth labels (``truth``).
joint_gap_voxels : int
    Voxel layers removed at every contact between two bone labels before the surfaces are
    made (``auto``; default 1), so that the mesher gets bones that do not touch or cross.
    ``labels.nii.gz`` keeps the segmentation as it was; the STLs and volumes in
    ``bones.json`` are those of the gapped labels.

Outputs: ``<bone>.stl``, ``skin.stl``, ``bones.json`` and ``overlay_sagittal.png`` (sagittal
slices with the labels outlined and named, for a visual check of the bones; ``auto`` and
``truth``).
"""

from __future__ import annotations

import logging
import shutil
from typing import Any

import numpy as np

from biofoot.config import Table
from biofoot.errors import InputError
from biofoot.guards import Param
from biofoot.io.atomic import write_json
from biofoot.pipeline.runner import StageContext

log = logging.getLogger(__name__)

#: Numeric options: unit, physical range, plausible range.
PARAMS = {
    "skin_faces": Param("faces", 500, 10_000_000, plausible=(2_000, 500_000), integer=True),
    "joint_gap_voxels": Param("voxels", 0, 3, integer=True),
}
OTHER = ("method", "side", "path")


def precheck(opt: Table) -> None:
    """The segmentation folder of ``method = "stl"`` must exist."""
    opt.string("method", "auto", choices=("auto", "truth", "stl"))
    opt.string("side", "right", choices=("right", "left"))
    opt.path("path", None, must_exist=True)


#: HU above which a voxel is inside the skin (air -1000, fat -100).
SKIN_HU = -400.0


def segment_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    method = opt.string("method", "auto", choices=("auto", "truth", "stl"))
    side = opt.string("side", "right", choices=("right", "left"))
    path = opt.path("path", None, must_exist=True)
    skin_faces = opt.param("skin_faces", PARAMS["skin_faces"], 20000)
    gap = opt.param("joint_gap_voxels", PARAMS["joint_gap_voxels"], 1)
    if method == "stl":
        if path is None:
            raise InputError(f"{opt.where}: method 'stl' needs 'path' (a segmentation folder)")
        return _copy_stl(path, ctx)
    ct = ctx.results.get("ct")
    if ct is None:
        raise InputError(f"{opt.where}: method {method!r} needs the 'ct' stage before it")
    if method == "truth":
        if ct.get("source") != "phantom":
            raise InputError(f"{opt.where}: method 'truth' needs a phantom CT (source 'phantom')")
        return _truth(ctx, skin_faces)
    return _auto(ctx, ct, side, gap)


def _copy_stl(src, ctx: StageContext) -> dict[str, Any]:
    from biofoot.model.surfaces import read_surfaces

    bones, _ = read_surfaces(src)  # validates the folder
    for p in src.glob("*.stl"):
        shutil.copyfile(p, ctx.work / p.name)
    if (src / "bones.json").is_file():
        shutil.copyfile(src / "bones.json", ctx.work / "bones.json")
    else:
        write_json(ctx.work / "bones.json", [{"name": n, "stl": f"{n}.stl"} for n in bones])
    return {"method": "stl", "source": str(src.resolve()), "bones": sorted(bones)}


def _truth(ctx: StageContext, skin_faces: int) -> dict[str, Any]:
    import json

    from scipy import ndimage

    from biofoot.imaging.dicom import read_ct
    from biofoot.imaging.surfaces import mask_surface
    from biofoot.io.nifti import read_labels

    ct_dir = ctx.upstream["ct"]
    labels, affine = read_labels(ct_dir / "labels_truth.nii.gz")
    truth = json.loads((ct_dir / "truth.json").read_text())
    vol = read_ct(ctx.results["ct"]["dicom_dir"])
    skin = ndimage.binary_fill_holes(vol.hu > SKIN_HU)
    lab, n = ndimage.label(skin)
    if n > 1:
        sizes = ndimage.sum(skin, lab, range(1, n + 1))
        skin = lab == (1 + int(np.argmax(sizes)))
    entries = []
    for b in truth["bones"]:
        m = mask_surface(labels == b["label"], affine, name=b["name"])
        m.export(ctx.work / f"{b['name']}.stl")
        entries.append(
            {
                "name": b["name"],
                "label": b["label"],
                "stl": f"{b['name']}.stl",
                "volume_mm3": b["volume_mm3"],
                "watertight": bool(m.is_watertight),
            }
        )
    s = mask_surface(skin, vol.affine, target_faces=skin_faces, name="skin")
    s.export(ctx.work / "skin.stl")
    write_json(ctx.work / "bones.json", entries)
    _picture(vol, labels, {b["label"]: b["name"] for b in truth["bones"]}, ctx)
    log.info("segment: phantom truth labels used (%d bones)", len(entries))
    return {
        "method": "truth",
        "bones": [e["name"] for e in entries],
        "note": "phantom truth labels (no segmentation run)",
    }


def _auto(ctx: StageContext, ct: dict, side: str, gap: int) -> dict[str, Any]:
    import dataclasses

    from biofoot.imaging.dicom import read_ct
    from biofoot.imaging.segment import segment_ct
    from biofoot.imaging.segment.gaps import open_joint_gaps
    from biofoot.imaging.segment.output import write_segmentation
    from biofoot.io.nifti import write_labels

    vol = read_ct(ct["dicom_dir"], series=ct.get("series"))
    seg = segment_ct(vol, side=side)
    if gap:
        gapped = dataclasses.replace(seg, labels=open_joint_gaps(seg.labels, gap))
        removed = int(np.count_nonzero(seg.labels) - np.count_nonzero(gapped.labels))
        log.info("segment: opened %d-voxel joint gaps (%d voxels removed)", gap, removed)
        bones = write_segmentation(gapped, vol, ctx.work, figures=False)
        write_labels(ctx.work / "labels.nii.gz", seg.labels, vol.affine)
    else:
        removed = 0
        bones = write_segmentation(seg, vol, ctx.work, figures=False)
    _picture(vol, seg.labels, seg.names, ctx)
    return {"method": "auto", "bones": [b["name"] for b in bones], "gap_voxels_removed": removed}


def _picture(vol, labels: np.ndarray, names: dict, ctx: StageContext) -> None:
    """``overlay_sagittal.png``: the visual check of the bones."""
    from biofoot.imaging.segment.figures import overlay_montage

    overlay_montage(vol, labels, names, ctx.work / "overlay_sagittal.png", axis=2)
