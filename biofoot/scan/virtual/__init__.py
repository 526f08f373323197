"""Virtual scanners with exact ground truth, one per scanner, all rendering from meshes.

- :mod:`.fringe` — fringe projection (camera + projector); its names are re-exported here,
  so ``from biofoot.scan import virtual; virtual.render(...)`` keeps working.
- :mod:`.raster` — exact z-buffer rasterisation shared by every rig.
- :mod:`.rig` — the thesis FPP rig; :mod:`.synth` — FPP datasets on disk.
- :mod:`.views` — rings of calibrated cameras, silhouettes and marker images (stereo,
  silhouette); :mod:`.markers` — skin markers for stereo; :mod:`.laser` — the laser-stripe
  rig; :mod:`.mirrors` — one camera and two mirrors (five views in one image).
"""

from biofoot.scan.virtual.fringe import (
    EPS_MM,
    SHADOW_MAP_SCALE,
    SHADOW_TOLERANCE_MM,
    Lighting,
    Mesh,
    Plane,
    Sphere,
    Truth,
    cast,
    cast_grid,
    geometry,
    render,
)

__all__ = [
    "EPS_MM",
    "SHADOW_MAP_SCALE",
    "SHADOW_TOLERANCE_MM",
    "Lighting",
    "Mesh",
    "Plane",
    "Sphere",
    "Truth",
    "cast",
    "cast_grid",
    "geometry",
    "render",
]
