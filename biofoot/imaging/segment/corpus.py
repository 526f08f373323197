"""A corpus of CTs we did not scan: variants generated from a CT and its reference labels.

Each variant turns a source foot CT (HU) and its reference label map into what another scanner,
another posture or another field of view would give, with the reference labels carried along
by the same transform (nothing is committed; everything is generated):

- ``res0.6``: resampled to 0.6 mm (trilinear; labels by their linear indicator);
- ``grey``: ``grey = a * HU + b`` (:data:`GREY_A`, :data:`GREY_B`);
- ``cupping``: a beam-hardening cup, values lowered by up to :data:`CUP_HU` at the axis of
  the field of view, falling as ``1 - (r / R)^2``;
- ``noise3x``: Gaussian noise added so the noise is 3 times the source's (its soft-tissue sd);
- ``cbct``: a cone-beam-like scan: 0.4 mm, field of view cut distally through the metatarsal
  shafts (toes and heads out) and proximally 40 mm above the talar dome, grey values
  ``a * HU + b``, as a weight-bearing cone-beam CT gives;
- ``rot20``: the foot dorsiflexed by 20 degrees about the medio-lateral axis through the ankle
  (what the rotation brings in from beyond the source's faces is their nearest value, as a
  scan's block face caps a cut shaft: air there opened the tibia's medullary canal; labels
  by their linear indicator);
- ``mirror``: the left/right mirror (a left foot from a right one);
- ``cbct_hollow`` (beyond the issue's list, its cone-beam class): ``cbct`` after the bones'
  interior (every voxel at least :data:`HOLLOW_DEPTH_MM` inside the reference bones) is
  brought toward soft tissue, ``40 + HOLLOW_K (HU - 40)`` — cancellous bone barely above soft
  tissue under a bright cortical shell, as a weight-bearing cone-beam CT shows it.
- ``ankle30`` (beyond the issue's list): the leg (tibia, fibula and the tissue about them)
  turned :data:`ANKLE_DEG` forward over the foot about a medio-lateral axis through the centre
  of the talar dome (:func:`_ankle`): a lying specimen's plantar-flexed ankle (the VHF's: 120
  degrees between the tibia and the heel-to-metatarsals line) brought toward a standing
  foot's 90, while the foot itself stays as it is. ``rot20`` turns the foot and leg together.

``original`` (the source unchanged) is the baseline each variant is compared with.

:func:`other_anatomy` makes the synthetic CTs that are *not* feet (a hand, a knee) for the
"no foot found" refusal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from biofoot.imaging.segment.local import LEG
from biofoot.imaging.segment.resample import labels_to_grid, to_work
from biofoot.imaging.volume import Volume

#: The variants of :func:`make_variant`.
VARIANTS = ("res0.6", "grey", "cupping", "noise3x", "cbct", "rot20", "mirror")
#: Variants beyond the issue's list (:func:`make_variant` makes them too).
EXTRA_VARIANTS = ("cbct_hollow", "ankle30")
#: ``cbct_hollow``: interior depth (mm) and the contrast left to it over soft tissue (40 HU).
HOLLOW_DEPTH_MM = 1.5
HOLLOW_K = 0.3
#: Grey-value maps of the ``grey`` and ``cbct`` variants (``a * HU + b``).
GREY_A, GREY_B = 1.7, -280.0
CBCT_A, CBCT_B = 0.6, 250.0
#: Depth of the cupping artefact at the axis (HU).
CUP_HU = 150.0
#: Noise multiple of the ``noise3x`` variant.
NOISE_FACTOR = 3.0
#: Cone-beam-like field of view: spacing (mm), proximal cut above the talar dome (mm).
CBCT_MM = 0.4
TIBIA_CUT_MM = 40.0
#: Distal cut: this far beyond the mean metatarsal centroid (mm), through the shafts.
MT_CUT_MM = 10.0
#: Dorsiflexion of ``rot20`` (degrees).
ROTATION_DEG = 20.0
#: ``ankle30``: the leg's forward turn over the foot (degrees), and the share of the distance
#: to the leg's bones (``d_foot / (d_foot + d_leg)``) under which tissue stays with the foot
#: and over which it turns with the leg (:func:`_ankle`).
ANKLE_DEG = 30.0
ANKLE_BLEND = (0.2, 0.8)
#: Noise sd of the source (HU) when not measured (the VHF's soft tissue: 21 HU).
SOURCE_NOISE_HU = 21.0


@dataclass(frozen=True)
class Case:
    """One corpus CT: the volume, its reference labels and the bones its view cuts.

    Attributes
    ----------
    name : str
    volume : Volume
    labels : (planes, rows, cols) uint8
        Reference labels on the volume's grid.
    names : dict
        label -> bone name.
    cut : tuple of str
        Bones the field of view cuts (expected ``truncated``).
    """

    name: str
    volume: Volume
    labels: np.ndarray
    names: dict
    cut: tuple = ()


def _resampled(vol: Volume, labels: np.ndarray, mm: float):
    work = (mm, mm, mm)
    grey, aff = to_work(vol.hu, vol.affine, vol.spacing, work)
    # labels: each indicator interpolated onto the new grid (finer or coarser)
    lab = labels_to_grid(labels, grey.shape, work, vol.spacing)
    return Volume(grey, work, aff), lab


def _by_name(labels, names, name):
    k = next(k for k, n in names.items() if n == name)
    return labels == k


def _axis_of(vol: Volume, direction) -> int:
    """The array axis most aligned with a patient direction."""
    cols = vol.affine[:3, :3] / np.linalg.norm(vol.affine[:3, :3], axis=0)
    return int(np.abs(np.asarray(direction, float) @ cols).argmax())


def _patient(vol: Volume, mask: np.ndarray) -> np.ndarray:
    return vol.index_to_patient(np.argwhere(mask))


def _cbct(vol: Volume, labels: np.ndarray, names: dict, seed: int):
    """0.4 mm, cut 40 mm above the talar dome and through the metatarsal shafts."""
    talus = _patient(vol, _by_name(labels, names, "talus"))
    top = talus[:, 2].max() + TIBIA_CUT_MM
    heel = _patient(vol, _by_name(labels, names, "calcaneus")).mean(axis=0)
    mts = [_patient(vol, _by_name(labels, names, f"metatarsal_{i}")).mean(0) for i in range(1, 6)]
    mt = np.mean(mts, axis=0)
    fwd = (mt - heel) * [1, 1, 0]
    fwd /= np.linalg.norm(fwd)
    cut_at = float((mt - heel) @ fwd) + MT_CUT_MM
    idx = np.argwhere(labels > 0)
    margin = np.ceil(10.0 / np.asarray(vol.spacing)).astype(int)  # soft tissue around
    lo = np.maximum(idx.min(axis=0) - margin, 0)
    hi = np.minimum(idx.max(axis=0) + 1 + margin, vol.shape)
    # the two cuts are faces of the field of view, perpendicular to the nearest array axes
    for point, direction in (((*heel[:2], top), (0, 0, 1)), (heel + cut_at * fwd, fwd)):
        ax = _axis_of(vol, direction)
        at = round(float(vol.patient_to_index(point)[0, ax]))
        if float(np.asarray(direction) @ vol.affine[:3, ax]) > 0:  # index grows outward
            hi[ax] = min(hi[ax], at + 1)
        else:
            lo[ax] = max(lo[ax], at)
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
    sub_aff = np.array(vol.affine, float)
    sub_aff[:3, 3] = vol.index_to_patient([[s.start for s in box]])[0]
    sub = Volume(np.asarray(vol.hu[box]), vol.spacing, sub_aff)
    v2, lab2 = _resampled(sub, labels[box], CBCT_MM)
    grey = (CBCT_A * np.asarray(v2.hu, np.float32) + CBCT_B).astype(np.float32)
    cut = ("tibia", "fibula", *(f"metatarsal_{i}" for i in range(1, 6)))
    return Volume(grey, v2.spacing, v2.affine), lab2, cut


def _rotated(vol: Volume, labels: np.ndarray, names: dict):
    """Dorsiflexion by :data:`ROTATION_DEG` about the patient x axis through the talus (values
    beyond the source's faces: the nearest face voxel's)."""
    centre = _patient(vol, _by_name(labels, names, "talus")).mean(axis=0)
    t = np.deg2rad(ROTATION_DEG)
    # patient LPS: +y posterior, +z superior; dorsiflexion lifts the toes (anterior = -y)
    rot = np.array([[1, 0, 0], [0, np.cos(t), np.sin(t)], [0, -np.sin(t), np.cos(t)]])
    a = np.asarray(vol.affine, float)
    inv = np.linalg.inv(a[:3, :3])
    # output voxel o -> patient p = A o + a0 -> source patient q = R^T (p - c) + c -> index
    m = inv @ rot.T @ a[:3, :3]
    off = inv @ (rot.T @ (a[:3, 3] - centre) + centre - a[:3, 3])
    hu = ndimage.affine_transform(
        np.asarray(vol.hu, np.float32), m, offset=off, order=1, mode="nearest"
    )
    return Volume(hu, vol.spacing, vol.affine), _rotated_labels(labels, m, off)


def _rotated_labels(labels: np.ndarray, m: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Labels carried by the affine index map ``source = m @ out + off``, each label's
    indicator interpolated linearly (the largest value above 0.5 wins), as the resampled
    variants carry theirs: a nearest-neighbour rotation puts the 1 mm staircase of the
    source's surfaces into the reference at a slant (the VHF's small bones: Dice 0.98 between
    the two)."""
    shape = np.array(labels.shape)
    out = np.zeros(labels.shape, np.uint8)
    best = np.zeros(labels.shape, np.float32)
    inv = np.linalg.inv(m)
    for k, box in enumerate(ndimage.find_objects(labels.astype(np.int32)), start=1):
        if box is None:
            continue
        s0 = np.array([max(b.start - 1, 0) for b in box])
        s1 = np.array([min(b.stop + 1, n) for b, n in zip(box, shape, strict=True)])
        if np.any(s0 == 0) or np.any(s1 == shape):
            # at a face of the block the rotation brings in the face's (nearest) value
            o0, o1 = np.zeros(3, int), shape
        else:
            corners = np.array([[a, b, c] for a in (s0[0], s1[0]) for b in (s0[1], s1[1])
                                for c in (s0[2], s1[2])], float)  # fmt: skip
            o = (corners - off) @ inv.T
            o0 = np.clip(np.floor(o.min(axis=0)).astype(int) - 1, 0, shape)
            o1 = np.clip(np.ceil(o.max(axis=0)).astype(int) + 2, 0, shape)
        if np.any(o1 <= o0):
            continue
        ind = labels[tuple(slice(a, b) for a, b in zip(s0, s1, strict=True))] == k
        val = ndimage.affine_transform(
            ind.astype(np.float32), m, offset=m @ o0 + off - s0,
            output_shape=tuple(int(v) for v in o1 - o0), order=1, mode="nearest",
        )  # fmt: skip
        sl = tuple(slice(a, b) for a, b in zip(o0, o1, strict=True))
        win = (val > 0.5) & (val > best[sl])
        out[sl][win] = k
        best[sl][win] = val[win]
    return out


