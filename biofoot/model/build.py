"""From bone and skin surfaces to a meshed foot: the steps of the ``mesh`` stage in one call.

resample surfaces -> keep bones apart -> foot frame (support plane, leg axis) -> optional tilt
-> cut the sole and build the insole -> Gmsh multi-region mesh (+ joint cartilage) -> quality
check -> springs and load landmarks. Writing is done by :func:`write_model`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biofoot.anatomy import METATARSALS
from biofoot.model.frame import FootFrame, foot_frame, frame_to_dict, require_bones, tilted
from biofoot.model.insole import SoleCut, cut_sole
from biofoot.model.mesh import PRESETS, FootMesh, SizePreset, tet_mesh
from biofoot.model.quality import QualityThresholds, check_quality, quality_report
from biofoot.model.springs import SpringSpec, foot_springs

log = logging.getLogger(__name__)

#: Bones every foot model needs (frame, loads, springs, measures).
REQUIRED_BONES = ("calcaneus", "talus", "tibia", "navicular", "cuboid", *METATARSALS)


#: how the foot stands: "bonded" (the sole cut ``contact_depth`` above the plane and glued to
#: the insole: the seed's model, still the default: the contact loop's convergence on the
#: phantom is too slow for ``make demo``, see docs/foot_model.md), "contact" (unilateral
#: contact with a separate insole slab under the uncut sole) or "ground" (contact with a
#: rigid ground plane, no insole)
SUPPORTS = ("contact", "ground", "bonded")
#: the contact insole extends this far (mm) beyond the foot's outline on the support plane
INSOLE_MARGIN_MM = 10.0


@dataclass(frozen=True)
class MeshOptions:
    """Options of the mesh stage (mm, degrees); ``contact_depth`` is used by
    ``support = "bonded"`` only."""

    preset: str = "coarse"
    insole_thickness: float = 8.0
    support: str = "bonded"
    contact_depth: float = 1.5
    min_gap: float = 1.0
    cartilage_gap: float = 2.5
    tilt_deg: float = 0.0
    thresholds: QualityThresholds = field(default_factory=QualityThresholds)
    size: SizePreset | None = None

    def __post_init__(self) -> None:
        if self.support not in SUPPORTS:
            from biofoot.errors import ConfigError

            raise ConfigError(f"support must be one of {SUPPORTS}, got {self.support!r}")

    @property
    def size_preset(self) -> SizePreset:
        return self.size if self.size is not None else PRESETS[self.preset]


@dataclass(frozen=True)
class FootModel:
    """A meshed foot and what the load cases need.

    Attributes
    ----------
    mesh : FootMesh
    frame : FootFrame
        Support plane (tilted if asked) and directions.
    springs : list of SpringSpec
    bones : dict
        name -> the resampled, separated bone surfaces the mesh was made from.
    sole : SoleCut
    quality : dict
    timings : dict
        seconds per step.
    """

    mesh: FootMesh
    frame: FootFrame
    springs: list[SpringSpec]
    bones: dict
    sole: SoleCut
    quality: dict
    timings: dict


def build_foot_model(bones: dict, skin, opts: MeshOptions | None = None) -> FootModel:
    """Mesh a foot from its bone surfaces and skin.

    Parameters
    ----------
    bones : dict
        name -> closed ``trimesh.Trimesh`` in patient mm (at least :data:`REQUIRED_BONES`).
    skin : trimesh.Trimesh
    opts : MeshOptions

    Raises
    ------
    InputError
        Missing bones (named), an insole plane not touching the foot, a mesh failing the
        quality thresholds.
    """
    from biofoot.model.surfaces import resample, separate

    opts = opts or MeshOptions()
    require_bones(bones, REQUIRED_BONES, "the foot model")
    size = opts.size_preset
    times = {}
    t = time.perf_counter()
    b = {n: resample(m, size.bone_edge, n) for n, m in trim_top(bones, skin).items()}
    s = resample(skin, size.skin_edge, "skin")
    log.info(
        "surfaces resampled (%.1f s): %d bone + %d skin faces",
        time.perf_counter() - t,
        sum(len(m.faces) for m in b.values()),
        len(s.faces),
    )
    b = separate(b, s, opts.min_gap)
    times["surfaces"] = time.perf_counter() - t
    log.info("bones kept %.1f mm apart (%.1f s total)", opts.min_gap, times["surfaces"])
    # the frame comes from the full-resolution surfaces (decimation moves the sole)
    frame = tilted(foot_frame(bones, skin), s, opts.tilt_deg)
    if opts.support == "bonded":
        sole = cut_sole(
            s,
            frame.origin,
            frame.up,
            contact_depth=opts.contact_depth,
            thickness=opts.insole_thickness,
            edge=size.skin_edge / 2.0,  # a finer footprint: the pressure map's resolution
        )
        _check_bones_above(b, frame, opts.contact_depth)
    else:
        sole = uncut_sole(s, frame, opts.insole_thickness)
    t = time.perf_counter()
    mesh = tet_mesh(b, sole, preset=size, cartilage_gap_mm=opts.cartilage_gap)
    if opts.support == "contact":
        mesh = with_insole(mesh, frame, sole, opts.insole_thickness, size.skin_edge)
    elif opts.support == "ground":
        from dataclasses import replace

        used = set(np.unique(mesh.region).tolist())
        mesh = replace(mesh, region_names={k: v for k, v in mesh.region_names.items() if k in used})
    times["tet_mesh"] = time.perf_counter() - t
    quality = quality_report(mesh, opts.thresholds)
    quality["repair"] = mesh.meta.get("repair", {})
    check_quality(quality)
    springs = foot_springs(b, frame)
    log.info(
        "foot model: %d tets, %d nodes, %d springs",
        len(mesh.elements),
        len(mesh.nodes),
        len(springs),
    )
    return FootModel(mesh, frame, springs, b, sole, quality, times)


def uncut_sole(skin, frame: FootFrame, thickness: float) -> SoleCut:
    """The whole skin and no bonded insole (contact models): a :class:`SoleCut` whose insole
    arrays are empty; ``plane_point`` is the lowest skin point on the support normal."""
    v = np.asarray(skin.vertices, float)
    h = frame.height(v)
    low = frame.origin + float(h.min()) * frame.up
    return SoleCut(
        v,
        np.asarray(skin.faces, np.int64),
        np.zeros((0, 3)),
        np.zeros((0, 3), np.int64),
        0.0,
        low,
        frame.up,
        float(thickness),
    )


def with_insole(mesh, frame: FootFrame, sole: SoleCut, thickness: float, edge: float):
    """``mesh`` plus a separate insole slab (region ``insole``, no shared nodes) whose top face
    lies in the support plane through the lowest skin point and reaches
    :data:`INSOLE_MARGIN_MM` beyond the foot's outline; structured tets of about ``edge`` mm."""
    from dataclasses import replace

    from biofoot.fem.mesh import box_mesh
    from biofoot.model.mesh import INSOLE

    loc = frame.to_local(sole.skin_vertices)  # (forward, medial, up) about the frame origin
    lo = loc[:, :2].min(axis=0) - INSOLE_MARGIN_MM
    hi = loc[:, :2].max(axis=0) + INSOLE_MARGIN_MM
    top = float(loc[:, 2].min())
    div = np.maximum(np.ceil((hi - lo) / edge).astype(int), 1)
    nz = max(int(np.ceil(thickness / edge)), 2)
    p, t = box_mesh(
        (float(hi[0] - lo[0]), float(hi[1] - lo[1]), float(thickness)),
        (int(div[0]), int(div[1]), nz),
        (float(lo[0]), float(lo[1]), top - thickness),
    )
    basis = np.stack([frame.forward, frame.medial, frame.up])  # rows
    world = frame.origin + p @ basis
    if np.linalg.det(basis) < 0:  # a left-handed frame mirrors the tets: re-orient
        t = t[:, [0, 2, 1, 3]]
    used = set(np.unique(mesh.region).tolist())
    names = {k: v for k, v in mesh.region_names.items() if k in used}
    rid = max(names) + 1
    names[rid] = INSOLE
    return replace(
        mesh,
        nodes=np.vstack([mesh.nodes, world]),
        elements=np.vstack([mesh.elements, t + len(mesh.nodes)]),
        region=np.concatenate([mesh.region, np.full(len(t), rid)]),
        region_names=names,
    )


