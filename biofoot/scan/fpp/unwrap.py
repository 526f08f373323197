"""Phase unwrapping: temporal (hierarchical, heterodyne), Gray code, and spatial fallback.

All wrapped inputs are in ``[0, 2*pi)`` with the pattern origin removed (see
:mod:`biofoot.scan.fpp.phase`), so the absolute phase ``Phi = 2*pi*k*x/w`` of frequency ``k`` is
``Phi_j * k / k_j`` for every other frequency ``k_j``.
"""

from __future__ import annotations

import itertools

import numpy as np

from biofoot.errors import InputError

TWO_PI = 2.0 * np.pi


def hierarchical(wrapped: list[np.ndarray], counts: list[float]) -> np.ndarray:
    """Temporal multi-frequency unwrapping (coarse to fine).

    ``Phi_i = phi_i + 2*pi*round((Phi_{i-1} * k_i/k_{i-1} - phi_i) / (2*pi))`` with
    ``Phi_0 = phi_0`` (the coarsest pattern must hold at most one fringe over the field).

    Parameters
    ----------
    wrapped : list of (rows, cols) float
        Wrapped phases in [0, 2*pi), coarsest first.
    counts : list of float
        Fringe counts of the same patterns (increasing).

    Returns
    -------
    (rows, cols) float32
        Absolute phase of the finest frequency, rad.
    """
    if len(wrapped) != len(counts) or len(counts) < 2:
        raise InputError(
            f"hierarchical unwrapping needs >= 2 frequencies with one phase each, got "
            f"{len(wrapped)} phases for counts {list(counts)}"
        )
    if any(b <= a for a, b in itertools.pairwise(counts)):
        raise InputError(f"fringe counts must increase (coarse to fine), got {list(counts)}")
    if counts[0] > 1.0 + 1e-9:
        raise InputError(f"the coarsest pattern must have <= 1 fringe, got {counts[0]}")
    big = np.asarray(wrapped[0], np.float32)
    for phi, k_prev, k in zip(wrapped[1:], counts[:-1], counts[1:], strict=True):
        phi = np.asarray(phi, np.float32)
        ratio = np.float32(k / k_prev)
        order = np.rint((big * ratio - phi) * np.float32(1.0 / TWO_PI))
        big = phi + np.float32(TWO_PI) * order
    return big


def heterodyne3(
    wrapped: tuple[np.ndarray, np.ndarray, np.ndarray], periods: tuple[float, float, float]
) -> np.ndarray:
    """Three-frequency heterodyne (multi-wavelength) unwrapping.

    Beat phases ``phi_12 = phi_1 - phi_2`` (period ``P1*P2/(P2-P1)``), ``phi_23``, and their
    beat ``phi_123`` must span the whole field once; each level is then unwrapped
    hierarchically from the beat above it.

    Parameters
    ----------
    wrapped : three (rows, cols) arrays
        Wrapped phases for periods ``P1 < P2 < P3`` (projector px), in [0, 2*pi).
    periods : (P1, P2, P3)

    Returns
    -------
    (rows, cols) float32
        Absolute phase of period ``P1``.
    """
    p1, p2, p3 = (float(p) for p in periods)
    if not 0 < p1 < p2 < p3:
        raise InputError(f"heterodyne periods must satisfy 0 < P1 < P2 < P3, got {periods}")
    f1, f2, f3 = (np.asarray(w, np.float32) for w in wrapped)
    p12 = p1 * p2 / (p2 - p1)
    p23 = p2 * p3 / (p3 - p2)
    p123 = p12 * p23 / abs(p23 - p12)
    phi12 = np.mod(f1 - f2, TWO_PI)
    phi23 = np.mod(f2 - f3, TWO_PI)
    phi123 = np.mod(phi12 - phi23, TWO_PI) if p23 > p12 else np.mod(phi23 - phi12, TWO_PI)
    big123 = phi123  # one period over the field
    big12 = _step(big123, phi12, p123 / p12)
    return _step(big12, f1, p12 / p1)


def _step(big: np.ndarray, phi: np.ndarray, ratio: float) -> np.ndarray:
    order = np.rint((big * np.float32(ratio) - phi) / np.float32(TWO_PI))
    return (phi + np.float32(TWO_PI) * order).astype(np.float32)