#: The hinge of ``ankle30`` is searched this far (mm) about the tibia's joint face, in steps.
HINGE_SEARCH_MM, HINGE_STEP_MM = 40.0, 2.0


def _hinge(vol: Volume, labels: np.ndarray, names: dict, rot: np.ndarray) -> np.ndarray:
    """The point (patient mm) the leg turns about: on the grid of y, z offsets
    (:data:`HINGE_SEARCH_MM`) from the tibia's joint face (its surface voxels within 6 mm of
    the talus), the one whose turn ``rot`` least changes their signed distances to the talus
    (mean absolute change; the VHF: 1.2 mm for 30 degrees, 20 mm below the face)."""
    sp = np.asarray(vol.spacing, float)
    a = np.asarray(vol.affine, float)
    talus = _by_name(labels, names, "talus")
    tibia = _by_name(labels, names, "tibia")
    out = ndimage.distance_transform_edt(~talus, sampling=sp)
    signed = (out - ndimage.distance_transform_edt(talus, sampling=sp)).astype(np.float32)
    face = _patient(vol, tibia & ~ndimage.binary_erosion(tibia) & (out <= 6.0))
    inv = np.linalg.inv(a[:3, :3])

    def at(x):
        return ndimage.map_coordinates(signed, ((x - a[:3, 3]) @ inv.T).T, order=1, cval=50.0)

    d0 = at(face)
    mean = face.mean(axis=0)
    steps = np.arange(-HINGE_SEARCH_MM, HINGE_SEARCH_MM + 1e-9, HINGE_STEP_MM)
    best = (np.inf, mean)
    for dy in steps:
        for dz in steps:
            c = mean + np.array([0.0, dy, dz])
            cost = float(np.mean(np.abs(at((face - c) @ rot.T + c) - d0)))
            if cost < best[0]:
                best = (cost, c)
    return best[1]


