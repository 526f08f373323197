"""Soft vs rigid insole from two solved foot cases: zone peaks, changes, rim check, contact checks.

Run (after two pipeline runs that differ only in the insole material)::

    .venv/bin/biofoot run cases/vhf_right.toml --out out/vhf_soft
    .venv/bin/biofoot run cases/vhf_right.toml --out out/vhf_rigid \\
        --set 'solve.insole="insole_rigid"'
    .venv/bin/python benchmarks/insole_compare.py out/vhf_soft out/vhf_rigid

Prints, per run, the contact checks (smallest contact pressure kPa, largest penetration at an
inactive point mm, contact force vs applied load, active-set iterations, final residual),
solver times and peak memory; then the peak pressure per zone (heel, midfoot, metatarsal
heads 1-5, hallux, kPa) of both runs and the soft-vs-rigid change beside Cheung & Zhang
(2005: heel -31.6 %, metatarsal heads -40.7 %); and whether each run's peak facet is a *rim*
facet (a contact facet, > 2 kPa, sharing a corner with a facet that carries no contact).
Figures: docs/foot_model.md ("The real CT with contact").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

#: Cheung & Zhang 2005 (Arch Phys Med Rehabil 86:353), soft vs rigid flat insole.
PUBLISHED = {"heel": -31.6, "mth": -40.7}
CONTACT_KPA = 2.0


def rim_check(stage: Path) -> dict:
    """The peak facet of ``pressure.npz`` and the largest pressure on a rim facet (kPa)."""
    d = np.load(stage / "pressure.npz")
    p, facets = d["pressure_kPa"], d["facets"]
    on = p > CONTACT_KPA
    off_nodes = np.zeros(int(facets.max()) + 1, bool)
    off_nodes[facets[~on].ravel()] = True
    rim = on & off_nodes[facets].any(axis=1)
    k = int(np.argmax(p))
    return {
        "peak_kPa": float(p[k]),
        "peak_is_rim": bool(rim[k]),
        "rim_max_kPa": float(p[rim].max()) if rim.any() else 0.0,
        "p95_kPa": float(np.percentile(p[on], 95)) if on.any() else 0.0,
    }


def mth_peak(zones: dict) -> float:
    return max(zones[f"mth{i}"]["peak_kPa"] for i in range(1, 6) if f"mth{i}" in zones)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("soft", type=Path, help="case output folder (soft insole)")
    ap.add_argument("rigid", type=Path, help="case output folder (rigid insole)")
    args = ap.parse_args()
    runs = {}
    for name, out in (("soft", args.soft), ("rigid", args.rigid)):
        s = json.loads((out / "solve" / "summary.json").read_text())
        runs[name] = s
        c = s.get("contact", {}).get("plantar")
        sv = s["solver"]
        print(
            f"{name} ({out}): insole {s['load']['insole']}, {sv['dofs']} DOFs, "
            f"solve {sv['total_s']:.0f} s, peak RSS {sv['peak_rss_mb']:.0f} MB, "
            f"times {sv['times_s']}"
        )
        if c:
            print(
                f"  contact: {c['active_set_iterations']} active-set iterations, "
                f"{c['linear_iterations_total']} CG iterations, min pressure "
                f"{c['min_pressure_kPa']:.3f} kPa, max penetration inactive "
                f"{c['max_penetration_inactive_mm']:.4f} mm, normal force "
                f"{c['normal_force_N']:.5f} N of {s['pressure']['applied_load_N']:.1f} N, "
                f"area {c['area_mm2'] / 100:.1f} cm2, max slip {c['max_slip_mm']:.2f} mm"
            )
        print(
            f"  final residual {sv['residual']:.2e}; islands "
            f"{s['pressure']['footprint_islands']}; measures {s['measures']}"
        )
        print(f"  rim check: {rim_check(out / 'solve')}")
    zs, zr = runs["soft"]["zones"], runs["rigid"]["zones"]
    print("\n| zone | soft kPa | rigid kPa | change | published |")
    print("|---|---|---|---|---|")
    for z in zs:
        a, b = zs[z]["peak_kPa"], zr.get(z, {}).get("peak_kPa", 0.0)
        ch = f"{100 * (a - b) / b:+.1f} %" if b > 0 else "-"
        pub = f"{PUBLISHED['heel']:+.1f} %" if z == "heel" else ""
        print(f"| {z} | {a:.1f} | {b:.1f} | {ch} | {pub} |")
    a, b = mth_peak(zs), mth_peak(zr)
    print(
        f"| metatarsal heads (max of 1-5) | {a:.1f} | {b:.1f} | {100 * (a - b) / b:+.1f} % | "
        f"{PUBLISHED['mth']:+.1f} % |"
    )


if __name__ == "__main__":
    main()
