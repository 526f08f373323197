"""Wrapped phase from fringe images: N-step least squares and Fourier-transform profilometry.

Every function returns the phase *relative to the pattern's origin*, wrapped to
``[0, 2*pi)``: ``phi = (2*pi*k*x/w) mod 2*pi`` where ``x`` is the projector coordinate.
Sign convention: captures ``I_n = A + B*cos(phi + origin + sign*2*pi*n/N)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft

from biofoot.errors import InputError

TWO_PI = 2.0 * np.pi
FFT_WORKERS = 2  # the project's reference machine has 2 cores


@dataclass(frozen=True)
class WrappedPhase:
    """A wrapped phase map with its fringe statistics.

    Attributes
    ----------
    phase : (rows, cols) float32
        Wrapped phase in [0, 2*pi), rad, origin removed.
    modulation : (rows, cols) float32
        Fringe amplitude B in grey levels (N-step) or side-lobe magnitude (FTP).
    mean : (rows, cols) float32
        Background A in grey levels (N-step); NaN-free; for FTP the low-pass image.
    """

    phase: np.ndarray
    modulation: np.ndarray
    mean: np.ndarray


def wrap(phi: np.ndarray) -> np.ndarray:
    """Wrap to ``[0, 2*pi)``."""
    return np.mod(phi, TWO_PI)


def _stack(images, min_n: int, what: str) -> np.ndarray:
    imgs = np.asarray(images)
    if imgs.ndim != 3:
        raise InputError(f"{what}: expected a (n, rows, cols) image stack, got shape {imgs.shape}")
    if imgs.shape[0] < min_n:
        raise InputError(f"{what}: needs at least {min_n} images, got {imgs.shape[0]}")
    return imgs


def nstep_phase(
    images: np.ndarray, *, origin: float = 0.0, shift_sign: int = 1, shifts=None
) -> WrappedPhase:
    """N-step least-squares phase.

    Parameters
    ----------
    images : (N, rows, cols) array, N >= 3
        Captures with shifts ``sign*2*pi*n/N`` (or the explicit ``shifts``, rad).
    origin : float
        Pattern phase at projector coordinate 0, rad; subtracted.

    Returns
    -------
    WrappedPhase
        ``modulation = 2/N*|sum I_n exp(i delta_n)|`` in grey levels.
    """
    imgs = _stack(images, 3, "N-step phase")
    n = imgs.shape[0]
    d = np.asarray(shifts, float) if shifts is not None else shift_sign * TWO_PI * np.arange(n) / n
    if d.shape != (n,):
        raise InputError(f"N-step phase: {n} images but {d.size} shifts")
    # accumulate image by image in float32 (no float copy of the whole stack)
    s = np.zeros(imgs.shape[1:], np.float32)
    c = np.zeros_like(s)
    total = np.zeros_like(s)
    frame = np.zeros_like(s)
    for k in range(n):
        np.copyto(frame, imgs[k], casting="unsafe")
        total += frame
        sk, ck = np.float32(np.sin(d[k])), np.float32(np.cos(d[k]))
        if abs(sk) > 1e-7:
            s += sk * frame
        if abs(ck) > 1e-7:
            c += ck * frame
    # sum I_n cos(delta_n) = N/2 B cos(phi), sum I_n sin(delta_n) = -N/2 B sin(phi)
    phi = np.arctan2(-s, c)
    phi -= np.float32(origin)
    phi = wrap(phi).astype(np.float32, copy=False)
    mod = np.hypot(s, c)
    mod *= np.float32(2.0 / n)
    total *= np.float32(1.0 / n)
    return WrappedPhase(phi, mod, total)


def _band(n: int, k0: float, half: float) -> np.ndarray:
    """Hann-tapered pass band around bin ``k0`` of half-width ``half`` bins, over ``n`` bins."""
    k = np.arange(n, dtype=np.float32)
    x = np.clip(np.abs(k - k0) / max(half, 0.5), 0, 1)
    return (0.5 + 0.5 * np.cos(np.pi * x)).astype(np.float32)


def ftp_phase(
    image: np.ndarray,
    count: float,
    *,
    direction: str = "vertical",
    extent: float | None = None,
    origin: float = 0.0,
    band: float = 0.5,
    window: bool = True,
    decimate: int = 1,
) -> WrappedPhase:
    """Fourier-transform profilometry (Takeda 1982) on one fringe image.

    2-D real FFT, a Hann-tapered side-lobe filter centred on the carrier, inverse FFT and
    ``angle``. With ``decimate > 1`` the inverse transform is evaluated on a coarser grid
    (every ``decimate`` px, the band is far narrower than that grid's Nyquist limit) and
    bilinearly interpolated back; results are then smooth-phase accurate and several times
    faster (benchmarks/fpp.py).

    Parameters
    ----------
    image : (rows, cols) array
    count : float
        Carrier fringes across the image's phase axis (``extent`` px; default the image size).
        For a camera image this is the number of fringes the camera sees.
    direction : {"vertical", "horizontal"}
        Vertical fringes: carrier along columns (x).
    band : float
        Filter half-width as a fraction of the carrier frequency (0 < band < 1).
    window : bool
        Taper the image edges (Tukey, 10 %) before the FFT to limit leakage.
    decimate : int
        Output-grid step of the inverse transform (1 = full resolution).

    Returns
    -------
    WrappedPhase
        Phase relative to ``origin`` in [0, 2*pi), the side-lobe magnitude (as the
        modulation, grey levels) and the low-pass background.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise InputError(f"FTP: expected one (rows, cols) image, got shape {img.shape}")
    if not 0 < band < 1:
        raise InputError(f"FTP: band must be in (0, 1), got {band}")
    if direction not in ("vertical", "horizontal"):
        raise InputError(f"FTP: direction must be vertical or horizontal, got {direction!r}")
    a = img.astype(np.float32)
    if direction == "horizontal":
        a = a.T
    rows, cols = a.shape
    if count <= 0 or count >= cols / 2:
        raise InputError(f"FTP: carrier count must be in (0, {cols / 2}), got {count}")
    k0 = count * cols / (extent or cols)
    mean = float(a.mean())
    a = a - mean
    if window:
        a *= _tukey(rows)[:, None]
        a *= _tukey(cols)[None, :]
    spec = sfft.rfft2(a, workers=FFT_WORKERS)
    hx, hy = lobe_filters(spec.shape, rows, cols, k0, band)
    if decimate <= 1:
        lobe = spec * hy[:, None] * hx[None, :]
        full = np.zeros((rows, cols), np.complex64)
        full[:, : spec.shape[1]] = lobe
        z = sfft.ifft2(full, workers=FFT_WORKERS)
        phi = wrap(np.angle(z) - origin).astype(np.float32)
        mod = (2.0 * np.abs(z)).astype(np.float32)
    else:
        ph, amp = _decimated_inverse(spec, hx, hy, rows, cols, decimate)
        phi = wrap(ph - np.float32(origin))
        mod = 2.0 * amp
    low = np.full_like(phi, mean)
    if direction == "horizontal":
        phi, mod, low = phi.T, mod.T, low.T
    return WrappedPhase(np.ascontiguousarray(phi), np.ascontiguousarray(mod), low)


def lobe_filters(spec_shape, rows, cols, k0, band):
    """Separable Hann-tapered side-lobe filter: along the carrier axis around bin ``k0`` with
    half-width ``band*k0`` bins, and the same cut-off (cycles/px) along the other axis."""
    half = band * k0
    hx = _band(spec_shape[1], k0, half)
    ky = half * rows / cols
    qy = np.fft.fftfreq(rows, 1.0 / rows).astype(np.float32)
    hy = (0.5 + 0.5 * np.cos(np.pi * np.clip(np.abs(qy) / max(ky, 0.5), 0, 1))).astype(np.float32)
    return hx, hy


def _tukey(n: int, alpha: float = 0.1) -> np.ndarray:
    from scipy.signal.windows import tukey

    return tukey(n, alpha).astype(np.float32)


def _decimated_inverse(spec, hx, hy, rows, cols, step) -> tuple[np.ndarray, np.ndarray]:
    """Phase and magnitude of the analytic signal computed on a coarse grid, resized to full
    size (bilinear; the phase is made continuous on the coarse grid first)."""
    import cv2

    ph, amp = small_grid_phase(spec, hx, hy, rows, cols, step)
    ph_full = cv2.resize(ph.astype(np.float32), (cols, rows), interpolation=cv2.INTER_LINEAR)
    amp_full = cv2.resize(amp, (cols, rows), interpolation=cv2.INTER_LINEAR)
    return ph_full, amp_full


def small_grid_phase(spec, hx, hy, rows, cols, step) -> tuple[np.ndarray, np.ndarray]:
    """Continuous total phase and magnitude of the side lobe on a ``step``-coarser grid.

    ``spec`` is the full ``rfft2`` spectrum; see :func:`band_grid_phase`.
    """
    keep_x = np.nonzero(hx > 0)[0]
    keep_y = np.nonzero(hy > 0)[0]
    return band_grid_phase(spec[np.ix_(keep_y, keep_x)], keep_x, keep_y, hx, hy, rows, cols, step)


def band_grid_phase(sub, keep_x, keep_y, hx, hy, rows, cols, step):
    """Side-lobe phase on a coarse grid from the spectrum's pass-band block only.

    The side lobe occupies bins ``[k0 - half, k0 + half]``; it is moved to baseband and
    inverted on the small grid, with a phase ramp that puts the samples at the pixel
    positions ``cv2.resize`` assumes (``x = (m + 1/2) * cols/mc - 1/2``); the carrier phase is
    put back and the phase made continuous (``np.unwrap``, valid for a smooth lobe).

    Parameters
    ----------
    sub : (len(keep_y), len(keep_x)) complex
        ``rfft2`` coefficients at rows ``keep_y`` and columns ``keep_x``.

    Returns
    -------
    phase, magnitude : (rows // step, cols // step) float32
    """
    mc, mr = max(cols // step, 8), max(rows // step, 8)
    if keep_x.size >= mc or keep_y.size >= mr:
        raise InputError(f"FTP: decimate={step} is too coarse for this carrier band")
    kc = round(float(keep_x.mean()))
    qx = keep_x - kc  # baseband column bins
    qy = np.fft.fftfreq(rows, 1.0 / rows)[keep_y].astype(int)
    dx, dy = (cols / mc - 1) / 2, (rows / mr - 1) / 2
    ramp_x = np.exp(2j * np.pi * qx * dx / cols).astype(np.complex64)
    ramp_y = np.exp(2j * np.pi * qy * dy / rows).astype(np.complex64)
    small = np.zeros((mr, mc), np.complex64)
    sub = sub * (hy[keep_y] * ramp_y)[:, None]
    small[np.ix_(qy % mr, qx % mc)] = sub * (hx[keep_x] * ramp_x)[None, :]
    z = sfft.ifft2(small, workers=FFT_WORKERS) * (mr * mc / (rows * cols))
    xs = np.arange(mc) * cols / mc + dx
    ph = np.angle(z) + (2 * np.pi * kc / cols) * xs[None, :]
    return _unwrap2(ph).astype(np.float32), np.abs(z).astype(np.float32)


def _unwrap2(ph: np.ndarray) -> np.ndarray:
    """Make a smooth small-grid phase continuous along both axes (for interpolation)."""
    ph = np.unwrap(ph, axis=1)
    return np.unwrap(ph, axis=0)


def quality_mask(
    wp: WrappedPhase,
    images: np.ndarray | None = None,
    *,
    min_modulation: float = 5.0,
    saturation: float = 254.0,
) -> tuple[np.ndarray, dict[str, int]]:
    """Valid pixels: modulation above ``min_modulation`` and no saturated capture.

    Returns
    -------
    mask : (rows, cols) bool
    counts : dict
        ``{"low_modulation": n, "saturated": m}`` pixels rejected for each reason.
    """
    low = wp.modulation < min_modulation
    sat = np.zeros_like(low)
    if images is not None:
        sat = (np.asarray(images) >= saturation).any(axis=0)
    mask = ~(low | sat)
    # a saturated pixel counts as saturated (its modulation is clipped too)
    return mask, {"low_modulation": int((low & ~sat).sum()), "saturated": int(sat.sum())}
