"""Human and JSON summaries of a :class:`~biofoot.imaging.volume.Volume`."""

from __future__ import annotations

from typing import Any

import numpy as np

from biofoot.imaging.volume import Volume


def volume_summary(vol: Volume) -> dict[str, Any]:
    """Series, shape, spacing (mm), extent (mm, LPS) and HU range of a volume, as plain data."""
    lo, hi = vol.extent_mm()
    hmin, hmax = vol.hu_range()
    return {
        "series_uid": vol.meta.get("series_uid", ""),
        "description": vol.meta.get("series_description", ""),
        "modality": vol.meta.get("modality", ""),
        "shape": list(vol.shape),
        "spacing_mm": [round(s, 6) for s in vol.spacing],
        "extent_lo_mm": [round(float(v), 3) for v in lo],
        "extent_hi_mm": [round(float(v), 3) for v in hi],
        "size_mm": [round(float(v), 3) for v in (hi - lo)],
        "hu_min": hmin,
        "hu_max": hmax,
        "hu_mean": round(float(np.mean(vol.hu, dtype=np.float64)), 2),
        "dtype": str(vol.hu.dtype),
    }


def format_summary(s: dict[str, Any]) -> str:
    """Multi-line text form of :func:`volume_summary`."""
    lines = [
        f"series     {s['series_uid']} {s['description']!r} ({s['modality']})",
        f"shape      {' x '.join(map(str, s['shape']))} (planes x rows x cols), {s['dtype']}",
        f"spacing    {' x '.join(f'{v:g}' for v in s['spacing_mm'])} mm",
        "extent     x {0:.1f}..{3:.1f}  y {1:.1f}..{4:.1f}  z {2:.1f}..{5:.1f} mm (LPS)".format(
            *s["extent_lo_mm"], *s["extent_hi_mm"]
        ),
        f"HU range   {s['hu_min']:g} .. {s['hu_max']:g} (mean {s['hu_mean']:g})",
    ]
    return "\n".join(lines) + "\n"
