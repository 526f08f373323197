"""The stage registry: name -> function, in pipeline order.

A stage is ``fn(ctx: StageContext, options: Table) -> dict`` writing its files into
``ctx.work``; see :mod:`biofoot.pipeline.runner`.
"""

from __future__ import annotations

from biofoot.pipeline.runner import StageSchema
from biofoot.pipeline.stages import ct, mesh, read, rebuild, report, segment, solve
from biofoot.pipeline.stages.ct import ct_stage
from biofoot.pipeline.stages.mesh import mesh_stage
from biofoot.pipeline.stages.read import read_stage
from biofoot.pipeline.stages.rebuild import rebuild_stage
from biofoot.pipeline.stages.report import report_stage
from biofoot.pipeline.stages.segment import segment_stage
from biofoot.pipeline.stages.solve import solve_stage

STAGES = {
    "ct": ct_stage,
    "read": read_stage,
    "segment": segment_stage,
    "rebuild": rebuild_stage,
    "mesh": mesh_stage,
    "solve": solve_stage,
    "report": report_stage,
}

#: Stage name -> the declarations the runner checks before the first stage runs.
SCHEMAS = {
    name: StageSchema(
        mod.PARAMS,
        mod.OTHER,
        getattr(mod, "precheck", None),
        getattr(mod, "inputs", None),
    )
    for name, mod in {
        "ct": ct,
        "read": read,
        "segment": segment,
        "rebuild": rebuild,
        "mesh": mesh,
        "solve": solve,
        "report": report,
    }.items()
}

__all__ = ["SCHEMAS", "STAGES"]