def _ankle(vol: Volume, labels: np.ndarray, names: dict):
    """The leg turned :data:`ANKLE_DEG` forward over the foot about the ankle (``ankle30``).

    The hinge axis is the patient x axis through :func:`_hinge`, where the turn keeps the
    tibia's joint face on the talar dome. Each output point ``x`` is sampled at
    ``(1 - w) x + w L(x)``, ``L`` the leg's inverse turn. The weight ``w`` rises from 0 to 1
    as ``d_foot / (d_foot + d_leg)`` (the distances to the foot's reference bones and to the
    leg's turned ones) goes through :data:`ANKLE_BLEND`: every foot bone voxel and the tissue
    near the foot stays where it is (also where a turned leg bone overlaps it), the tibia,
    the fibula and the tissue near them turn rigidly, and the tissue between blends (the
    front and back of the ankle). Values beyond the source's faces: the nearest face voxel's
    (as ``rot20``); labels by their linear indicator.
    """
    sp = np.asarray(vol.spacing, float)
    a = np.asarray(vol.affine, float)
    leg = np.isin(labels, [k for k, n in names.items() if n in LEG])
    foot = (labels > 0) & ~leg
    t = np.deg2rad(ANKLE_DEG)
    # the leg's forward (toward -y, anterior) turn about +x: the inverse of rot20's rotation
    rot = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    centre = _hinge(vol, labels, names, rot)
    inv = np.linalg.inv(a[:3, :3])
    # L in index space: source index = m @ out index + off
    m = inv @ rot.T @ a[:3, :3]
    off = inv @ (rot.T @ (a[:3, 3] - centre) + centre - a[:3, 3])
    # the weight on the output grid: the foot's bones where they are, the leg's turned
    moved = ndimage.affine_transform(leg.astype(np.float32), m, offset=off, order=1) > 0.5
    d_foot = ndimage.distance_transform_edt(~foot, sampling=sp).astype(np.float32)
    d_leg = ndimage.distance_transform_edt(~moved, sampling=sp).astype(np.float32)
    r = d_foot / np.maximum(d_foot + d_leg, 1e-6)
    w = np.clip((r - ANKLE_BLEND[0]) / (ANKLE_BLEND[1] - ANKLE_BLEND[0]), 0.0, 1.0).reshape(-1)
    del d_foot, d_leg, moved
    idx = np.indices(labels.shape, dtype=np.float32).reshape(3, -1)
    lx = m.astype(np.float32) @ idx + off.astype(np.float32)[:, None]
    p = (1.0 - w) * idx + w * lx
    del lx, idx, w
    # beyond the source's faces: the nearest face voxel, for the labels as for the values
    p = np.clip(p, 0.0, (np.array(labels.shape, np.float32) - 1.0)[:, None])
    hu = ndimage.map_coordinates(np.asarray(vol.hu, np.float32), p, order=1, mode="nearest")
    out = np.zeros(labels.size, np.uint8)
    best = np.zeros(labels.size, np.float32)
    for k, box in enumerate(ndimage.find_objects(labels.astype(np.int32)), start=1):
        if box is None:
            continue
        lo = np.array([b.start - 1 for b in box], np.float32)
        hi = np.array([b.stop for b in box], np.float32)
        sel = np.flatnonzero(np.all((p >= lo[:, None]) & (p <= hi[:, None]), axis=0))
        if len(sel) == 0:
            continue
        ind = (labels == k).astype(np.float32)
        val = ndimage.map_coordinates(ind, p[:, sel], order=1, mode="nearest")
        win = (val > 0.5) & (val > best[sel])
        out[sel[win]] = k
        best[sel[win]] = val[win]
    shape = labels.shape
    return Volume(hu.reshape(shape), vol.spacing, vol.affine), out.reshape(shape)


