"""Fringe projection profilometry: patterns, phase, unwrapping, calibration, reconstruction.

``run(manifest, out_dir)`` is the ``biofoot scan fpp`` route (:mod:`.pipeline`).
"""

from biofoot.scan.fpp.pipeline import run

__all__ = ["run"]
