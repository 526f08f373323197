"""Rebuild two phantom bones as smooth B-spline solids, write STEP, and add their capsule.

Run: .venv/bin/python examples/rebuild_phantom.py [OUT_DIR]
Ends by computing the smaller share of surface within ±0.3 mm (both directions, both bones).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from biofoot.geometry import make_capsules, rebuild_bone, write_rebuild
from biofoot.imaging import make_phantom
from biofoot.imaging.surfaces import mask_surface


def main(out_dir: str | None = None, spacing: float = 1.0) -> float:
    ph = make_phantom(seed=0)
    label = {name: k for k, name in ph.names.items()}
    bones = {
        n: mask_surface(ph.labels == label[n], ph.volume.affine, name=n)
        for n in ("talus", "navicular")
    }
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(out_dir or tmp)
        worst = 1.0
        rebuilt = {}
        for name, mesh in bones.items():
            rb = rebuild_bone(mesh, spacing, name=name)
            rebuilt[name] = rb.mesh
            rep = write_rebuild(rb, out, png=False)
            worst = min(worst, rep["within_0.3mm"])
            print(
                f"{name:10s} {100 * rep['within_0.3mm']:.2f} % within ±0.3 mm, "
                f"max |d| {rep['max_abs_mm']:.2f} mm, "
                f"volume error {rep['volume_error_pct']:+.3f} %, "
                f"STEP round trip {rep['step_roundtrip']['error_pct']:+.1e} %"
            )
        for name, cap in make_capsules(rebuilt, pitch=0.4).items():
            t = cap.thickness_mm
            print(f"{name}: {cap.volume_mm3:.0f} mm^3, width {t['min']:.2f}..{t['max']:.2f} mm")
    return worst


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