def make_variant(name: str, vol: Volume, labels: np.ndarray, names: dict, *, seed: int = 0) -> Case:
    """One corpus variant of a source foot CT (HU) with its reference labels.

    Parameters
    ----------
    name : str
        One of :data:`VARIANTS`, or ``"original"`` (the source unchanged: the baseline).
    vol : Volume
        The source CT in HU (one foot).
    labels : (planes, rows, cols) int
        Reference labels on the source grid.
    names : dict
        label -> bone name (the 14 bones at least).
    seed : int
        Seed of the noise.

    Returns
    -------
    Case
    """
    hu = np.asarray(vol.hu, np.float32)
    lab = np.asarray(labels, np.uint8)
    rng = np.random.default_rng(seed)
    cut: tuple = ()
    if name == "original":  # the source itself: the baseline the variants are compared to
        v = Volume(hu, vol.spacing, vol.affine)
    elif name == "res0.6":
        v, lab = _resampled(vol, lab, 0.6)
    elif name == "grey":
        v = Volume(GREY_A * hu + GREY_B, vol.spacing, vol.affine)
    elif name == "cupping":
        shape = hu.shape
        rr, cc = np.ogrid[: shape[1], : shape[2]]
        r2 = ((rr - shape[1] / 2) * vol.spacing[1]) ** 2 + (
            (cc - shape[2] / 2) * vol.spacing[2]
        ) ** 2
        big_r = 0.5 * np.hypot(shape[1] * vol.spacing[1], shape[2] * vol.spacing[2])
        cup = (CUP_HU * np.clip(1.0 - r2 / big_r**2, 0.0, 1.0)).astype(np.float32)
        v = Volume(hu - cup[None], vol.spacing, vol.affine)
    elif name == "noise3x":
        extra = SOURCE_NOISE_HU * np.sqrt(NOISE_FACTOR**2 - 1.0)
        v = Volume(hu + rng.normal(0.0, extra, hu.shape).astype(np.float32), vol.spacing,
                   vol.affine)  # fmt: skip
    elif name == "cbct":
        v, lab, cut = _cbct(vol, lab, names, seed)
    elif name == "cbct_hollow":
        inner = ndimage.distance_transform_edt(lab > 0, sampling=vol.spacing) >= HOLLOW_DEPTH_MM
        hollow = np.where(inner, 40.0 + HOLLOW_K * (hu - 40.0), hu).astype(np.float32)
        v, lab, cut = _cbct(Volume(hollow, vol.spacing, vol.affine), lab, names, seed)
    elif name == "rot20":
        v, lab = _rotated(vol, lab, names)
    elif name == "ankle30":
        v, lab = _ankle(vol, lab, names)
    elif name == "mirror":
        ax = _axis_of(vol, (1, 0, 0))
        v = Volume(np.flip(hu, axis=ax).copy(), vol.spacing, vol.affine)
        lab = np.flip(lab, axis=ax).copy()
    else:
        raise ValueError(
            f"unknown corpus variant {name!r}; expected one of {VARIANTS + EXTRA_VARIANTS}"
        )
    present = {k: n for k, n in names.items() if (lab == k).any()}
    return Case(name, v, lab.astype(np.uint8), present, cut)


