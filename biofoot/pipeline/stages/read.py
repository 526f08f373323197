"""Stage ``read``: read the CT series back, write its summary and a picture of three slices.

Outputs: ``summary.json``, ``summary.txt``, ``slices.png``. No options.
"""

from __future__ import annotations

from typing import Any

from biofoot.config import Table
from biofoot.io.atomic import write_json, write_text
from biofoot.pipeline.runner import StageContext

PARAMS: dict = {}
OTHER: tuple = ()


def read_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    from biofoot.imaging.dicom import read_ct
    from biofoot.imaging.summary import format_summary, volume_summary
    from biofoot.viz.slices import save_orthogonal_slices

    ct = ctx.results["ct"]
    vol = read_ct(ct["dicom_dir"], series=ct.get("series"))
    summary = volume_summary(vol)
    write_json(ctx.work / "summary.json", summary)
    write_text(ctx.work / "summary.txt", format_summary(summary))
    save_orthogonal_slices(vol, ctx.work / "slices.png")
    return summary
