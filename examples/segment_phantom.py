"""Segment the synthetic phantom into named bones and measure it against the exact truth.

Run: ``.venv/bin/python examples/segment_phantom.py``; ends by computing the smallest
per-bone Dice coefficient (about 0.99).
"""

import numpy as np

from biofoot.imaging import make_phantom
from biofoot.imaging.segment import segment_ct

ph = make_phantom()
seg = segment_ct(ph.volume, side="right")
by_name = {n: k for k, n in seg.names.items()}
dice = {}
for label, name in ph.names.items():
    truth = ph.labels == label
    got = seg.labels == by_name.get(name, -1)
    dice[name] = 2 * np.sum(truth & got) / (truth.sum() + got.sum())
    print(f"{name:24s} Dice {dice[name]:.3f}")
min_dice = min(dice.values())
print(f"smallest Dice: {min_dice:.3f}")
