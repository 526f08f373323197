"""Laser stripe on the virtual rig, end to end through the shipped manifest.

The foot-sized ellipsoid resting on a stage, swept 4 frames of 40 mm under a light sheet
(:mod:`biofoot.scan.virtual.laser`: 256 x 192 px, 10 % speckle, 1 grey level of noise), with
three flat-target images for the light-plane calibration; checks that the rig's manifest is
the shipped ``examples/scans/virtual_laser.toml``, runs ``biofoot scan laser`` on it and
prints the RMS distance of the points to the true surface.

    PYTHONPATH=. python examples/scan_laser_sweep.py [OUT_DIR]
"""

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
MANIFEST = HERE / "scans" / "virtual_laser.toml"
SIZE = (256, 192)


def make_data(folder: Path):
    """The scene (solid on the stage) and the written manifest."""
    import trimesh

    from biofoot.scan.virtual import laser, views

    solid = views.foot_solid(subdivisions=3)
    solid.apply_translation((0, 0, 35.0))  # resting on the stage
    scene = trimesh.util.concatenate([solid, laser.stage()])
    rig = laser.standard_rig(size=SIZE)
    man = laser.write_laser_dataset(folder, scene, rig, frames=4, step=40.0, start=-60.0)
    return scene, man


def run(out: Path | None = None, data: Path | None = None):
    """Run the shipped manifest on ``data`` (made there when absent); returns the summary
    and the RMS distance (mm) of every fourth point to the true surface."""
    import trimesh

    from biofoot.cli.main import main as cli
    from biofoot.scan.cloud import read_ply

    out = Path(out) if out is not None else Path("out") / "examples" / "laser"
    data = Path(data) if data is not None else out / "data"
    scene, man = make_data(data)
    if man.read_text() != MANIFEST.read_text():
        raise SystemExit(f"{MANIFEST} differs from the rig's manifest {man}: regenerate it")
    args = ["scan", "laser", str(MANIFEST), "--root", str(data), "--out", str(out / "result")]
    if cli([*args, "--force"]):
        raise SystemExit("biofoot scan laser failed")
    s = json.loads((out / "result" / "summary.json").read_text())
    p = read_ply(out / "result" / "points.ply").points
    _, d, _ = trimesh.proximity.closest_point(scene, p[::4])
    return s, float(np.sqrt(np.mean(d**2)))


if __name__ == "__main__":
    s, rms = run(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
    sys.stdout.write(f"{s['points']} points, RMS {rms:.3f} mm to the true surface\n")
