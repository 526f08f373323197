"""The case pipeline: ``biofoot run CASE.toml`` drives a chain of stages with files between them.

Each stage is a function registered in :data:`biofoot.pipeline.stages.STAGES`; it writes into
``<out>/<stage>/`` atomically, and is skipped when its parameters and upstream results are
unchanged (see :mod:`biofoot.pipeline.runner`).
"""

from biofoot.pipeline.runner import StageContext, run_case

__all__ = ["StageContext", "run_case"]
