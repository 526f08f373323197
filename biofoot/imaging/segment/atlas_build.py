"""Build ``data/atlases.json`` (the stored references of :mod:`.atlas`, package data).

``python -m biofoot.imaging.segment.atlas_build CT_DIR [OUT.json]`` segments both VHF feet with
their seed files (``cases/vhf_right_seeds.toml``, ``cases/vhf_left_seeds.toml``, the seeded
route: no atlas involved), takes the truth of the default phantom, and writes each as an
:class:`.atlas.Atlas` (surface points, seeds per bone and the label map, zlib + base64) into
the JSON data file read at run time.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import numpy as np

from biofoot.anatomy import BONE_NAMES
from biofoot.imaging.segment.atlas import (
    ATLAS_FILE,
    Atlas,
    atlas_from_labels,
    encode_labels,
    encode_points,
)
from biofoot.io.atomic import atomic_path

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[3]
#: Bones given a seed in a reference.
SEEDED = BONE_NAMES
#: Labels kept in a VHF reference's label map besides the seeded bones (name prefix).
TOES = "phalanges_"


def vhf_atlases(ct_dir) -> list[Atlas]:
    """The two VHF references, from the seeded segmentations of ``ct_dir``."""
    from biofoot.imaging import read_ct
    from biofoot.imaging.segment import read_seeds, segment_ct

    vol = read_ct(ct_dir)
    out = []
    for side in ("right", "left"):
        seeds, _ = read_seeds(ROOT / "cases" / f"vhf_{side}_seeds.toml")
        seg = segment_ct(vol, side=side, seeds=seeds)
        # the 14 bones get seeds; the toes are in the label map too (their transferred
        # labels are the toe markers of the flood: pipeline.prior_toe_markers)
        names = {k: n for k, n in seg.names.items() if n in SEEDED or n.startswith(TOES)}
        out.append(
            atlas_from_labels(
                seg.labels,
                names,
                seg.affine,
                seg.spacing,
                seeded=SEEDED,
                side=side,
                name=f"vhf_{side}",
                source=f"Visible Human Female {side} foot, seeded segmentation "
                f"(cases/vhf_{side}_seeds.toml); Visible Human Project, U.S. NLM",
            )
        )
    return out


def phantom_atlas() -> Atlas:
    """The reference of the default phantom's truth (right foot)."""
    from biofoot.imaging import make_phantom

    ph = make_phantom(seed=0)
    return atlas_from_labels(
        ph.labels,
        ph.names,
        ph.volume.affine,
        ph.volume.spacing,
        side="right",
        name="phantom",
        source="biofoot phantom truth (make_phantom(seed=0), analytic bones, no toes)",
    )


def data_text(atlases: list[Atlas]) -> str:
    """JSON text of the package data file holding ``atlases`` (see :func:`.atlas._atlas_file`)."""
    d = {
        a.name: {
            "side": a.side,
            "source": a.source,
            "seeds": {
                k: [[float(x) for x in q] for q in np.reshape(v, (-1, 3))]
                for k, v in a.seeds.items()
            },
            "points": encode_points(a.points),
        }
        for a in atlases
    }
    for a in atlases:
        if a.labels is not None:
            d[a.name]["labels"] = {
                "shape": [int(n) for n in a.labels.shape],
                "affine": [round(float(x), 6) for x in np.ravel(a.label_affine)],
                "names": {str(k): n for k, n in sorted(a.label_names.items())},
                "data": encode_labels(a.labels),
            }
    return json.dumps(d, indent=1, sort_keys=True) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ct = argv[0] if argv else str(ROOT.parent / "shared" / "data" / "ct" / "vhf-feet")
    out = Path(argv[1]) if len(argv) > 1 else Path(__file__).with_name("data") / ATLAS_FILE
    atlases = [*vhf_atlases(ct), phantom_atlas()]
    with atomic_path(out) as tmp:
        Path(tmp).write_text(data_text(atlases), encoding="utf-8")
    log.info("wrote %s (%s)", out, ", ".join(a.name for a in atlases))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
