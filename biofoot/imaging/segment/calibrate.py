"""Intensity calibration of a CT from its own histogram: air, fat, soft-tissue and bone levels.

A cone-beam CT's grey values are not Hounsfield units (soft tissue may read 150–200 below its
HU value, cortex anywhere from 400 to 1700), so no threshold of the segmentation may assume HU.
The levels are found from the volume itself and every threshold is applied on the *calibrated*
scale ``hu = (grey - offset) / scale``, the linear map that puts the air and soft-tissue levels
(the two levels every foot CT holds; Hounsfield's scale is linear in the attenuation) where
the *VHF CT* reads them, :data:`MAP_AIR_HU` and :data:`MAP_SOFT_HU` (-968 and +61 HU): every
level and threshold of the segmentation was set on that scan, so they sit where they sat
relative to its tissues. (The nominal -1000 / +40 HU put a mapped CT's soft tissue 21 HU
below the VHF's and moved every threshold by as much relative to it: the corpus's ``grey``
and ``cupping`` variants, the VHF under a linear map and under a beam-hardening dip, read
11 and 12 bones correct against 12 and 13, docs/segment.md.) The levels are found as:

1. a three-class Otsu split of the histogram (:func:`skimage.filters.threshold_multiotsu`)
   gives air | the rest (its upper limit is often between a cushion and the tissue);
2. air = the mode of the lowest class (a padding spike at the minimum value, e.g. -1024 outside
   the reconstruction circle, excluded); soft tissue = the tallest peak above the air class
   (narrow and common, where a cushion is broad and bone spread wide); its width
   (sd) from the half maximum of the peak's upper flank; fat = the mode between air and
   soft tissue below ``soft - 2 sd``, if there is one;
3. bone: the values above ``soft + 4 sd``; their median is the cancellous/cortical mixture
   and their 90th percentile the cortical level.

A CT whose levels already sit at the HU values (air within :data:`HU_AIR_TOL` of -1000 and
soft tissue within :data:`HU_SOFT_TOL` of +40) is taken as calibrated and left as it is, so a
clinical CT in HU is segmented exactly as before.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: Nominal HU of air and soft tissue: a CT whose levels sit near them is taken as calibrated.
AIR_HU = -1000.0
SOFT_HU = 40.0
#: Where the linear map of a CT not in HU puts its air and soft-tissue levels: the levels
#: :func:`calibrate` finds on the VHF feet CT (``shared/data/ct/vhf-feet``, -968.5 and
#: +61.5 HU), the scan every threshold was set on.
MAP_AIR_HU = -968.0
MAP_SOFT_HU = 61.0
#: ... and its fat level when it holds no air (nominal HU).
MAP_FAT_HU = -100.0
#: A CT is taken as calibrated HU when its levels are this close to the HU values.
HU_AIR_TOL = 80.0
HU_SOFT_TOL = 60.0
#: Values sampled from the volume (evenly strided) for the histogram.
MAX_SAMPLES = 2_000_000
#: Histogram bins over the 0.1–99.9 % range of the samples.
BINS = 512
#: Smoothing of the histogram before the modes are taken (bins).
SMOOTH_BINS = 2.0
#: The air class must hold this fraction of the voxels to be called air.
MIN_AIR_FRACTION = 0.01
#: The bone class must hold this fraction of the tissue voxels to be called bone.
MIN_BONE_FRACTION = 0.002
#: Bone starts this many soft-tissue sd above the soft-tissue level at least.
BONE_SD = 4.0


@dataclass(frozen=True)
class Levels:
    """Intensity levels of a CT, in its own grey values, and the map to calibrated HU.

    Attributes
    ----------
    air, fat : float or None
        Air and fat levels (grey); None when the CT holds none.
    soft, soft_sd : float
        Soft-tissue level and its spread (grey).
    cancellous, cortical : float or None
        Median and 90th percentile of the bone class (grey); None without bone.
    scale, offset : float
        ``grey = scale * hu + offset``.
    calibrated : bool
        True when the CT was already in HU (``scale = 1, offset = 0``).
    thresholds : tuple of float
        The two multi-Otsu class limits (grey).
    """

    air: float | None
    fat: float | None
    soft: float
    soft_sd: float
    cancellous: float | None
    cortical: float | None
    scale: float
    offset: float
    calibrated: bool
    thresholds: tuple

    def to_hu(self, grey):
        """Calibrated HU of grey values (array or float)."""
        return (np.asarray(grey, np.float32) - np.float32(self.offset)) / np.float32(self.scale)

    def to_grey(self, hu: float) -> float:
        """Grey value of a calibrated HU value."""
        return float(self.scale * hu + self.offset)

    def as_dict(self) -> dict:
        """JSON-ready copy (grey values rounded to 0.1, plus the HU of each level)."""
        d = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}
        d["thresholds"] = [round(float(t), 1) for t in self.thresholds]
        for k in ("air", "fat", "soft", "cancellous", "cortical"):
            v = getattr(self, k)
            d[f"{k}_hu"] = None if v is None else round(float(self.to_hu(v)), 1)
        return d

    def describe(self) -> str:
        """One line naming the levels found (grey values)."""
        parts = [
            f"{k} {getattr(self, k):.0f}"
            for k in ("air", "fat", "soft", "cancellous", "cortical")
            if getattr(self, k) is not None
        ]
        return "levels found (grey): " + ", ".join(parts) + f" (soft sd {self.soft_sd:.0f})"


def samples(grey: np.ndarray, max_samples: int = MAX_SAMPLES) -> np.ndarray:
    """Evenly strided sample (float32) of a volume's values, deterministic."""
    flat = np.asarray(grey).reshape(-1)
    step = max(1, flat.size // max_samples)
    return flat[::step].astype(np.float32)


def _hist(v: np.ndarray, lo: float, hi: float):
    edges = np.linspace(lo, hi, BINS + 1)
    h, _ = np.histogram(v, bins=edges)
    return ndimage.gaussian_filter1d(h.astype(float), SMOOTH_BINS), 0.5 * (edges[1:] + edges[:-1])


def _mode(v: np.ndarray, lo: float, hi: float) -> float:
    h, c = _hist(v, lo, hi)
    return float(c[int(h.argmax())])


def _upper_sd(v: np.ndarray, mode: float, width: float) -> float:
    """sd of a peak from the half maximum of its upper flank."""
    h, c = _hist(v, mode - width, mode + width)
    k = int(np.abs(c - mode).argmin())
    half = h[k] / 2.0
    above = np.flatnonzero(h[k:] < half)
    hwhm = (c[k + above[0]] - mode) if above.size else width
    return float(max(hwhm / np.sqrt(2.0 * np.log(2.0)), (c[1] - c[0])))


def calibrate(grey: np.ndarray, *, source: str = "the CT") -> Levels:
    """Find the intensity levels of a CT volume from its histogram.

    Parameters
    ----------
    grey : (planes, rows, cols) array
        The CT's values (HU or uncalibrated grey).
    source : str
        Name used in error messages.

    Returns
    -------
    Levels

    Raises
    ------
    InputError
        A constant-valued volume, or one without two tissue classes.
    """
    from skimage.filters import threshold_multiotsu

    v = samples(grey)
    lo, hi = (float(x) for x in np.percentile(v, [0.1, 99.9]))
    vmin, vmax = float(v.min()), float(v.max())
    if vmax <= vmin:
        raise InputError(f"{source}: every voxel has the value {vmin:g}: no image to segment")
    if hi <= lo:
        lo, hi = vmin, vmax
    inside = v[(v >= lo) & (v <= hi)]
    try:
        t1, t2 = (float(t) for t in threshold_multiotsu(inside, classes=3, nbins=256))
    except ValueError as exc:
        raise InputError(
            f"{source}: values {vmin:g}..{vmax:g} hold fewer than three intensity classes "
            "(air, tissue, bone)"
        ) from exc
    low = v[v < t1]
    if low.size and np.mean(low == vmin) > 0.2:  # padding outside the reconstruction circle
        low = low[low > vmin]
    tissue = v[(v >= t1) & (v < t2)]
    air = _mode(low, lo, t1) if low.size >= MIN_AIR_FRACTION * v.size else None
    if tissue.size == 0:
        raise InputError(f"{source}: no soft tissue between {t1:g} and {t2:g}")
    # the tallest peak above air: soft tissue is narrow and common; a cushion or table (the
    # VHF's at -620 HU) is broad, bone is spread over a wide range
    soft = _mode(v[v >= t1], t1, hi)
    sd = _upper_sd(v, soft, max(t2 - soft, soft - t1, 1e-3))
    fat = None
    fat_hi = soft - 2.0 * sd
    if air is not None and fat_hi > air + 0.5 * (soft - air):
        lo_fat = air + 0.5 * (soft - air)
        cand = v[(v > lo_fat) & (v < fat_hi)]
        if cand.size > 0.02 * tissue.size:
            m = _mode(cand, lo_fat, fat_hi)
            fat = m if lo_fat < m < fat_hi - (fat_hi - lo_fat) * 0.02 else None
    # not max(t2, ...): where bone is a small share of the volume (the phantom) the upper
    # Otsu limit falls inside the cortex (~600 HU) and the class held the cortex alone
    # (median ~1000 HU instead of the cancellous/cortical mix)
    bone_lo = soft + BONE_SD * sd
    bone = v[v > bone_lo]
    body = v[v >= t1].size
    canc = cort = None
    if bone.size >= MIN_BONE_FRACTION * max(body, 1):
        canc, cort = (float(x) for x in np.percentile(bone, [50, 90]))
    if air is not None:
        scale = (soft - air) / (MAP_SOFT_HU - MAP_AIR_HU)
    elif fat is not None:
        scale = (soft - fat) / (MAP_SOFT_HU - MAP_FAT_HU)
    else:
        scale = 1.0
    if scale <= 0:
        raise InputError(f"{source}: soft tissue {soft:g} is not above air {air:g}")
    offset = soft - scale * MAP_SOFT_HU
    calibrated = (
        air is not None and abs(air - AIR_HU) <= HU_AIR_TOL and abs(soft - SOFT_HU) <= HU_SOFT_TOL
    )
    if calibrated:
        scale, offset = 1.0, 0.0
    lv = Levels(air, fat, soft, sd, canc, cort, float(scale), float(offset), calibrated, (t1, t2))
    log.info(
        "calibration: %s; %s",
        lv.describe(),
        "HU" if calibrated else f"hu = (g - {offset:.1f}) / {scale:.3f}",
    )
    return lv


#: A working volume whose soft-tissue noise (sd, calibrated HU) exceeds this is smoothed down
#: to it: the VHF (a clinical CT) reads 17 HU; the thresholds and the sheetness were tuned there.
NOISE_TARGET_HU = 25.0


#: Soft tissue for the noise estimate: voxels within this of the soft-tissue level (HU).
NOISE_WINDOW_HU = 250.0


def soft_noise(hu: np.ndarray, soft: float) -> float:
    """Noise sd (HU) of a calibrated volume, from neighbour differences in soft tissue.

    The difference of two neighbouring voxels holds twice the noise variance and little of
    the tissue's own variation, so ``sd = 1.4826 MAD(d) / sqrt(2)`` over the neighbour pairs
    (all three axes) whose two voxels lie within :data:`NOISE_WINDOW_HU` of ``soft``; the
    MAD ignores the pairs across an edge. (The width of the soft-tissue histogram peak, used
    before, also holds the spread of fat, muscle and tendon and the shift of a noisy peak's
    mode: it read 93 HU on the VHF with noise of 62 HU added, and the denoising Gaussian was
    0.68 voxel instead of 0.53; the VHF itself reads 16-17 HU either way.)
    """
    a = np.asarray(hu, np.float32)
    step = max(1, a.size // MAX_SAMPLES)
    ds = []
    for ax in range(3):
        m = np.moveaxis(a, ax, 0)
        x, y = m[:-1].ravel()[::step], m[1:].ravel()[::step]
        keep = (np.abs(x - soft) < NOISE_WINDOW_HU) & (np.abs(y - soft) < NOISE_WINDOW_HU)
        ds.append(y[keep] - x[keep])
    d = np.concatenate(ds)
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def denoise(hu: np.ndarray, spacing, soft: float = SOFT_HU) -> tuple[np.ndarray, float]:
    """Smooth a noisy calibrated volume so its soft-tissue sd is :data:`NOISE_TARGET_HU`.

    A Gaussian of ``sigma`` voxels cuts white noise by ``(2 sqrt(pi) sigma)^(3/2)``, so
    ``sigma = (sd / target)^(2/3) / (2 sqrt(pi))`` (0.5 voxel for a threefold noise). A volume
    at or below the target is returned as it is.

    Returns
    -------
    hu : (planes, rows, cols) float32
    sd : float
        The soft-tissue sd measured before (HU).
    """
    sd = soft_noise(hu, soft)
    if sd <= NOISE_TARGET_HU * 1.2:
        return hu, sd
    sigma = (sd / NOISE_TARGET_HU) ** (2.0 / 3.0) / (2.0 * np.sqrt(np.pi))
    log.info("calibration: soft-tissue noise %.0f HU: smoothed (sigma %.2f voxel)", sd, sigma)
    return ndimage.gaussian_filter(np.asarray(hu, np.float32), sigma), sd


#: Half-width of the band about the air/soft-tissue midpoint whose gradient measures the blur
#: (a fraction of the air-to-soft contrast).
EDGE_BAND = 0.1
#: Air and tissue lie within this many voxels (along an axis) of an edge voxel.
EDGE_REACH = 2


def edge_sigma_mm(hu: np.ndarray, air: float, soft: float, spacing) -> float:
    """Blur of a CT (mm): the Gaussian sigma of its skin edge, a step from air to soft tissue.

    A step of contrast ``D`` blurred by a Gaussian of ``sigma`` has the gradient
    ``D / (sqrt(2 pi) sigma)`` at its midpoint, so ``sigma = D / (sqrt(2 pi) g)`` with ``g``
    the median gradient magnitude (central differences, per mm) of the voxels within
    :data:`EDGE_BAND` of the contrast from the midpoint of ``air`` and ``soft`` (the skin,
    and the air pockets between toes: every foot CT holds them, and no tissue edge reads
    there). Central differences and the voxel's own partial volume are part of it: it is a
    relative measure, comparable between CTs on one working grid (the VHF CT's 1 mm grid
    reads 0.86 mm, a crop of its right foot 0.83 mm; a linear resampling or a Gaussian of
    0.5 mm adds to it in quadrature).

    Parameters
    ----------
    hu : (planes, rows, cols) float
        Calibrated values.
    air, soft : float
        The air and soft-tissue levels of ``hu`` (same scale).
    spacing : (3,) float
        Voxel size (mm).

    Returns
    -------
    float
        mm; 0 when no voxel lies in the band.
    """
    a = np.asarray(hu, np.float32)
    d = float(soft - air)
    mid = 0.5 * (air + soft)
    if d <= 0:
        return 0.0
    idx = np.nonzero(np.abs(a - mid) < EDGE_BAND * d)
    if idx[0].size == 0:
        return 0.0

    def at(ax, step):  # the values ``step`` voxels along ``ax`` from each band voxel
        moved = list(idx)
        moved[ax] = np.clip(idx[ax] + step, 0, a.shape[ax] - 1)
        return a[tuple(moved)]

    # on an edge: air and tissue both within EDGE_REACH voxels along an axis (a smooth stretch
    # of values near the midpoint, a foam cushion or a padded border, is no edge)
    lo = np.full(idx[0].size, np.inf, np.float32)
    hi = np.full(idx[0].size, -np.inf, np.float32)
    g2 = np.zeros(idx[0].size, np.float64)
    for ax, h in enumerate(spacing):
        for step in range(1, EDGE_REACH + 1):
            for v in (at(ax, step), at(ax, -step)):
                lo = np.minimum(lo, v)
                hi = np.maximum(hi, v)
        # central differences (one-sided on the block's faces, as np.gradient)
        fwd, bwd = at(ax, 1), at(ax, -1)
        span = (np.minimum(idx[ax] + 1, a.shape[ax] - 1) - np.maximum(idx[ax] - 1, 0)) * h
        g2 += ((fwd - bwd) / np.maximum(span, 1e-9)).astype(np.float64) ** 2
    edge = (lo < air + 0.2 * d) & (hi > soft - 0.2 * d)
    if not edge.any():
        return 0.0
    g = float(np.median(np.sqrt(g2[edge])))
    return d / (np.sqrt(2.0 * np.pi) * g) if g > 0 else 0.0
