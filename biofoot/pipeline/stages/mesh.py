"""Stage ``mesh``: bone and skin STLs -> multi-region tet mesh with insole, frame and springs.

Options (``[stages.mesh]``)
---------------------------
preset : "tiny" | "coarse" | "standard"
    Mesh size (see :data:`biofoot.model.mesh.PRESETS`).
bone_edge, skin_edge, max_size : float
    Override the preset's bone and skin surface edge lengths and largest tet edge (mm; each
    one given replaces the preset's value; e.g. the tests' coarsest foot,
    ``tests/data/sweep_foot.toml``).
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
    Quality thresholds; a mesh still below them after the sliver repairs is an error.

Input: the STLs of stage ``rebuild`` (or ``segment`` when there is no rebuild stage).
Outputs: ``mesh.vtu``, ``mesh.msh`` (+ ``mesh.regions.json``), ``model.json`` (frame,
landmarks, springs), ``quality.json``, ``quality.png``.
"""

from __future__ import annotations

from typing import Any

from biofoot.config import Table
from biofoot.errors import InputError
from biofoot.guards import Param
from biofoot.pipeline.runner import StageContext

#: Numeric options: unit, physical range, plausible range (an insole 1-50 mm).
PARAMS = {
    "insole_thickness": Param("mm", 0.0, 200.0, plausible=(1.0, 50.0), open_lo=True),
    "contact_depth": Param("mm", 0.0, 50.0, plausible=(0.2, 10.0), open_lo=True),
    "min_gap": Param("mm", 0.0, 20.0, plausible=(0.2, 5.0), open_lo=True),
    "cartilage_gap": Param("mm", 0.0, 20.0, plausible=(0.0, 5.0)),
    "tilt_deg": Param("deg", -45.0, 45.0, plausible=(-30.0, 30.0)),
    "bone_edge": Param("mm", 0.0, 100.0, plausible=(1.0, 20.0), open_lo=True),
    "skin_edge": Param("mm", 0.0, 100.0, plausible=(1.0, 30.0), open_lo=True),
    "max_size": Param("mm", 0.0, 100.0, plausible=(1.0, 30.0), open_lo=True),
    "min_dihedral_deg": Param("deg", 0.0, 60.0, open_hi=True),
    "min_scaled_jacobian": Param("", -1.0, 1.0, open_hi=True),
}
OTHER = ("preset", "support")
#: The options that override the preset's sizes (fields of :class:`~biofoot.model.mesh.SizePreset`).
SIZES = ("bone_edge", "skin_edge", "max_size")


def _check_support(opt: Table, default: str) -> None:
    if opt.has("contact_depth") and opt.raw("support", default) != "bonded":
        from biofoot.errors import ConfigError

        raise ConfigError(
            f'{opt.where}: contact_depth applies to support = "bonded" only (the contact '
            'models find their own footprint); remove it or set support = "bonded"'
        )


def precheck(opt: Table) -> None:
    """Options that exclude each other, before the first stage runs."""
    from biofoot.model.build import MeshOptions

    _check_support(opt, MeshOptions().support)


def mesh_stage(ctx: StageContext, opt: Table) -> dict[str, Any]:
    from biofoot.model.build import SUPPORTS, MeshOptions, build_foot_model, write_model
    from biofoot.model.mesh import PRESETS, SizePreset
    from biofoot.model.quality import QualityThresholds
    from biofoot.model.surfaces import read_surfaces

    d = MeshOptions()
    th = QualityThresholds(
        opt.param("min_dihedral_deg", PARAMS["min_dihedral_deg"], d.thresholds.min_dihedral_deg),
        opt.param(
            "min_scaled_jacobian", PARAMS["min_scaled_jacobian"], d.thresholds.min_scaled_jacobian
        ),
    )
    _check_support(opt, d.support)
    preset = opt.string("preset", d.preset, choices=tuple(PRESETS))
    size = None
    if any(opt.has(k) for k in SIZES):
        p = PRESETS[preset]
        size = SizePreset(**{k: opt.param(k, PARAMS[k], getattr(p, k)) for k in SIZES})
    opts = MeshOptions(
        preset=preset,
        size=size,
        insole_thickness=opt.param(
            "insole_thickness", PARAMS["insole_thickness"], d.insole_thickness
        ),
        support=opt.string("support", d.support, choices=SUPPORTS),
        contact_depth=opt.param("contact_depth", PARAMS["contact_depth"], d.contact_depth),
        min_gap=opt.param("min_gap", PARAMS["min_gap"], d.min_gap),
        cartilage_gap=opt.param("cartilage_gap", PARAMS["cartilage_gap"], d.cartilage_gap),
        tilt_deg=opt.param("tilt_deg", PARAMS["tilt_deg"], d.tilt_deg),
        thresholds=th,
    )
    src = ctx.upstream.get("rebuild", ctx.upstream.get("segment"))
    if src is None:
        raise InputError(f"{opt.where}: stage 'mesh' needs stage 'segment' (or 'rebuild') first")
    bones, skin = read_surfaces(src)
    model = build_foot_model(bones, skin, opts)
    summary = write_model(model, ctx.work)
    summary["preset"] = opts.preset
    if size is not None:
        summary["size_mm"] = dict(size.__dict__)
    summary["source"] = src.name  # the stage whose surfaces were meshed
    return summary
