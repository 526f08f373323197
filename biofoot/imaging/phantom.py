"""A synthetic foot CT with exactly known truth — biofoot's embedded default input.

The foot is built in a *foot frame* (mm): axis 0 forward from behind the heel, axis 1 medial,
axis 2 up from the flat sole. Bones are analytic solids (ellipsoids, capsules) with exact
volumes, placed so that each joint has a gap of :data:`JOINT_GAP_MM`. Each bone has a cortical
shell over cancellous bone; soft tissue, a subcutaneous fat layer and a heel fat pad fill a
smooth skin envelope; partial-volume averaging, a Gaussian point-spread and Gaussian noise are
applied. The CT is written in DICOM LPS for a right foot (+x medial, -y forward, +z up) or
mirrored for a left foot.

HU values (typical CT numbers): air -1000, fat -100, soft tissue 40, cancellous bone 300,
cortical bone 1350.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy import ndimage

from biofoot import anatomy
from biofoot.errors import InputError
from biofoot.imaging.shapes import Capsule, Ellipsoid, Solid, place_at_gap, rotation
from biofoot.imaging.volume import Volume

log = logging.getLogger(__name__)

HU_AIR = -1000.0
HU_FAT = -100.0
HU_SOFT = 40.0
HU_CANCELLOUS = 300.0
HU_CORTICAL = 1500.0
#: Cortical shell thickness (mm).
CORTEX_MM = 1.5
#: Surface-to-surface gap at each modelled joint (mm).
JOINT_GAP_MM = 1.5
#: Subcutaneous fat layer thickness under the skin (mm).
FAT_LAYER_MM = 3.0
#: Standard deviation of the scanner point-spread function (mm).
PSF_SIGMA_MM = 0.5
#: Standard deviation of the image noise (HU).
NOISE_HU = 12.0
#: Grid of the phantom in the foot frame (mm): lower and upper corners.
GRID_LO = (-12.0, -58.0, -6.0)
GRID_HI = (248.0, 52.0, 166.0)

#: Bone names in label order (label = index + 1), see :mod:`biofoot.anatomy`.
BONE_NAMES = anatomy.BONE_NAMES


@dataclass(frozen=True)
class Phantom:
    """A phantom CT and its truth.

    Attributes
    ----------
    volume : Volume
        The CT (int16 HU) in patient LPS mm.
    labels : (planes, rows, cols) uint8
        True label map on the CT grid: 0 background, ``i + 1`` for ``BONE_NAMES[i]``
        (a voxel is labelled when its centre lies inside the solid).
    skin : (planes, rows, cols) bool
        True skin envelope (voxel centre inside the skin surface).
    names : dict
        label -> bone name.
    volumes_mm3 : dict
        bone name -> exact analytic volume (mm^3).
    solids : dict
        bone name -> the analytic solid, in the foot frame (mm).
    side : str
        ``"right"`` or ``"left"``.
    foot_to_patient : (4, 4) float
        Maps foot-frame mm to patient LPS mm.
    """

    volume: Volume
    labels: np.ndarray
    skin: np.ndarray
    names: dict
    volumes_mm3: dict
    solids: dict
    side: str
    foot_to_patient: np.ndarray


def _e(c, r, pitch=0.0, yaw=0.0) -> Ellipsoid:
    return Ellipsoid(tuple(map(float, c)), tuple(map(float, r)), rotation(pitch, yaw))


def _c(p0, p1, r) -> Capsule:
    return Capsule(tuple(map(float, p0)), tuple(map(float, p1)), float(r))


@cache
def foot_bones() -> dict[str, Solid]:
    """The bone solids in the foot frame (mm), each joint gap set to :data:`JOINT_GAP_MM`.

    Each bone is first laid out by hand (anatomical proportions of an adult foot, ~235 mm
    long) and then slid along one direction until its gap to its proximal neighbour is
    exactly the joint gap.
    """
    g = JOINT_GAP_MM
    up, fwd, lat = (0, 0, 1), (1, 0, 0), (0, -1, 0)
    b: dict[str, Solid] = {}
    b["calcaneus"] = _e((42, -6, 30), (42, 17, 18), pitch=15)
    b["talus"] = place_at_gap(_e((68, 0, 62), (25, 16, 12.5), pitch=-5), b["calcaneus"], up, g)
    b["tibia"] = place_at_gap(_c((66, 1, 92), (64, 1, 140), 13), b["talus"], up, g)
    b["fibula"] = place_at_gap(_c((60, -24, 62), (57, -24, 135), 5.5), b["talus"], lat, g)
    b["navicular"] = place_at_gap(_e((100, 9, 56), (8, 15, 11.5)), b["talus"], fwd, g)
    b["cuboid"] = place_at_gap(_e((100, -20, 36), (12, 11, 10), pitch=10), b["calcaneus"], fwd, g)
    nav = b["navicular"]
    b["medial_cuneiform"] = place_at_gap(_e((120, 19, 46), (10, 6.5, 13)), nav, fwd, g)
    b["intermediate_cuneiform"] = place_at_gap(_e((118, 5, 52), (8, 5, 10)), nav, fwd, g)
    b["lateral_cuneiform"] = place_at_gap(_e((118, -8, 47), (9, 5, 10)), nav, fwd, g)
    mts = {
        "metatarsal_1": ((138, 22, 42), (192, 24, 18), 8.0, "medial_cuneiform"),
        "metatarsal_2": ((134, 5, 48), (201, 8, 18), 5.2, "intermediate_cuneiform"),
        "metatarsal_3": ((133, -9, 44), (196, -10, 16), 5.0, "lateral_cuneiform"),
        "metatarsal_4": ((124, -22, 33), (186, -24, 15), 4.8, "cuboid"),
        "metatarsal_5": ((118, -33, 27), (174, -39, 13), 5.2, "cuboid"),
    }
    for name, (p0, p1, r, parent) in mts.items():
        cap = _c(p0, p1, r)
        b[name] = place_at_gap(cap, b[parent], cap.axis, g)
    return {name: b[name] for name in BONE_NAMES}


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields (blend radius k mm)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1 - h) + a * h - k * h * (1 - h)


def skin_sdf(p: np.ndarray) -> np.ndarray:
    """Approximate signed distance (n,) mm to the skin envelope, in the foot frame.

    A smooth union of heel, midfoot, forefoot, toe and leg solids, cut by the flat sole
    plane (axis 2 = 0).
    """
    parts = [
        _e((42, -4, 30), (48, 31, 34)),
        _e((106, -2, 39), (56, 48, 38)),
        _e((168, -3, 24), (48, 50, 25)),
        _e((212, -2, 14), (28, 40, 13)),
        _c((64, -4, 72), (64, -4, 128), 32),
    ]
    d = parts[0].sdf(p)
    for s in parts[1:]:
        d = _smin(d, s.sdf(p), 12.0)
    return np.maximum(d, -p[:, 2])


def _box_profile(d: np.ndarray, h: float, inner: float, shell: float, t: float, outer: float):
    """HU of a step profile (inner | shell of thickness t | outer across d = 0) box-averaged
    over a voxel of size h along the normal — the partial-volume effect."""

    def prim(x):
        return np.where(
            x < -t,
            0.0,
            np.where(x < 0, (shell - inner) * (x + t), (shell - inner) * t + (outer - inner) * x),
        )

    return inner + (prim(d + h / 2) - prim(d - h / 2)) / h


def _grid(spacing: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    lo, hi = np.array(GRID_LO), np.array(GRID_HI)
    n = np.floor((hi - lo) / spacing).astype(int) + 1
    return lo, tuple(int(v) for v in n)


def make_phantom(seed: int = 0, spacing: float = 1.0, side: str = "right") -> Phantom:
    """Build the synthetic foot CT and its truth.

    Parameters
    ----------
    seed : int
        Seed of the image noise; the result is deterministic for a given seed.
    spacing : float
        Isotropic voxel size (mm), e.g. 1.0 or 0.5.
    side : {"right", "left"}
        Which foot; the left one is the mirror image across the sagittal plane.

    Returns
    -------
    Phantom
    """
    if side not in ("right", "left"):
        raise InputError(f"side must be 'right' or 'left', got {side!r}")
    if not 0.2 <= spacing <= 3.0:
        raise InputError(f"spacing must be within 0.2..3 mm, got {spacing}")
    bones = foot_bones()
    lo, (nu, nv, nw) = _grid(spacing)
    # foot frame -> patient LPS: x = +-v, y = -u, z = w; array axes (z, y, x)
    sx = 1.0 if side == "right" else -1.0
    f2p = np.array([[0, sx, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    # patient grid: z from w_lo, y from -u_hi, x covers +-v range
    u_hi = lo[0] + (nu - 1) * spacing
    v_lo, v_hi = lo[1], lo[1] + (nv - 1) * spacing
    x0 = v_lo if side == "right" else -v_hi
    origin = np.array([x0, -u_hi, lo[2]])
    shape = (nw, nu, nv)  # planes (z), rows (y), cols (x)
    affine = np.eye(4)
    affine[:3, :3] = np.diag([1.0, 1.0, 1.0])[:, ::-1] * spacing  # (k,r,c) -> (x,y,z) = (c,r,k)
    affine[:3, 3] = origin

    z = origin[2] + spacing * np.arange(shape[0])
    y = origin[1] + spacing * np.arange(shape[1])
    x = origin[0] + spacing * np.arange(shape[2])
    # foot coordinates of every voxel, as 1-D axes (the mapping is axis-aligned)
    w_ax, u_ax, v_ax = z, -y, sx * x

    def points(ks: slice, rs: slice, cs: slice) -> np.ndarray:
        W, U, V = np.meshgrid(w_ax[ks], u_ax[rs], v_ax[cs], indexing="ij")
        return np.stack([U.ravel(), V.ravel(), W.ravel()], axis=1)

    full = (slice(None), slice(None), slice(None))
    d_skin = skin_sdf(points(*full)).reshape(shape)
    skin = d_skin <= 0
    # fat: a subcutaneous layer and a heel pad under the calcaneus
    heel_pad = _e((40, -6, 8), (30, 18, 8))
    fat = (d_skin > -FAT_LAYER_MM) | heel_pad.inside(points(*full)).reshape(shape)
    tissue = np.where(fat, HU_FAT, HU_SOFT)
    hu = _box_profile(d_skin, spacing, 0.0, 0.0, 0.0, 1.0)  # fraction of air
    hu = np.clip(hu, 0, 1) * HU_AIR + (1 - np.clip(hu, 0, 1)) * tissue

    labels = np.zeros(shape, np.uint8)
    for lab, solid in enumerate(bones.values(), start=1):
        blo, bhi = solid.bounds()
        ks = _window_on(w_ax, blo[2] - 3.0, bhi[2] + 3.0)
        rs = _window_on(u_ax, blo[0] - 3.0, bhi[0] + 3.0)
        cs = _window_on(v_ax, blo[1] - 3.0, bhi[1] + 3.0)
        p = points(ks, rs, cs)
        sub = (ks, rs, cs)
        sshape = hu[sub].shape
        d = solid.sdf(p).reshape(sshape)
        prof = _box_profile(d, spacing, HU_CANCELLOUS, HU_CORTICAL, CORTEX_MM, HU_SOFT)
        hu[sub] += np.where(d < spacing, prof - HU_SOFT, 0.0)
        lab_sub = labels[sub]
        lab_sub[solid.inside(p).reshape(sshape)] = lab
        labels[sub] = lab_sub
    hu = ndimage.gaussian_filter(hu, PSF_SIGMA_MM / spacing, mode="nearest")
    rng = np.random.default_rng(seed)
    hu += rng.normal(0.0, NOISE_HU, size=shape)
    hu = np.clip(np.rint(hu), -1024, 3071).astype(np.int16)
    vol = Volume(
        hu=hu,
        spacing=(spacing, spacing, spacing),
        affine=affine,
        meta={"source": "biofoot phantom", "seed": seed, "side": side, "modality": "CT"},
    )
    names = {i: n for i, n in enumerate(bones, start=1)}
    log.info("phantom: %s foot, shape %s at %.2f mm, %d bones", side, shape, spacing, len(names))
    return Phantom(
        volume=vol,
        labels=labels,
        skin=skin,
        names=names,
        volumes_mm3={n: float(s.volume) for n, s in bones.items()},
        solids=dict(bones),
        side=side,
        foot_to_patient=f2p,
    )


def _window_on(ax: np.ndarray, a: float, b: float) -> slice:
    """Index slice of the (monotonic) 1-D axis ``ax`` whose values lie in [a, b]."""
    idx = np.flatnonzero((ax >= a) & (ax <= b))
    if idx.size == 0:
        return slice(0, 0)
    return slice(int(idx[0]), int(idx[-1]) + 1)
