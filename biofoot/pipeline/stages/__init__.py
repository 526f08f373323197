"""The stage registry: name -> function, in pipeline order.

A stage is ``fn(ctx: StageContext, options: Table) -> dict`` writing its files into
``ctx.work``; see :mod:`biofoot.pipeline.runner`.
"""

from __future__ import annotations

from biofoot.pipeline.stages.ct import ct_stage
from biofoot.pipeline.stages.read import read_stage

STAGES = {
    "ct": ct_stage,
    "read": read_stage,
}

__all__ = ["STAGES"]