#: Bones cut by the top of the CT are trimmed this far (mm) below the skin's top cut.
TOP_MARGIN_MM = 4.0


#: Vertices this close (mm) to a bone's trim plane are moved onto it before the cut.
TRIM_SNAP_MM = 0.2


def trim_top(bones: dict, skin, margin: float = TOP_MARGIN_MM) -> dict:
    """Trim bones (tibia, fibula) that reach the top of the scan below the skin's top cut.

    A CT truncates the leg: the skin and the tibia then end in the same axial plane, and a
    mesher cannot take two coincident surfaces. Bones reaching above ``z_top - margin``
    (patient z of the skin's highest point) are cut there (manifold3d, closed result).
    """
    import manifold3d as mf
    import trimesh

    z_cut = float(skin.bounds[1][2]) - margin
    out = {}
    for n, m in bones.items():
        if m.bounds[1][2] <= z_cut:
            out[n] = m
            continue
        # a plane grazing a row of vertices (marching-cubes rows are often level) leaves
        # near-zero edges on the cap: vertices within TRIM_SNAP_MM of it are moved onto it
        v = np.array(m.vertices, float)
        v[np.abs(v[:, 2] - z_cut) < TRIM_SNAP_MM, 2] = z_cut
        man = mf.Manifold(mf.Mesh64(v, np.asarray(m.faces, np.uint64)))
        cut = man.trim_by_plane((0.0, 0.0, -1.0), -z_cut).to_mesh64()
        out[n] = trimesh.Trimesh(np.asarray(cut.vert_properties)[:, :3], np.asarray(cut.tri_verts))
        log.info("bone %s trimmed at z = %.1f mm (top of the scan)", n, z_cut)
    return out


