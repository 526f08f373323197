"""Stage ``solve``: one foot load case on the mesh of stage ``mesh`` (biofoot.fem engine).

Options (``[stages.solve]``, see :class:`biofoot.model.case.LoadCase`)
----------------------------------------------------------------------
materials : str
    Material set (default ``models/foot.toml`` of the package; relative to the case file).
ground_reaction_N : float
    Net load through the foot into the insole (default 350 N: half body weight, standing).
achilles_fraction : float
    Achilles force / ground reaction (default 0.5).
direction : "plane" | "leg"
    Loads along the insole normal (default) or the talar load along the leg axis.
insole : str
    Insole material: ``insole_soft`` (default) or ``insole_rigid``.
fascia, ligaments : bool
    Include the plantar fascia / plantar ligament springs (default true).
talar_patch_mm, achilles_patch_mm, spring_patch_mm : float
    Patch radii of the loads and spring ends.
solver : "amg" (default) | "auto" | "direct" | "cg"

Outputs: ``fe_case.toml`` (the generated engine case), ``result.vtu``, ``fe_summary.json``
(engine summary), ``summary.json`` (pressure, measures, spring forces), ``pressure.npz``.
"""

from __future__ import annotations

from typing import Any

from biofoot.config import Table
from biofoot.errors import InputError
from biofoot.pipeline.runner import StageContext


def solve_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    from biofoot.model.case import LoadCase
    from biofoot.model.run import DEFAULT_MATERIALS, solve_foot

    materials = opt.path("materials", None, must_exist=True) or DEFAULT_MATERIALS
    load = LoadCase.from_table(opt)
    src = ctx.upstream.get("mesh")
    if src is None:
        raise InputError(f"{opt.where}: stage 'solve' needs stage 'mesh' before it")
    fr = solve_foot(src, ctx.work, load, name=ctx.out_root.name, materials=materials)
    return {
        "pressure": fr.summary["pressure"],
        "measures": fr.summary["measures"],
        "solver": fr.summary["solver"],
    }
