"""The contact loop on a foot case, measured: active-set steps, CG iterations, checks.

Run: .venv/bin/python benchmarks/contact_loop.py [out/demo/solve/fe_case.toml ...] [--region-modes]

For each FE case with a ``[[contact]]`` (e.g. the solve stage's ``fe_case.toml`` of
``cases/demo.toml``) solves it and prints, per contact, the P1 start (iterations, seconds),
every fine Newton step (CG iterations, tolerance, line-search step, active and changed
points), and the acceptance checks: smallest contact pressure (kPa), largest penetration at an
inactive point (mm), contact force vs the applied normal load, final relative residual.
Figures: docs/fe_case.md ("Contact") and docs/foot_model.md ("Contact on the phantom demo").
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from biofoot import fem


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", default=["out/demo/solve/fe_case.toml"])
    ap.add_argument("--region-modes", action="store_true", help="per-bone rigid modes in AMG")
    args = ap.parse_args()
    for path in args.cases:
        model = fem.build_model(fem.read_case(path))
        model = replace(model, solver=replace(model.solver, region_modes=args.region_modes))
        t = time.perf_counter()
        r = fem.solve(model)
        wall = time.perf_counter() - t
        print(f"{path}: {model.n_dofs} DOFs, solve {wall:.1f} s, times {r.times}")
        for c in model.contacts:
            s = r.contact[c.name]
            applied = -float(model.f.reshape(-1, 3).sum(axis=0) @ c.normal)
            print(f"  {c.name}: start {s.get('coarse_start')}")
            for k, h in enumerate(s["newton"], 1):
                print(f"    step {k}: {h}")
            print(
                f"  iterations {s['active_set_iterations']}, CG {s['linear_iterations_total']}, "
                f"min p {s['min_pressure_kPa']:.3f} kPa, inactive penetration "
                f"{s['max_penetration_inactive_mm']:.4f} mm, force {s['normal_force_N']:.4f} N "
                f"of {applied:.4f} N ({(s['normal_force_N'] - applied) / applied:+.1e}), "
                f"residual {r.info.residual:.1e}, area {s['area_mm2'] / 100:.1f} cm2"
            )
        print(f"  max displacement {np.abs(r.displacement).max():.2f} mm")


if __name__ == "__main__":
    main()
