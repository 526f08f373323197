"""Multi-frequency FTP with temporal unwrapping on a coarse grid (fast path, 7 MP < 1 s).

The FTP side lobes are band-limited far below the image Nyquist frequency, so the analytic
signal of every frequency is evaluated on a grid ``decimate`` times coarser (inverse FFT of the
cropped lobe), the hierarchical unwrapping runs there, and only the final absolute phase is
interpolated (bilinear) back to full resolution. Full-resolution work is one real FFT per
image plus one resize.
"""

from __future__ import annotations

import numpy as np
import scipy.fft as sfft

from biofoot.errors import InputError
from biofoot.scan.fpp import phase as ph
from biofoot.scan.fpp.unwrap import hierarchical

TWO_PI = 2.0 * np.pi


class FtpPlan:
    """Pre-computed window for images of one shape (reuse it across captures).

    Parameters
    ----------
    shape : (rows, cols) of the camera images (vertical fringes: carrier along cols)
    decimate : coarse-grid step, px
    band : side-lobe half-width as a fraction of each carrier
    """

    def __init__(self, shape: tuple[int, int], *, decimate: int = 8, band: float = 0.5):
        self.shape = (int(shape[0]), int(shape[1]))
        self.decimate = int(decimate)
        self.band = float(band)
        rows, cols = self.shape
        self.window = ph._tukey(rows)[:, None] * ph._tukey(cols)[None, :]

    def absolute_phase(
        self,
        images: np.ndarray,
        counts: list[float],
        camera_counts: list[float] | None = None,
        *,
        origin: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Absolute phase of the finest frequency and its fringe modulation, full size.

        Parameters
        ----------
        images : (n_freq, rows, cols), one fringe image per count (coarsest first)
        counts : fringe counts of the projected patterns
        camera_counts : carrier fringes across the camera image (default ``counts``)

        Returns
        -------
        phase : (rows, cols) float32 rad; modulation : (rows, cols) float32 grey levels
        """
        import cv2

        imgs = np.asarray(images)
        if imgs.shape[1:] != self.shape or imgs.shape[0] != len(counts):
            raise InputError(
                f"FTP: expected {len(counts)} images of {self.shape}, got {imgs.shape}"
            )
        rows, cols = self.shape
        camera_counts = list(counts) if camera_counts is None else list(camera_counts)
        wrapped, amp = [], None
        for img, k in zip(imgs, camera_counts, strict=True):
            a = img.astype(np.float32)
            a -= np.float32(a.mean())
            a *= self.window
            # only the pass band is needed: FFT the rows, keep the band's columns, FFT those
            # columns (half the work of a full rfft2)
            spec_rows = sfft.rfft(a, axis=1, workers=ph.FFT_WORKERS)
            hx, hy = ph.lobe_filters(spec_rows.shape, rows, cols, float(k), self.band)
            keep_x = np.nonzero(hx > 0)[0]
            keep_y = np.nonzero(hy > 0)[0]
            band = sfft.fft(spec_rows[:, keep_x], axis=0, workers=ph.FFT_WORKERS)[keep_y]
            p, amp = ph.band_grid_phase(band, keep_x, keep_y, hx, hy, rows, cols, self.decimate)
            wrapped.append(np.mod(p - np.float32(origin), np.float32(TWO_PI)))
        big = hierarchical(wrapped, list(counts)) if len(counts) > 1 else wrapped[0]
        full = cv2.resize(big, (cols, rows), interpolation=cv2.INTER_LINEAR)
        mod = cv2.resize(2.0 * amp, (cols, rows), interpolation=cv2.INTER_LINEAR)
        return full, mod
