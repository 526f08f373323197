"""Geometry stage: bone STLs → smooth B-spline solids (STEP), deviation reports, joint capsules.

Public API (see ``docs/rebuild.md``):

- :func:`rebuild_bone` (``mesh, spacing=1.0, ...`` → :class:`Rebuild`) and :func:`write_rebuild`;
- :func:`make_capsules` (``{name: mesh}`` → ``{joint: Capsule}``).
"""

from biofoot.geometry.capsules import Capsule, make_capsules
from biofoot.geometry.rebuild import Rebuild, rebuild_bone, write_rebuild

__all__ = ["Capsule", "Rebuild", "make_capsules", "rebuild_bone", "write_rebuild"]
