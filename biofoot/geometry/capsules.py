"""Joint capsules: soft solids filling the joint space between facing articular surfaces.

For two bones A and B whose surfaces come closer than ``max_gap``, the capsule is the region
outside both bones where ``d_A + d_B <= max_gap`` (``d`` the distance to each surface): between
facing surfaces ``d_A + d_B`` is the local joint-space width, so the region is the joint space
wherever it is narrower than ``max_gap``, with a rim bulging a little beyond the facing areas,
much like a capsule. It is found on a local grid (``pitch`` mm) around the close surfaces as the
level set of ``max(d_A, 0) + max(d_B, 0) - max_gap`` (voxelised bones, distance transforms,
marching cubes), and the two bones are then
subtracted exactly (manifold3d booleans), so the capsule shares the bones' surfaces and does not
overlap them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError
from biofoot.geometry.deviation import signed_distance
from biofoot.geometry.sections import even_odd_fill, slice_loops

log = logging.getLogger(__name__)

#: Largest joint-space width (mm) filled by a capsule ("closer than a few mm").
DEFAULT_MAX_GAP_MM = 3.0
#: Grid pitch (mm) of the capsule level set.
DEFAULT_PITCH_MM = 0.3
#: A main joint whose bones come no closer than this (mm) gets no capsule; between
#: ``max_gap`` and this, its capsule is filled to ``max_gap`` beyond their closest approach.
WIDE_GAP_MM = 8.0
#: Half-width (voxels) of the band around the level set where distances are made exact.
BAND_VOXELS = 1.5
#: Pieces of a capsule smaller than this fraction of its volume are dropped (grid debris).
MIN_PIECE_FRACTION = 0.02
#: A capsule vertex within this distance (mm) of a bone lies on that bone's surface.
ON_SURFACE_MM = 1e-3

#: The main joints of the foot and ankle: (bone, bone) -> joint name.
MAIN_JOINTS = {
    ("tibia", "talus"): "talocrural",
    ("fibula", "talus"): "talocrural_fibular",
    ("talus", "calcaneus"): "subtalar",
    ("talus", "navicular"): "talonavicular",
    ("calcaneus", "cuboid"): "calcaneocuboid",
    ("medial_cuneiform", "metatarsal_1"): "tarsometatarsal_1",
    ("intermediate_cuneiform", "metatarsal_2"): "tarsometatarsal_2",
    ("lateral_cuneiform", "metatarsal_3"): "tarsometatarsal_3",
    ("cuboid", "metatarsal_4"): "tarsometatarsal_4",
    ("cuboid", "metatarsal_5"): "tarsometatarsal_5",
}


@dataclass(frozen=True)
class Capsule:
    """One joint capsule.

    Attributes
    ----------
    name : str
        Joint name (e.g. ``"subtalar"``).
    bones : tuple of str
        The two bones.
    mesh : trimesh.Trimesh
        Watertight capsule surface (mm), outward.
    volume_mm3 : float
        Capsule volume.
    thickness_mm : dict
        ``min``, ``median``, ``max`` joint-space width over the capsule's faces on the bones.
    contact_area_mm2 : dict
        Capsule area lying on each bone.
    overlap_mm3 : float
        Volume of capsule ∩ (A ∪ B), a check (~0).
    max_gap_mm : float
        Joint-space width it was filled to (wider than asked for a main joint whose bones stay
        farther apart, see :func:`make_capsules`).
    """

    name: str
    bones: tuple
    mesh: object
    volume_mm3: float
    thickness_mm: dict
    contact_area_mm2: dict
    overlap_mm3: float
    max_gap_mm: float = DEFAULT_MAX_GAP_MM

    def summary(self) -> dict:
        """JSON-ready figures."""
        return {
            "bones": list(self.bones),
            "max_gap_mm": self.max_gap_mm,
            "volume_mm3": self.volume_mm3,
            "thickness_mm": self.thickness_mm,
            "contact_area_mm2": self.contact_area_mm2,
            "overlap_mm3": self.overlap_mm3,
            "triangles": len(self.mesh.faces),
        }


def joint_name(a: str, b: str) -> str:
    """Anatomical name of the joint between bones ``a`` and ``b`` (or ``"a__b"``)."""
    return MAIN_JOINTS.get((a, b)) or MAIN_JOINTS.get((b, a)) or f"{a}__{b}"


def _manifold(mesh):
    import manifold3d

    m = manifold3d.Manifold(
        manifold3d.Mesh(
            np.ascontiguousarray(mesh.vertices, np.float32),
            np.ascontiguousarray(mesh.faces, np.uint32),
        )
    )
    if m.status() != manifold3d.Error.NoError:
        raise InputError(f"{mesh.metadata.get('name', 'surface')}: not a closed manifold surface")
    return m


def _trimesh(m):
    import trimesh

    out = m.to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))


def inside_grid(mesh, axes: list[np.ndarray]) -> np.ndarray:
    """Which points of the grid ``axes[0] x axes[1] x axes[2]`` lie inside a closed mesh.

    Exact point-in-polygon on each grid plane ``z = axes[2][k]`` (the mesh's section loops,
    filled with even-odd parity).

    Returns
    -------
    (nx, ny, nz) bool
    """
    x0, y0 = axes[0][0], axes[1][0]
    pitch = axes[0][1] - axes[0][0]
    raw = slice_loops(mesh.vertices, mesh.faces, np.zeros(3), np.array([0.0, 0, 1]), axes[2])
    # polygons as (column = y, row = x) in voxel units: planes (z, x, y)
    planes = [[(loop[:, [1, 0]] - (y0, x0)) / pitch for loop in loops] for loops in raw]
    filled = even_odd_fill(planes, (len(axes[2]), len(axes[0]), len(axes[1])))
    return np.moveaxis(filled, 0, -1)


def _near(a, b, gap: float) -> np.ndarray:
    """Vertices (n, 3) of ``a`` closer than ``gap`` to the surface of ``b``."""
    v = np.asarray(a.vertices, float)
    lo, hi = np.asarray(b.bounds[0]) - gap, np.asarray(b.bounds[1]) + gap
    v = v[np.all((v >= lo) & (v <= hi), axis=1)]
    if not len(v):
        return v
    return v[signed_distance(b.vertices, b.faces, v) < gap]


def _gap_field(a, b, lo, hi, max_gap: float, pitch: float):
    """``max(d_A, 0) + max(d_B, 0) - max_gap`` on a grid of ``pitch`` mm from ``lo`` to ``hi``.

    ``d`` outside a bone is the Euclidean distance transform of its voxelised inside, less half
    a voxel (accurate to about ``pitch / 2``); within :data:`BAND_VOXELS` voxels of the level
    set it is replaced by the exact point-to-surface distance. (The capsule's faces on the bones
    are exact anyway: they come from the boolean subtraction.)

    Returns
    -------
    field : (nx, ny, nz) float
    """
    from scipy import ndimage

    n = np.ceil((hi - lo) / pitch).astype(int) + 1
    axes = [lo[i] + pitch * np.arange(n[i]) for i in range(3)]
    field = np.full(tuple(n), -max_gap)
    for bone in (a, b):
        inside = inside_grid(bone, axes)
        d = ndimage.distance_transform_edt(~inside, sampling=pitch) - 0.5 * pitch
        field += np.where(inside, 0.0, np.maximum(d, 0.0))
    # exact distances where the level set is decided
    band = np.abs(field) < BAND_VOXELS * pitch
    if band.any():
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)[band]
        d_a = signed_distance(a.vertices, a.faces, g)
        d_b = signed_distance(b.vertices, b.faces, g)
        field[band] = np.maximum(d_a, 0) + np.maximum(d_b, 0) - max_gap
    return field


def capsule_between(a, b, *, name: str, bones: tuple, max_gap: float, pitch: float):
    """The capsule between two closed bone meshes, or None when they are not that close."""
    from skimage.measure import marching_cubes

    near_a = _near(a, b, max_gap)
    near_b = _near(b, a, max_gap)
    if near_a.size == 0 or near_b.size == 0:
        return None
    pts = np.vstack([near_a, near_b])
    lo = pts.min(axis=0) - max_gap - 2 * pitch
    hi = pts.max(axis=0) + max_gap + 2 * pitch
    field = _gap_field(a, b, lo, hi, max_gap, pitch)
    if field.min() >= 0:
        return None
    field = np.pad(field, 1, constant_values=max_gap)
    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(pitch,) * 3)
    import trimesh

    region = trimesh.Trimesh(verts + lo - pitch, faces[:, ::-1], process=True)
    if region.volume < 0:
        region.invert()
    caps = _manifold(region) - _manifold(a) - _manifold(b)
    pieces = [p for p in caps.decompose() if p.volume() > 0]
    if not pieces:
        return None
    total = sum(p.volume() for p in pieces)
    keep = [p for p in pieces if p.volume() >= MIN_PIECE_FRACTION * total]
    body = keep[0]
    for p in keep[1:]:
        body = body + p
    mesh = _trimesh(body)
    overlap = float(
        (body ^ _manifold(a)).volume() + (body ^ _manifold(b)).volume()
    )  # ^ is the intersection in manifold3d
    return _measure(mesh, a, b, name=name, bones=bones, overlap=overlap, max_gap=max_gap)


def _measure(mesh, a, b, *, name, bones, overlap, max_gap) -> Capsule:
    centres = np.asarray(mesh.triangles_center, float)
    area = np.asarray(mesh.area_faces, float)
    da = np.abs(signed_distance(a.vertices, a.faces, centres))
    db = np.abs(signed_distance(b.vertices, b.faces, centres))
    on_a, on_b = da < ON_SURFACE_MM, db < ON_SURFACE_MM
    width = np.concatenate([db[on_a], da[on_b]])
    thick = (
        {"min": float(width.min()), "median": float(np.median(width)), "max": float(width.max())}
        if width.size
        else {"min": 0.0, "median": 0.0, "max": 0.0}
    )
    mesh.metadata["name"] = name
    return Capsule(
        name=name,
        bones=tuple(bones),
        mesh=mesh,
        volume_mm3=float(mesh.volume),
        thickness_mm=thick,
        contact_area_mm2={bones[0]: float(area[on_a].sum()), bones[1]: float(area[on_b].sum())},
        overlap_mm3=overlap,
        max_gap_mm=float(max_gap),
    )


def make_capsules(
    bones: dict,
    *,
    max_gap: float = DEFAULT_MAX_GAP_MM,
    pitch: float = DEFAULT_PITCH_MM,
    joints: str = "main",
) -> dict[str, Capsule]:
    """Capsules at the joints between neighbouring bones.

    Parameters
    ----------
    bones : dict
        Bone name -> closed outward ``trimesh.Trimesh`` (mm).
    max_gap : float
        Joint-space width (mm) up to which the space between two bones is filled.
    pitch : float
        Grid pitch (mm) of the level set.
    joints : {"main", "all"}
        ``"main"``: the pairs of :data:`MAIN_JOINTS` present in ``bones``; ``"all"``: every pair
        whose surfaces come closer than ``max_gap``.

    Returns
    -------
    dict
        Joint name -> :class:`Capsule` (pairs that are not close are left out, with a log line).
        A main joint whose bones come no closer than ``max_gap`` but within
        :data:`WIDE_GAP_MM` is filled to ``max_gap`` beyond their closest approach (a warning;
        ``Capsule.max_gap_mm`` says so): the FE model needs that joint connected.
    """
    if joints not in ("main", "all"):
        raise InputError(f"joints must be 'main' or 'all', got {joints!r}")
    if not max_gap > 0 or not pitch > 0:
        raise InputError(f"max_gap and pitch must be > 0 mm, got {max_gap}, {pitch}")
    names = sorted(bones)
    if joints == "main":
        pairs = [p for p in MAIN_JOINTS if p[0] in bones and p[1] in bones]
    else:
        pairs = [
            (a, b)
            for i, a in enumerate(names)
            for b in names[i + 1 :]
            if _boxes_close(bones[a], bones[b], max_gap)
        ]
    out: dict[str, Capsule] = {}
    for a, b in pairs:
        name = joint_name(a, b)
        cap = capsule_between(
            bones[a], bones[b], name=name, bones=(a, b), max_gap=max_gap, pitch=pitch
        )
        if cap is None and joints == "main":
            # a main joint whose bones stay farther apart than max_gap (a wide joint space,
            # or a label ending short of it): fill up to max_gap beyond their closest approach
            from scipy.spatial import cKDTree

            closest = float(cKDTree(bones[b].vertices).query(bones[a].vertices)[0].min())
            if closest <= WIDE_GAP_MM:
                wide = closest + max_gap
                cap = capsule_between(
                    bones[a], bones[b], name=name, bones=(a, b), max_gap=wide, pitch=pitch
                )
                if cap is not None:
                    log.warning(
                        "%s (%s-%s): bones %.1f mm apart at their closest; capsule filled to "
                        "%.1f mm",
                        name,
                        a,
                        b,
                        closest,
                        wide,
                    )
        if cap is None:
            log.info(
                "%s (%s-%s): surfaces not closer than %.1f mm, no capsule", name, a, b, max_gap
            )
            continue
        out[name] = cap
        log.info(
            "%s: %.0f mm^3, width %.2f..%.2f mm",
            name,
            cap.volume_mm3,
            cap.thickness_mm["min"],
            cap.thickness_mm["max"],
        )
    return out


def _boxes_close(a, b, gap: float) -> bool:
    lo = np.maximum(a.bounds[0], b.bounds[0])
    hi = np.minimum(a.bounds[1], b.bounds[1])
    return bool(np.all(hi - lo > -gap))
