"""Two mirrors, one uncalibrated camera, end to end through the shipped manifest.

Renders the phantom foot's skin between two mirrors (70 degree wedge) with the virtual rig
(:mod:`biofoot.scan.virtual.mirrors`) from two camera poses, writes both snapshots, checks
that the rig's manifest is the shipped ``examples/scans/virtual_mirrors.toml``, runs
``biofoot scan mirrors`` on it (ten views) and prints the recovered focal length and mirror
angle against the truth and the hull's volume error. ``run()`` returns the summary (plus
the truth), the skin and the first rig.

    PYTHONPATH=. python examples/scan_mirrors.py [OUT_DIR]
"""

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
MANIFEST = HERE / "scans" / "virtual_mirrors.toml"
SIZE = (400, 300)
SKIN_STEP_MM = 7.0
VOXEL_MM = 3.0


def rigs():
    """The two camera poses: the standard rig, then 900 mm out, 750 mm up, 10 degrees to
    the other side of the bisector."""
    from biofoot.scan.virtual import mirrors

    return [
        mirrors.standard_rig(SIZE),
        mirrors.standard_rig(SIZE, distance=900.0, height=750.0, offset_deg=-10.0),
    ]


def make_data(folder: Path):
    """The phantom skin placed in the wedge, the first rig, and the written manifest."""
    from biofoot.fit.synthetic import phantom_skin
    from biofoot.scan.virtual import mirrors

    rs = rigs()
    skin = mirrors.place_object(phantom_skin(SKIN_STEP_MM))
    man = mirrors.write_mirror_dataset(folder, skin, rs, voxel=VOXEL_MM)
    return skin, rs[0], man


def run(out: Path | None = None):
    from biofoot.cli.main import main as cli

    out = Path(out) if out is not None else Path("out") / "examples" / "mirrors"
    skin, rig, man = make_data(out / "data")
    if man.read_text() != MANIFEST.read_text():
        raise SystemExit(f"{MANIFEST} differs from the rig's manifest {man}: regenerate it")
    rc = cli(
        [
            "scan",
            "mirrors",
            str(MANIFEST),
            "--root",
            str(out / "data"),
            "--out",
            str(out / "result"),
            "--force",
        ]
    )
    if rc:
        raise SystemExit(rc)
    s = json.loads((out / "result" / "summary.json").read_text())
    f_true = float(rig.camera.K[0, 0])
    s["truth"] = {
        "focal_px": f_true,
        "mirror_angle_deg": rig.opening_deg,
        "volume_mm3": float(skin.volume),
    }
    return s, skin, rig


def main(out: Path | None = None) -> dict:
    s, skin, rig = run(out)
    f_true = s["truth"]["focal_px"]
    err = 100 * (s["focal_px"] / f_true - 1)
    sys.stdout.write(
        f"focal {s['focal_px']:.2f} px (true {f_true:.2f}, {err:+.2f} %)"
        f", mirror angle {s['mirror_angle_deg']:.3f} deg (true {rig.opening_deg:g}), "
        f"hull volume {s['volume_mm3'] / skin.volume - 1:+.1%} vs the skin\n"
    )
    return s


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