def decode_gray(
    images: np.ndarray,
    *,
    threshold: np.ndarray | float | None = None,
    inverse: np.ndarray | None = None,
    min_contrast: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Decode captured Gray-code images (most significant bit first) to stripe indices.

    Parameters
    ----------
    images : (bits, rows, cols)
    threshold : (rows, cols) or float, optional
        Bit is 1 where the image exceeds it (e.g. the N-step mean, or (white+black)/2).
    inverse : (bits, rows, cols), optional
        Captures of the inverted patterns; the bit is ``image > inverse`` (robust to albedo).
    min_contrast : float
        Pixels where any bit differs from its threshold/inverse by less are flagged.

    Returns
    -------
    index : (rows, cols) int32
        Decoded stripe index.
    reliable : (rows, cols) bool
    """
    imgs = np.asarray(images, np.float32)
    if imgs.ndim != 3:
        raise InputError(f"Gray code: expected (bits, rows, cols), got shape {imgs.shape}")
    if inverse is not None:
        ref = np.asarray(inverse, np.float32)
        if ref.shape != imgs.shape:
            raise InputError(f"Gray code: inverse shape {ref.shape} != pattern {imgs.shape}")
    elif threshold is not None:
        ref = np.broadcast_to(np.asarray(threshold, np.float32), imgs.shape[1:])[None]
    else:
        raise InputError("Gray code: give a threshold or the inverse images")
    diff = imgs - ref
    bits = diff > 0
    reliable = (np.abs(diff) >= min_contrast).all(axis=0)
    code = np.zeros(imgs.shape[1:], np.int64)
    for b in bits:
        code = (code << 1) | b
    from biofoot.scan.fpp.patterns import gray_to_binary

    return gray_to_binary(code, imgs.shape[0]).astype(np.int32), reliable


def complementary_gray(phase: np.ndarray, k1: np.ndarray, k2: np.ndarray) -> np.ndarray:
    """Absolute phase from phase shifting plus complementary Gray code (Zhang et al. 2011).

    Parameters
    ----------
    phase : (rows, cols)
        Wrapped phase in [0, 2*pi) with 0 at the start of each period (origin removed).
    k1 : (rows, cols) int
        Period index from the first ``n`` Gray-code bits.
    k2 : (rows, cols) int
        ``floor((V + 1) / 2)`` of the ``n + 1``-bit half-period code ``V``.

    Returns
    -------
    (rows, cols) float32 absolute phase: ``phi + 2*pi*K2`` where ``phi <= pi/2``,
    ``phi + 2*pi*K1`` in between, ``phi + 2*pi*(K2 - 1)`` where ``phi >= 3*pi/2``.
    """
    phase = np.asarray(phase, np.float32)
    order = np.where(phase <= np.pi / 2, k2, np.where(phase >= 1.5 * np.pi, k2 - 1, k1))
    return (phase + np.float32(TWO_PI) * order).astype(np.float32)


def gray_phase_shift(phase: np.ndarray, gray_images: np.ndarray, threshold, *, complementary=True):
    """Absolute phase from wrapped ``phase`` and its Gray-code captures.

    ``gray_images`` holds ``n`` period bits (+1 complementary half-period bit when
    ``complementary``), most significant first, binarised against ``threshold``.

    Returns
    -------
    absolute : (rows, cols) float32
    reliable : (rows, cols) bool
    """
    v, ok = decode_gray(gray_images, threshold=threshold)
    if complementary:
        k1 = v >> 1
        k2 = (v + 1) >> 1
        return complementary_gray(phase, k1, k2), ok
    return (np.asarray(phase, np.float32) + np.float32(TWO_PI) * v).astype(np.float32), ok


def spatial(phase: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Quality-guided spatial unwrapping (scikit-image, Herraez et al. 2002) — a fallback for
    single-frequency captures; the result is relative (one unknown 2*pi*n offset per region).
    """
    from skimage.restoration import unwrap_phase

    phase = np.asarray(phase, float)
    wrapped = np.angle(np.exp(1j * phase))
    if mask is not None:
        wrapped = np.ma.masked_array(wrapped, mask=~np.asarray(mask, bool))
        out = unwrap_phase(wrapped)
        return np.ma.filled(out, np.nan).astype(np.float32)
    return unwrap_phase(wrapped).astype(np.float32)
