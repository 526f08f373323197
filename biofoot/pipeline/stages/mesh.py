"""Stage ``mesh``: bone and skin STLs -> multi-region tet mesh with insole, frame and springs.

Options (``[stages.mesh]``)
---------------------------
preset : "tiny" | "coarse" | "standard"
    Mesh size (see :data:`biofoot.model.mesh.PRESETS`).
insole_thickness : float
    Insole slab thickness (mm, default 8).
support : "bonded" | "contact" | "ground"
    How the foot stands (default "bonded"): in unilateral contact with a separate insole slab
    whose top passes through the lowest skin point, on a rigid ground plane, or glued to an
    insole under a sole cut ``contact_depth`` above the plane (the footprint is then chosen,
    not computed).
contact_depth : float
    ``support = "bonded"`` only: the sole is cut this far above the support plane (mm,
    default 1.5).
min_gap : float
    Smallest gap kept between bone surfaces (mm, default 1).
cartilage_gap : float
    Soft tissue in joint gaps narrower than this becomes cartilage (mm, default 2.5; 0 = off).
tilt_deg : float
    Rotate the support plane about the medial axis (+ lifts the forefoot: heel strike).
min_dihedral_deg, min_scaled_jacobian : float
    Quality thresholds; a mesh below them is an error.

Input: the STLs of stage ``rebuild`` (or ``segment`` when there is no rebuild stage).
Outputs: ``mesh.vtu``, ``mesh.msh`` (+ ``mesh.regions.json``), ``model.json`` (frame,
landmarks, springs), ``quality.json``, ``quality.png``.
"""

from __future__ import annotations

from typing import Any

from biofoot.config import Table
from biofoot.errors import InputError
from biofoot.pipeline.runner import StageContext


def mesh_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    from biofoot.model.build import SUPPORTS, MeshOptions, build_foot_model, write_model
    from biofoot.model.mesh import PRESETS
    from biofoot.model.quality import QualityThresholds
    from biofoot.model.surfaces import read_surfaces

    d = MeshOptions()
    pos = {"check": lambda v: v > 0, "expect": "> 0 mm"}
    th = QualityThresholds(
        opt.number(
            "min_dihedral_deg",
            d.thresholds.min_dihedral_deg,
            check=lambda v: 0 <= v < 60,
            expect="in 0..60 deg",
        ),
        opt.number(
            "min_scaled_jacobian",
            d.thresholds.min_scaled_jacobian,
            check=lambda v: -1 <= v < 1,
            expect="in -1..1",
        ),
    )
    if opt.has("contact_depth") and opt.raw("support", d.support) != "bonded":
        from biofoot.errors import ConfigError

        raise ConfigError(
            f'{opt.where}: contact_depth applies to support = "bonded" only (the contact '
            'models find their own footprint); remove it or set support = "bonded"'
        )
    opts = MeshOptions(
        preset=opt.string("preset", d.preset, choices=tuple(PRESETS)),
        insole_thickness=opt.number("insole_thickness", d.insole_thickness, **pos),
        support=opt.string("support", d.support, choices=SUPPORTS),
        contact_depth=opt.number("contact_depth", d.contact_depth, **pos),
        min_gap=opt.number("min_gap", d.min_gap, **pos),
        cartilage_gap=opt.number(
            "cartilage_gap", d.cartilage_gap, check=lambda v: v >= 0, expect=">= 0 mm"
        ),
        tilt_deg=opt.number(
            "tilt_deg", d.tilt_deg, check=lambda v: -45 <= v <= 45, expect="in -45..45 deg"
        ),
        thresholds=th,
    )
    src = ctx.upstream.get("rebuild", ctx.upstream.get("segment"))
    if src is None:
        raise InputError(f"{opt.where}: stage 'mesh' needs stage 'segment' (or 'rebuild') first")
    bones, skin = read_surfaces(src)
    model = build_foot_model(bones, skin, opts)
    summary = write_model(model, ctx.work)
    summary["preset"] = opts.preset
    summary["source"] = str(src)
    return summary
