"""Bone names: the one vocabulary shared by the phantom, segmentation, rebuild and FE model.

Names are lower case with underscores; file names (``<name>.stl``) and case files use them.
"""

from __future__ import annotations

#: Distal leg bones present in a foot/ankle CT.
LEG_BONES = ("tibia", "fibula")
#: Tarsal bones.
TARSALS = (
    "calcaneus",
    "talus",
    "navicular",
    "cuboid",
    "medial_cuneiform",
    "intermediate_cuneiform",
    "lateral_cuneiform",
)
#: Metatarsals, medial (1, big toe) to lateral (5).
METATARSALS = tuple(f"metatarsal_{k}" for k in range(1, 6))
#: Foot bones (tarsals and metatarsals).
FOOT_BONES = (*TARSALS, *METATARSALS)
#: The 14 bones in label order (label = index + 1): calcaneus, talus, leg bones, the rest.
BONE_NAMES = (*TARSALS[:2], *LEG_BONES, *TARSALS[2:], *METATARSALS)
#: Phalanges grouped per toe (ray 1..5).
PHALANX_GROUPS = tuple(f"phalanges_{k}" for k in range(1, 6))
