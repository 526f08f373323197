"""Stage ``ct``: the CT input — the synthetic phantom written as DICOM, or a DICOM folder.

Options (``[stages.ct]``)
-------------------------
source : "phantom" | "dicom"
    ``phantom`` (default) builds :func:`biofoot.imaging.make_phantom` and writes it to
    ``ct/dicom/`` with its truth (``truth.json``, ``labels_truth.nii.gz``); ``dicom`` uses the
    folder in ``path`` as it is (nothing is copied or modified).
seed : int, spacing : float (mm), side : "right" | "left"
    Phantom parameters.
path : str, series : int | str
    DICOM folder (relative to the case file) and optional series choice.
"""

from __future__ import annotations

from typing import Any

from biofoot.config import Table
from biofoot.io.atomic import write_json
from biofoot.pipeline.runner import StageContext


def ct_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    source = opt.string("source", "phantom", choices=("phantom", "dicom"))
    if source == "dicom":
        path = opt.path("path", must_exist=True)
        series = opt.raw("series", None)
        return {"source": "dicom", "dicom_dir": str(path.resolve()), "series": series}
    from biofoot.imaging.dicom import write_ct
    from biofoot.imaging.phantom import make_phantom
    from biofoot.io.nifti import write_labels

    seed = opt.number("seed", 0, integer=True)
    spacing = opt.number("spacing", 1.0, check=lambda v: 0.2 <= v <= 3, expect="in 0.2..3 mm")
    side = opt.string("side", "right", choices=("right", "left"))
    ph = make_phantom(seed=seed, spacing=spacing, side=side)
    write_ct(
        ph.volume,
        ctx.work / "dicom",
        series_description=f"biofoot phantom seed {seed}",
        uid_seed=f"phantom-{seed}-{spacing}-{side}",
    )
    write_labels(ctx.work / "labels_truth.nii.gz", ph.labels, ph.volume.affine)
    truth = {
        "side": side,
        "bones": [
            {"label": lab, "name": name, "volume_mm3": round(ph.volumes_mm3[name], 3)}
            for lab, name in ph.names.items()
        ],
    }
    write_json(ctx.work / "truth.json", truth)
    return {
        "source": "phantom",
        "dicom_dir": str((ctx.out_root / ctx.name / "dicom").resolve()),
        "series": None,
        "n_bones": len(ph.names),
    }
