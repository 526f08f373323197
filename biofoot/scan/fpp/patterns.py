"""Projector patterns: gamma-pre-corrected N-step fringes and Gray codes, as 8-bit images.

The fringe formula (thesis, with ``I0 = 127.5`` and projector gamma 2.4):
``I = 2*I0*[1/2 + 1/2*cos(2*pi*k*x/w + origin + delta)]^(1/gamma)`` so that the light the
projector emits, ``(I/255)^gamma``, is an exact sinusoid.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.io.atomic import atomic_path

I0 = 127.5  # half of the 8-bit range, thesis pattern formula
DEFAULT_GAMMA = 2.4  # typical DLP/LCD projector gamma (thesis)
DIRECTIONS = ("vertical", "horizontal")  # vertical fringes: phase varies along columns (x)


def _axis_coords(width: int, height: int, direction: str) -> tuple[np.ndarray, int]:
    """Projector coordinate along the phase axis as a broadcastable (1, w) or (h, 1) array."""
    if width < 2 or height < 2:
        raise InputError(f"projector size must be at least 2 x 2 px, got {width} x {height}")
    if direction not in DIRECTIONS:
        raise InputError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    if direction == "vertical":
        return np.arange(width, dtype=float)[None, :], width
    return np.arange(height, dtype=float)[:, None], height


def _full(profile: np.ndarray, width: int, height: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(profile, (height, width)))


def phase_shifts(steps: int, sign: int = 1) -> np.ndarray:
    """The N-step shifts ``sign * 2*pi*n/N``, ``(N,)`` rad."""
    if int(steps) != steps or steps < 3:
        raise InputError(f"phase-shift steps must be an integer >= 3, got {steps!r}")
    return sign * 2.0 * np.pi * np.arange(int(steps)) / int(steps)


def fringe_patterns(
    width: int,
    height: int,
    counts: list[float] | tuple[float, ...],
    steps: int,
    *,
    direction: str = "vertical",
    gamma: float = DEFAULT_GAMMA,
    origin: float = 0.0,
    shift_sign: int = 1,
) -> np.ndarray:
    """Gamma-pre-corrected sinusoidal fringes for every fringe count and shift.

    Parameters
    ----------
    width, height : int
        Projector resolution in pixels.
    counts : sequence of float
        Number of fringes across the phase axis, one per frequency (e.g. 1, 3, 9, 36, 72).
    steps : int
        Phase shifts per frequency, N >= 3 (use 1 with :func:`single_fringes` for FTP).
    direction : {"vertical", "horizontal"}
        Vertical fringes vary along the projector columns.
    gamma : float
        Projector gamma to pre-correct (1 disables).
    origin : float
        Phase at projector coordinate 0, rad.

    Returns
    -------
    (len(counts) * steps, height, width) uint8
        Frequency-major order: all shifts of ``counts[0]``, then ``counts[1]`` ...
    """
    x, w = _axis_coords(width, height, direction)
    deltas = phase_shifts(steps, shift_sign)
    out = [
        _full(_fringe(x, w, k, d, gamma, origin), width, height)
        for k in _check_counts(counts)
        for d in deltas
    ]
    return np.stack(out)


def single_fringes(width, height, counts, *, direction="vertical", gamma=DEFAULT_GAMMA, origin=0.0):
    """One unshifted fringe image per count, for FTP: ``(len(counts), height, width) uint8``."""
    x, w = _axis_coords(width, height, direction)
    return np.stack(
        [_full(_fringe(x, w, k, 0.0, gamma, origin), width, height) for k in _check_counts(counts)]
    )


def _check_counts(counts) -> list[float]:
    counts = [float(k) for k in counts]
    if not counts or any(not np.isfinite(k) or k <= 0 for k in counts):
        raise InputError(f"fringe counts must be positive numbers, got {counts!r}")
    return counts


def _fringe(x, w, k, delta, gamma, origin) -> np.ndarray:
    if gamma <= 0:
        raise InputError(f"gamma must be > 0, got {gamma}")
    c = 0.5 + 0.5 * np.cos(2.0 * np.pi * k * x / w + origin + delta)
    return np.clip(np.rint(2.0 * I0 * c ** (1.0 / gamma)), 0, 255).astype(np.uint8)


def gray_code(index: np.ndarray) -> np.ndarray:
    """Binary-reflected Gray code of non-negative integers."""
    index = np.asarray(index, np.int64)
    return index ^ (index >> 1)


def gray_to_binary(code: np.ndarray, bits: int) -> np.ndarray:
    """Inverse of :func:`gray_code` for codes of ``bits`` bits."""
    b = np.asarray(code, np.int64).copy()
    shift = 1
    while shift < bits:
        b ^= b >> shift
        shift <<= 1
    return b


def gray_code_patterns(
    width: int,
    height: int,
    bits: int,
    *,
    direction: str = "vertical",
    inverse: bool = False,
    period: float | None = None,
) -> np.ndarray:
    """Binary Gray-code stripes, most significant bit first.

    Parameters
    ----------
    bits : int
        Number of code images; the stripe index of coordinate ``x`` is
        ``floor(x / stripe)`` with ``stripe = w / 2**bits`` (or ``period / 2**(bits - b0)``).
    inverse : bool
        Interleave each image with its inverse (pattern, inverse, pattern, ...), as OpenCV's
        GrayCodePattern does; decoding then compares the pair instead of a threshold.
    period : float, optional
        Phase-shift period in projector px for *complementary* Gray code: ``bits`` images code
        stripes of ``period / 2`` px (``bits - 1`` bits count the periods, the last one is the
        complementary half-period bit).

    Returns
    -------
    (bits or 2*bits, height, width) uint8 of 0 / 255
    """
    if int(bits) != bits or not 1 <= bits <= 16:
        raise InputError(f"Gray-code bits must be an integer in 1..16, got {bits!r}")
    x, w = _axis_coords(width, height, direction)
    stripe = w / 2**bits if period is None else period / 2.0
    code = gray_code(np.floor(x / stripe).astype(np.int64))
    imgs = []
    for b in range(bits - 1, -1, -1):
        img = _full((((code >> b) & 1) * 255).astype(np.uint8), width, height)
        imgs.append(img)
        if inverse:
            imgs.append(255 - img)
    return np.stack(imgs)


def write_png_sequence(
    images: np.ndarray, folder: str | os.PathLike[str], prefix: str = "pattern_"
) -> list[Path]:
    """Write ``(n, rows, cols) uint8`` images as ``folder/prefix000.png ...`` (atomically)."""
    import cv2

    images = np.asarray(images)
    if images.ndim != 3 or images.dtype != np.uint8:
        raise InputError(
            f"expected (n, rows, cols) uint8 images, got {images.shape} {images.dtype}"
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, img in enumerate(images):
        p = folder / f"{prefix}{i:03d}.png"
        with atomic_path(p) as tmp:
            if not cv2.imwrite(str(tmp), img):
                raise InputError(f"{p}: could not write PNG")
        paths.append(p)
    return paths
