"""Du-Wang phase-to-height calibration on the virtual scanner, end to end through a manifest.

Renders reference planes with the thesis rig (small camera for speed), fits the 23-coefficient
rational model, writes it as an OpenCV FileStorage file, writes a capture of each thesis plane
(0, 23.3, 30.4, 51.4, 60.6 mm) with a ``method = "du-wang"`` manifest, runs
``biofoot.scan.fpp.run`` on it and prints the height error of each plane.
Ends with ``result`` = the worst absolute mean height error, mm.
"""

import tempfile
from pathlib import Path

import numpy as np

from biofoot.io.atomic import write_text
from biofoot.scan import fpp, virtual
from biofoot.scan.fpp import calib_height, patterns, phase, unwrap
from biofoot.scan.virtual import rig, synth

SIZE = (160, 120)
COUNTS = (1.0, 3.0, 9.0, 36.0)
CAL_PLANES = (-8.0, 15.0, 40.0, 70.0)
THESIS_PLANES = (0.0, 23.3, 30.4, 51.4, 60.6)

MANIFEST = """method = "du-wang"
[pattern]
projector_size = [{w}, {h}]
steps = 4
counts = [1, 3, 9, 36]
[images]
camera = "images/cap_*.png"
[calibration]
file = "../du_wang.yml"
"""


def main() -> float:
    cam, proj = rig.thesis_rig(SIZE)
    light = virtual.Lighting(noise=1.0)
    phases = []
    for i, h in enumerate(CAL_PLANES):
        imgs, _ = synth.capture(
            [virtual.Plane((0, 0, h))], cam, proj, counts=COUNTS, seed=i, light=light
        )
        wr = [phase.nstep_phase(imgs[4 * k : 4 * k + 4]).phase for k in range(len(COUNTS))]
        phases.append(unwrap.hierarchical(wr, list(COUNTS)))
    model = calib_height.fit_du_wang(phases, list(CAL_PLANES))
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        calib_height.write_du_wang(tmp / "du_wang.yml", model, cam)
        for k, h in enumerate(THESIS_PLANES):
            imgs, _ = synth.capture(
                [virtual.Plane((0, 0, h))], cam, proj, counts=COUNTS, seed=50 + k, light=light
            )
            folder = tmp / f"plane_{k}"
            patterns.write_png_sequence(imgs, folder / "images", "cap_")
            write_text(folder / "manifest.toml", MANIFEST.format(w=proj.size[0], h=proj.size[1]))
            fpp.run(folder / "manifest.toml", folder / "out")
            from biofoot.scan.cloud import read_ply

            z = read_ply(folder / "out" / "points.ply").points[:, 2]
            print(
                f"plane {h:5.1f} mm: {z.size} points, mean error {z.mean() - h:+.4f} mm, "
                f"std {z.std():.4f} mm"
            )
            worst = max(worst, abs(float(np.mean(z)) - h))
    print(f"Du-Wang fit RMS {model.rms:.4f} mm; worst mean error {worst:.4f} mm")
    return worst


if __name__ == "__main__":
    result = main()