def _check_bones_above(bones: dict, frame: FootFrame, depth: float) -> None:
    from biofoot.errors import InputError

    for n, m in bones.items():
        h = float(frame.height(np.asarray(m.vertices)).min())
        if h <= depth:
            raise InputError(
                f"bone {n!r} reaches {h:.1f} mm above the insole plane, below the sole cut at "
                f"{depth} mm: the insole plane cuts the bone"
            )


def write_model(model: FootModel, out: Path) -> dict:
    """Write ``mesh.vtu``, ``mesh.msh`` (+ ``mesh.regions.json``), ``model.json``,
    ``quality.json``, ``quality.png``; returns a JSON-ready summary."""
    from biofoot.io.atomic import write_json
    from biofoot.model.case import achilles_insertion, talar_dome
    from biofoot.model.mesh import write_mesh
    from biofoot.model.quality import quality_png

    write_mesh(out / "mesh.vtu", model.mesh)
    write_mesh(out / "mesh.msh", model.mesh)
    write_json(out / "quality.json", model.quality)
    quality_png(out / "quality.png", model.mesh)
    info = {
        "frame": frame_to_dict(model.frame),
        "landmarks": {
            "talar_dome": talar_dome(model.bones["talus"], model.frame).tolist(),
            "achilles_insertion": achilles_insertion(
                model.bones["calcaneus"], model.frame
            ).tolist(),
        },
        "springs": [
            {
                "name": s.name,
                "bone_a": s.bone_a,
                "bone_b": s.bone_b,
                "a": s.a.tolist(),
                "b": s.b.tolist(),
                "stiffness_N_per_mm": s.stiffness,
                "length_mm": s.length,
                "tension_only": s.tension_only,
                "group": s.group,
                "source": s.source,
            }
            for s in model.springs
        ],
        "insole_thickness_mm": model.sole.thickness,
        "support": "bonded" if model.sole.footprint_area > 0 else _support_kind(model.mesh),
        "support_point": model.sole.plane_point.tolist(),
        "footprint_area_mm2": model.sole.footprint_area,
        "regions": {str(k): v for k, v in model.mesh.region_names.items()},
    }
    write_json(out / "model.json", info)
    return {
        "elements": len(model.mesh.elements),
        "nodes": len(model.mesh.nodes),
        "per_region": model.mesh.counts(),
        "min_dihedral_deg": model.quality["min_dihedral_deg"],
        "scaled_jacobian_min": model.quality["scaled_jacobian"]["min"],
        "footprint_area_mm2": round(model.sole.footprint_area, 1),
        "timings_s": {k: round(v, 2) for k, v in model.timings.items()},
    }


def _support_kind(mesh) -> str:
    from biofoot.model.mesh import INSOLE

    return "contact" if INSOLE in mesh.region_names.values() else "ground"


def springs_from_json(items: list[dict]) -> list[SpringSpec]:
    """Springs back from ``model.json``."""
    return [
        SpringSpec(
            d["name"],
            d["bone_a"],
            d["bone_b"],
            np.asarray(d["a"]),
            np.asarray(d["b"]),
            d["stiffness_N_per_mm"],
            d["tension_only"],
            d["group"],
            d["source"],
        )
        for d in items
    ]
