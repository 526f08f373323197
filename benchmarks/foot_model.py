"""Foot model benchmark: mesh presets on the phantom, soft vs rigid insole, fascia on/off.

Run: .venv/bin/python benchmarks/foot_model.py [--presets tiny coarse] [--solve coarse]

Prints per preset: surfaces + Gmsh time, tets, nodes, min dihedral / 1st percentile; and for the
solved preset: DOFs, solver time and iterations, peak pressure heel / forefoot soft vs rigid
beside Cheung & Zhang 2005 (-31.6 % heel, -40.7 % metatarsal), navicular drop with and without
the plantar fascia, contact force vs applied load. Timings depend on machine load: report them
with the load they were measured under.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from biofoot.imaging import make_phantom
from biofoot.imaging.surfaces import mask_surface
from biofoot.model.build import MeshOptions, build_foot_model, write_model
from biofoot.model.case import LoadCase
from biofoot.model.run import solve_foot


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", nargs="+", default=["tiny", "coarse"])
    ap.add_argument("--solve", default="tiny", help="preset to solve (soft, rigid, no fascia)")
    args = ap.parse_args()
    ph = make_phantom()
    a = ph.volume.affine
    bones = {n: mask_surface(ph.labels == k, a, name=n) for k, n in ph.names.items()}
    skin = mask_surface(ph.skin, a, target_faces=20000, name="skin")
    models = {}
    print(
        f"{'preset':10s} {'surf s':>7s} {'gmsh s':>7s} {'tets':>8s} {'nodes':>7s} "
        f"{'min dih':>8s} {'p1 dih':>7s}"
    )
    for p in args.presets:
        t = time.perf_counter()
        m = build_foot_model(bones, skin, MeshOptions(preset=p))
        q = m.quality
        print(
            f"{p:10s} {m.timings['surfaces']:7.1f} {m.timings['tet_mesh']:7.1f} "
            f"{q['elements']:8d} {q['nodes']:7d} {q['min_dihedral_deg']:8.2f} "
            f"{q['dihedral_p1_deg']:7.2f}   total {time.perf_counter() - t:.1f} s"
        )
        models[p] = m
    m = models.get(args.solve) or build_foot_model(bones, skin, MeshOptions(preset=args.solve))
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_model(m, d)
        res = {}
        for key, load in {
            "soft": LoadCase(),
            "rigid": LoadCase(insole="insole_rigid"),
            "no_fascia": LoadCase(fascia=False),
        }.items():
            (d / key).mkdir()
            t = time.perf_counter()
            res[key] = solve_foot(d, d / key, load, mesh=m.mesh).summary
            s = res[key]["solver"]
            print(
                f"solve {key:9s}: {s['dofs']} DOFs, {s['name']} {s['iterations']} it, "
                f"{time.perf_counter() - t:.1f} s, peak RSS {s['peak_rss_mb']:.0f} MB"
            )
    soft, rigid = res["soft"]["pressure"], res["rigid"]["pressure"]
    for zone, ref in (("heel", -0.316), ("forefoot", -0.407)):
        k = f"peak_{zone}_kPa"
        print(
            f"peak {zone:8s}: soft {soft[k]:7.1f} kPa, rigid {rigid[k]:7.1f} kPa, "
            f"change {soft[k] / rigid[k] - 1:+.1%} (Cheung & Zhang 2005: {ref:+.1%})"
        )
    print(
        f"contact force {soft['contact_force_N']:.3f} N vs applied {soft['applied_load_N']:.3f} N"
        f" (rel. error {soft['force_balance_rel_error']:.1e}); contact area "
        f"{soft['contact_area_mm2'] / 100:.1f} cm2"
    )
    for key in ("soft", "no_fascia"):
        ms = res[key]["measures"]
        print(
            f"{key:9s}: navicular drop {ms['navicular_drop_mm']:.3f} mm, arch height change "
            f"{ms['arch_height_change_mm']:.3f} mm, subtalar slip {ms['subtalar_slip_mm']:.3f} "
            f"mm, MT1 head {ms['mt1_head_displacement_magnitude_mm']:.3f} mm"
        )


if __name__ == "__main__":
    main()
