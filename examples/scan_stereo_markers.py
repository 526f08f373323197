"""Marker stereo on the virtual rig, end to end through the shipped manifest.

Twelve calibrated cameras (256 x 192 px) around the foot-sized ellipsoid with dark skin
markers (:mod:`biofoot.scan.virtual.markers`, 1 grey level of noise), written with their
OpenCV calibrations; checks that the rig's manifest is the shipped
``examples/scans/virtual_markers.toml``, runs ``biofoot scan stereo`` on it and prints the
RMS distance of the reconstructed markers to the true centres.

    PYTHONPATH=. python examples/scan_stereo_markers.py [OUT_DIR]
"""

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MANIFEST = HERE / "scans" / "virtual_markers.toml"
SIZE = (256, 192)
NOISE = 1.0  # grey levels


def make_data(folder: Path):
    """The solid, cameras and marker centres, and the written manifest."""
    from biofoot.scan.virtual import markers, views

    solid = views.foot_solid(subdivisions=3)
    cams = views.ring(12, size=SIZE, fov_deg=34.0, radius=500, height=350)
    mk = markers.marker_points(solid, 120, min_z=-10)
    man = markers.write_marker_dataset(folder, solid, cams, mk, noise=NOISE, supersample=2)
    return solid, cams, mk, man


def run(out: Path | None = None, data: Path | None = None):
    """Run the shipped manifest on ``data`` (made there when absent); returns the summary
    and the RMS distance (mm) of the points to the true marker centres."""
    from scipy.spatial import cKDTree

    from biofoot.cli.main import main as cli
    from biofoot.scan.cloud import read_ply

    out = Path(out) if out is not None else Path("out") / "examples" / "stereo"
    data = Path(data) if data is not None else out / "data"
    _, _, mk, man = make_data(data)
    if man.read_text() != MANIFEST.read_text():
        raise SystemExit(f"{MANIFEST} differs from the rig's manifest {man}: regenerate it")
    args = ["scan", "stereo", str(MANIFEST), "--root", str(data), "--out", str(out / "result")]
    if cli([*args, "--force"]):
        raise SystemExit("biofoot scan stereo failed")
    s = json.loads((out / "result" / "summary.json").read_text())
    d, _ = cKDTree(mk).query(read_ply(out / "result" / "points.ply").points)
    return s, float(np.sqrt(np.mean(d**2)))


if __name__ == "__main__":
    s, rms = run(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
    sys.stdout.write(f"{s['points']} markers, RMS {rms:.3f} mm to the true centres\n")
