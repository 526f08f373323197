"""A CT we did not scan, made from the phantom: hollow bones, grey values not HU, a field of view
that cuts the metatarsals, a left foot. The full variant table (VHF) is
``benchmarks/segment_corpus.py``."""

from __future__ import annotations

import numpy as np
import pytest

from biofoot.imaging import Volume
from biofoot.imaging.segment import segment_ct
from biofoot.imaging.segment.corpus import make_variant
from biofoot.imaging.segment.evaluate import score_bones
from biofoot.imaging.segment.fov import status_of

#: Corpus acceptance (issue 13): Dice of a correct bone, bones correct of 14.
DICE_CORPUS = 0.90
MIN_CORRECT = 12


@pytest.mark.slow
def test_hollow_grey_cut_left_phantom(phantom):
    vol, lab = phantom.volume, np.asarray(phantom.labels)
    hu = np.asarray(vol.hu, np.float32)
    # cancellous bone barely above soft tissue (70 HU): the bones are hollow cortical shells
    hu = np.where((lab > 0) & (hu < 800), hu - 230, hu)
    # the view cuts the metatarsal shafts: rows run from the toes (row 0) to the heel
    mt1 = np.argwhere(lab == next(k for k, n in phantom.names.items() if n == "metatarsal_1"))
    cut = int(np.median(mt1[:, 1]))
    aff = np.array(vol.affine, float)
    aff[:3, 3] = vol.index_to_patient([[0, cut, 0]])[0]
    src = Volume(hu[:, cut:], vol.spacing, aff)
    case = make_variant("mirror", src, lab[:, cut:], phantom.names)
    grey = Volume(0.6 * np.asarray(case.volume.hu) + 250.0, src.spacing, src.affine)
    seg = segment_ct(grey)  # side auto; levels, hollow filling from the CT itself
    assert seg.sides == ("left",)
    assert not seg.levels.calibrated and abs(seg.levels.scale - 0.6) < 0.02
    scores = score_bones(seg.labels, seg.names, case.labels, case.names)
    good = [s.name for s in scores if s.status == "correct" and s.dice >= DICE_CORPUS]
    assert len(good) >= MIN_CORRECT, [(s.name, s.status, round(s.dice, 2)) for s in scores]
    by = {n: k for k, n in seg.names.items()}
    for i in range(1, 6):  # every metatarsal cut by the view is reported truncated
        name = f"metatarsal_{i}"
        if name in by:
            assert status_of(seg.labels == by[name], seg.affine)[0] == "truncated", name
    assert status_of(seg.labels == by["calcaneus"], seg.affine)[0] == "complete"