def other_anatomy(kind: str, *, spacing: float = 1.0, seed: int = 0) -> Volume:
    """A synthetic CT of a hand or a knee (HU): not a foot.

    Bones are cortical shells (1200 HU, 1.5 mm) over cancellous bone (250 HU) in soft tissue
    (40 HU) with 12 HU noise, in air.

    Parameters
    ----------
    kind : {"hand", "knee"}
    spacing : float
        Isotropic voxel (mm).
    seed : int
    """
    if kind == "hand":
        ext = (60.0, 200.0, 120.0)  # z (thickness), y (wrist -> fingertips), x (width)
        # (centre z, y, x), semi-axes: carpals and radius/ulna ends, then 5 rays of
        # metacarpal + 3 phalanges as ellipsoids along y
        parts = [((30, 25 + 12 * j, 35 + 12 * i), (7, 6, 5)) for i in range(4) for j in range(2)]
        parts += [((30, 8, 45), (9, 12, 11)), ((30, 8, 75), (7, 12, 7))]
        for i, x in enumerate((20, 40, 57, 73, 90)):
            y = 55.0
            for length in (50 - 3 * i, 35, 24, 16):
                parts.append(((30, y + length / 2, x), (4.5, length / 2 - 1.5, 4.5)))
                y += length
    elif kind == "knee":
        ext = (240.0, 140.0, 140.0)  # z (along the leg), y, x
        parts = [
            ((195, 70, 70), (60, 14, 14)),  # femoral shaft
            ((130, 72, 48), (25, 30, 20)),  # medial condyle
            ((130, 72, 92), (25, 30, 20)),  # lateral condyle
            ((150, 40, 70), (20, 8, 18)),  # patella
            ((92, 70, 70), (10, 32, 40)),  # tibial plateau
            ((45, 70, 70), (45, 15, 15)),  # tibial shaft
            ((70, 85, 112), (40, 6, 6)),  # fibula
        ]
    else:
        raise ValueError(f"kind must be 'hand' or 'knee', got {kind!r}")
    shape = tuple(round(e / spacing) for e in ext)
    z, y, x = np.ogrid[tuple(slice(0, n) for n in shape)]
    z, y, x = z * spacing, y * spacing, x * spacing
    outer = np.zeros(shape, bool)
    inner = np.zeros(shape, bool)
    for (cz, cy, cx), (az, ay, ax) in parts:
        q = ((z - cz) / az) ** 2 + ((y - cy) / ay) ** 2 + ((x - cx) / ax) ** 2
        outer |= q <= 1.0
        qi = ((z - cz) / (az - 1.5)) ** 2 + ((y - cy) / (ay - 1.5)) ** 2
        inner |= (qi + ((x - cx) / (ax - 1.5)) ** 2) <= 1.0
    soft = ndimage.binary_dilation(outer, iterations=max(1, round(8 / spacing)))
    hu = np.full(shape, -1000.0, np.float32)
    hu[soft] = 40.0
    hu[outer] = 1200.0
    hu[inner] = 250.0
    hu += np.random.default_rng(seed).normal(0.0, 12.0, shape).astype(np.float32)
    aff = np.diag([spacing, spacing, spacing, 1.0])
    aff[:3, :3] = np.array([[0, 0, spacing], [0, spacing, 0], [spacing, 0, 0]])
    return Volume(hu, (spacing,) * 3, aff)
