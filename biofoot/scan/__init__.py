"""Optical foot scanners: one subpackage per scanner over shared pieces.

- :mod:`.fpp` — fringe projection profilometry (``biofoot scan fpp``).
- :mod:`.stereo` — multi-camera stereo on markers (``biofoot scan stereo``).
- :mod:`.silhouette` — shape from silhouette, visual hull (``biofoot scan silhouette``), and
  two mirrors with one uncalibrated camera (``biofoot scan mirrors``).
- :mod:`.laser` — laser-stripe triangulation (``biofoot scan laser``).
- Shared: :mod:`.camera` (pinhole devices), :mod:`.calibio` (calibration files),
  :mod:`.cloud` (point clouds, PLY), :mod:`.surface` (meshes from points and voxels),
  :mod:`.virtual` (a virtual rig per scanner), :mod:`.compare` (scan vs reference).

Conventions (one place, used by every module):

- Images are ``(rows, cols)`` arrays; a stack of captures is ``(n, rows, cols)``. Pixel
  coordinates are ``(u, v) = (col, row)`` with the centre of pixel ``(0, 0)`` at ``(0, 0)``.
- A fringe pattern with ``k`` fringes across ``w`` projector pixels along its phase axis has
  phase ``phi(x) = 2*pi*k*x/w + origin`` and is shown with shifts ``delta_n = 2*pi*n/N``:
  ``I_n = A + B*cos(phi + sign*delta_n)``. Every phase function returns ``phi - origin``, so
  phases of all frequencies are zero at projector coordinate 0 and temporal unwrapping by a
  frequency ratio is exact (a constant origin times a ratio would break it).
- Lengths in mm; cameras follow OpenCV (``x_cam = R @ X + t``, pixels from ``K``).

The flat FPP modules of earlier versions moved into ``fpp/`` and ``virtual/``; their old
import paths (``biofoot.scan.phase``, ``biofoot.scan.rig`` ...) stay importable through
:data:`MOVED` (``biofoot.scan.stereo`` is now the multi-camera scanner; the FPP binocular
module is ``biofoot.scan.fpp.binocular``).
"""

import importlib
import sys

#: old module path -> new module path (the layout before the per-scanner subpackages)
MOVED = {
    **{
        f"biofoot.scan.{m}": f"biofoot.scan.fpp.{m}"
        for m in (
            "calib_height",
            "calib_procam",
            "decode",
            "ftpfast",
            "manifest",
            "patterns",
            "phase",
            "unwrap",
        )
    },
    **{f"biofoot.scan.{m}": f"biofoot.scan.virtual.{m}" for m in ("raster", "rig", "synth")},
}


def __getattr__(name: str):
    """``from biofoot.scan import phase`` (old layout) resolves to the moved module."""
    new = MOVED.get(f"{__name__}.{name}")
    if new is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    mod = importlib.import_module(new)
    sys.modules[f"{__name__}.{name}"] = mod
    return mod


class _MovedFinder:
    """Resolves ``import biofoot.scan.phase`` (old layout) to the module's new home."""

    @staticmethod
    def find_spec(fullname, path=None, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        import importlib.util

        return importlib.util.spec_from_loader(fullname, _MovedLoader(new))


class _MovedLoader:
    def __init__(self, new: str):
        self.new = new

    def create_module(self, spec):
        mod = importlib.import_module(self.new)
        self.spec = mod.__spec__
        return mod

    def exec_module(self, module):
        module.__spec__ = self.spec  # the import system set the alias's spec; restore


if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedFinder())
