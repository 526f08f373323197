"""FE displacements against optical scans (``biofoot validate``, docs/validate.md).

:mod:`~biofoot.validate.skin` (the model skin, its FE displacement and zones),
:mod:`~biofoot.validate.register` (scan files, units, trimmed rigid ICP, mirror check),
:mod:`~biofoot.validate.nonrigid` (non-rigid ICP: the measured displacement field),
:mod:`~biofoot.validate.compare` (distances, zone statistics, displacement comparison),
:mod:`~biofoot.validate.run` (files), :mod:`~biofoot.validate.synthetic` (scans of a skin
through the virtual FPP scanner, for the closed loop).
"""

from biofoot.validate.run import validate, validate_arrays
from biofoot.validate.skin import ZONES, Skin, read_skin

__all__ = ["ZONES", "Skin", "read_skin", "validate", "validate_arrays"]
