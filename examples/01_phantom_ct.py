"""Build the synthetic foot CT, write it as DICOM, read it back and compare.

Run: .venv/bin/python examples/01_phantom_ct.py
Ends by computing the largest HU difference after the DICOM round trip (expected 0).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from biofoot.imaging import make_phantom, read_ct, write_ct


def main(spacing: float = 2.0) -> float:
    ph = make_phantom(seed=0, spacing=spacing)
    with tempfile.TemporaryDirectory() as tmp:
        write_ct(ph.volume, Path(tmp) / "dicom")
        back = read_ct(Path(tmp) / "dicom")
    diff = float(np.abs(back.hu.astype(int) - ph.volume.hu.astype(int)).max())
    total = sum(ph.volumes_mm3.values()) / 1000
    print(f"{len(ph.names)} bones, {total:.1f} cm^3 of bone; round-trip max |dHU| = {diff:g}")
    return diff


if __name__ == "__main__":
    main()
