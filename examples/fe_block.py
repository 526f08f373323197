"""Solve the example FE case cases/fe_block.toml (a soft block with a stiff inclusion, a
pressed top and a tension-only tendon) and report the tendon force and the top settlement.

Run: .venv/bin/python examples/fe_block.py [OUT_DIR]
Same as: .venv/bin/biofoot solve cases/fe_block.toml --out OUT_DIR
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from biofoot.fem import run_case

CASE = Path(__file__).resolve().parents[1] / "cases" / "fe_block.toml"


def main(out_dir: str | None = None) -> float:
    out = Path(out_dir) if out_dir else Path(tempfile.mkdtemp()) / "fe_block"
    s = run_case(CASE, out)
    print(f"{s['dofs']} DOFs, solver {s['solver']['name']}, {s['times_s']['total']:.1f} s")
    print(f"tendon force {s['spring_forces_N']['tendon']:.3f} N")
    print(f"max displacement {s['max_displacement_mm']:.4f} mm; results in {out}")
    return s["max_displacement_mm"]


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
