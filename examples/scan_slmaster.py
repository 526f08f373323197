"""Reconstruct the SLMaster binocular capture (12-step + complementary Gray code, stereo)
with the shipped manifest and print the median RMS of local 11 x 11 px plane fits.
Ends with ``result`` = that median, mm (needs ../shared/data/fringe)."""

import tempfile
from pathlib import Path

from biofoot.scan import fpp

MANIFEST = Path(__file__).resolve().parent / "scans" / "slmaster_binocular.toml"


def main() -> float:
    with tempfile.TemporaryDirectory() as tmp:
        s = fpp.run(MANIFEST, tmp)
    print(
        f"{s['points']} points, baseline {s['baseline_mm']:.1f} mm, median local plane RMS "
        f"{s['local_plane_rms_median_mm']:.4f} mm over {s['local_plane_windows']} windows"
    )
    return s["local_plane_rms_median_mm"]


if __name__ == "__main__":
    result = main()
