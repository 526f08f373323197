"""CT → individually labelled, named bones and skin (see docs/segment.md).

Stages: feet split and side (:mod:`.feet`), skin and filled-bone masks (:mod:`.masks`),
joint-space sheetness (:mod:`.joints`), markers/watershed/merging (:mod:`.regions`), naming
(:mod:`.naming`), hints (:mod:`.seeds`), atlas seeds (:mod:`.atlas`), the pipeline
(:mod:`.pipeline`), the outputs (:mod:`.output`), label-map files (:mod:`.labelio`, NIfTI and
NRRD) and bone-by-bone scoring against a reference (:mod:`.evaluate`).
"""

from biofoot.imaging.segment.naming import ALL_NAMES
from biofoot.imaging.segment.pipeline import Segmentation, segment_ct
from biofoot.imaging.segment.seeds import Seed, read_seeds

__all__ = ["ALL_NAMES", "Seed", "Segmentation", "read_seeds", "segment_ct"]
