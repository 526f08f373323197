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
from biofoot.guards import Param
from biofoot.io.atomic import write_json
from biofoot.pipeline.runner import StageContext

#: Numeric options: unit, physical range, plausible range.
PARAMS = {
    "seed": Param("", 0, 2**32 - 1, integer=True),
    "spacing": Param("mm", 0.2, 3.0, plausible=(0.3, 2.0)),
}
OTHER = ("source", "side", "path", "series")


def precheck(opt: Table) -> None:
    """The DICOM folder must exist (read before any stage runs)."""
    if opt.string("source", "phantom", choices=("phantom", "dicom")) == "dicom":
        opt.path("path", must_exist=True)


def ct_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    source = opt.string("source", "phantom", choices=("phantom", "dicom"))
    if source == "dicom":
        path = opt.path("path", must_exist=True)
        series = opt.raw("series", None)
        return {"source": "dicom", "dicom_dir": str(path.resolve()), "series": series}
    from biofoot.imaging.dicom import write_ct
    from biofoot.imaging.phantom import make_phantom
    from biofoot.io.nifti import write_labels

    seed = opt.param("seed", PARAMS["seed"], 0)
    spacing = opt.param("spacing", PARAMS["spacing"], 1.0)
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
