"""From a capture stack to an absolute phase map with its validity mask.

Image order is the manifest's: every frequency's phase images (frequency-major), then the
Gray-code images (most significant bit first).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.fpp import phase as ph
from biofoot.scan.fpp import unwrap as uw
from biofoot.scan.fpp.manifest import Pattern


@dataclass(frozen=True)
class Decoded:
    """Absolute phase of the finest pattern and why pixels were rejected.

    Attributes
    ----------
    phase : (rows, cols) float32 rad, ``2*pi*k*x/w`` for the finest count ``k``
    mask : (rows, cols) bool
    modulation : (rows, cols) float32 grey levels (finest pattern)
    rejected : dict reason -> pixel count
    wrapped : (rows, cols) float32 rad, wrapped phase of the finest pattern (or None)
    mean : (rows, cols) float32 grey levels, mean intensity of the finest pattern (or None)
    """

    phase: np.ndarray
    mask: np.ndarray
    modulation: np.ndarray
    rejected: dict[str, int]
    wrapped: np.ndarray | None = None
    mean: np.ndarray | None = None

    @property
    def fringe_order(self) -> np.ndarray:
        """``(rows, cols) int32`` fringe order of the finest pattern: (absolute - wrapped) /
        2 pi, rounded; -1 where the phase is not valid."""
        k = np.rint((self.phase - self.wrapped) / (2 * np.pi))
        return np.where(self.mask & np.isfinite(k), k, -1).astype(np.int32)

    def projector_coord(self, pattern: Pattern) -> np.ndarray:
        """Projector column (vertical fringes) or row, px."""
        return self.phase * (pattern.extent / (2 * np.pi * pattern.counts[-1]))


def read_images(files: list[Path], what: str = "images") -> np.ndarray:
    """Read grey images ``(n, rows, cols)``; missing files and differing sizes are errors."""
    import cv2

    out, shape = [], None
    for f in files:
        f = Path(f)
        if not f.is_file():
            raise InputError(f"{what}: image {f} is missing")
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH)
        if img is None:
            raise InputError(f"{what}: {f} is not a readable image")
        if shape is None:
            shape = img.shape
        elif img.shape != shape:
            raise InputError(
                f"{what}: {f.name} is {img.shape[1]} x {img.shape[0]} px but {files[0].name} "
                f"is {shape[1]} x {shape[0]} px; all captures must have one size"
            )
        out.append(img)
    if not out:
        raise InputError(f"{what}: no images")
    return np.stack(out)


def check_count(images: np.ndarray, pattern: Pattern, what: str) -> None:
    n = images.shape[0]
    per = pattern.steps if pattern.kind == "phase-shift" else 1
    if n != pattern.n_images:
        few = "too few" if n < pattern.n_images else "too many"
        raise InputError(
            f"{what}: {few} images for the pattern: got {n}, expected {pattern.n_images} "
            f"({len(pattern.counts)} frequencies x {per}"
            f" {pattern.kind} + {pattern.gray_bits} Gray code)"
        )


def wrapped_phases(images: np.ndarray, pattern: Pattern, *, decimate: int = 1):
    """One :class:`~biofoot.scan.fpp.phase.WrappedPhase` per frequency."""
    out = []
    if pattern.kind == "phase-shift":
        n = pattern.steps
        for i in range(len(pattern.counts)):
            out.append(
                ph.nstep_phase(
                    images[i * n : (i + 1) * n],
                    origin=pattern.origin,
                    shift_sign=pattern.shift_sign,
                )
            )
    else:
        axis = 1 if pattern.direction == "vertical" else 0
        fine = _camera_count(images[len(pattern.counts) - 1], axis)
        scale = fine / pattern.counts[-1]  # camera fringes per projector fringe
        for i, k in enumerate(pattern.counts):
            out.append(
                ph.ftp_phase(
                    images[i],
                    k * scale,
                    direction=pattern.direction,
                    origin=pattern.origin,
                    decimate=decimate,
                )
            )
    return out


def _camera_count(img: np.ndarray, axis: int) -> float:
    """Fringes the camera sees along an axis: spectral peak of the mean profile (Hann
    window, parabolic interpolation between bins)."""
    prof = img.astype(np.float64).mean(axis=1 - axis)
    prof = (prof - prof.mean()) * np.hanning(prof.size)
    spec = np.abs(np.fft.rfft(prof))
    spec[:2] = 0
    k = int(np.argmax(spec))
    if 0 < k < spec.size - 1:
        a, b, c = np.log(spec[k - 1 : k + 2] + 1e-12)
        k = k + 0.5 * (a - c) / (a - 2 * b + c)
    return float(k)


def decode(
    images: np.ndarray,
    pattern: Pattern,
    *,
    min_modulation: float = 5.0,
    saturation: float = 255.0,
    gray_min_contrast: float = 0.0,
    min_intensity: float = 0.0,
    what: str = "images",
    decimate: int = 1,
) -> Decoded:
    """Absolute phase of a capture stack (see module docstring for the image order).

    ``min_intensity`` (grey levels) rejects pixels whose mean intensity over the finest
    pattern's images is below it (``low_intensity``: shadow, background), next to the
    modulation and saturation tests."""
    check_count(images, pattern, what)
    wps = wrapped_phases(images, pattern, decimate=decimate)
    fine = wps[-1]
    mask, rejected = ph.quality_mask(
        fine, images[: pattern.phase_images], min_modulation=min_modulation, saturation=saturation
    )
    for w in wps[:-1]:
        low = w.modulation < min_modulation
        rejected["low_modulation"] += int((low & mask).sum())
        mask &= ~low
    if min_intensity > 0:
        dark = fine.mean < min_intensity
        rejected["low_intensity"] = int((dark & mask).sum())
        mask &= ~dark
    u = pattern.unwrap
    if u == "hierarchical":
        absolute = uw.hierarchical([w.phase for w in wps], list(pattern.counts))
    elif u == "heterodyne":
        if len(pattern.counts) != 3:
            raise InputError(
                f"{what}: heterodyne unwrapping needs 3 frequencies, got {len(pattern.counts)}"
            )
        periods = tuple(pattern.extent / k for k in pattern.counts[::-1])
        absolute = uw.heterodyne3(tuple(w.phase for w in wps[::-1]), periods)
    elif u in ("gray", "complementary-gray"):
        gray = images[pattern.phase_images :]
        thr = fine.mean
        absolute, ok = uw.gray_phase_shift(
            fine.phase, gray, thr, complementary=(u == "complementary-gray")
        )
        if gray_min_contrast > 0:
            _, ok = uw.decode_gray(gray, threshold=thr, min_contrast=gray_min_contrast)
            rejected["gray_unreliable"] = int((mask & ~ok).sum())
            mask &= ok
    elif u == "spatial":
        absolute = uw.spatial(fine.phase, mask)
    else:
        absolute = fine.phase
    mask &= np.isfinite(absolute)
    return Decoded(
        absolute.astype(np.float32),
        mask,
        fine.modulation,
        rejected,
        np.asarray(fine.phase, np.float32),
        np.asarray(fine.mean, np.float32),
    )


def sorted_files(folder: str | os.PathLike[str], pattern: str) -> list[Path]:
    from biofoot.scan.fpp.manifest import _natural

    return sorted(Path(folder).glob(pattern), key=lambda p: _natural(p.name))
