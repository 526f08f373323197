"""The rebuilt surface as an OpenCASCADE solid; STEP export and re-import.

The :class:`~biofoot.geometry.surface.LoftSurface` becomes one ``Geom_BSplineSurface``
(periodic in ``u``, clamped in ``v``); ``BRepBuilderAPI_MakeFace`` bounds it by its natural
limits (a seam edge and two degenerate edges at the tips, like a sphere), and the face is closed
into a shell and a solid, checked with ``BRepCheck_Analyzer`` and ``ShapeFix_Solid``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from biofoot.errors import StageError
from biofoot.geometry.surface import LoftSurface
from biofoot.io.atomic import atomic_path

log = logging.getLogger(__name__)

#: Tolerance (mm) for degenerate (tip) edges when the face is made.
DEGENERATE_TOL_MM = 1e-6


def occ_surface(surf: LoftSurface):
    """The surface as an OCP ``Geom_BSplineSurface`` (bicubic, U-periodic, V-clamped)."""
    from OCP.collections import Array1_double, Array1_int, Array2_gp_Pnt
    from OCP.Geom import Geom_BSplineSurface
    from OCP.gp import gp_Pnt

    nv, nu = surf.poles.shape[:2]
    poles = Array2_gp_Pnt(1, nu, 1, nv)
    p = surf.poles
    for i in range(nu):
        for j in range(nv):
            poles.SetValue(i + 1, j + 1, gp_Pnt(*map(float, p[j, i])))
    uk, um = Array1_double(1, nu + 1), Array1_int(1, nu + 1)
    for i in range(nu + 1):
        uk.SetValue(i + 1, float(i))
        um.SetValue(i + 1, 1)
    knots, mults = np.unique(surf.v_knots, return_counts=True)
    vk, vm = Array1_double(1, len(knots)), Array1_int(1, len(knots))
    for i, (k, m) in enumerate(zip(knots, mults, strict=True)):
        vk.SetValue(i + 1, float(k))
        vm.SetValue(i + 1, int(m))
    return Geom_BSplineSurface(poles, uk, vk, um, vm, 3, 3, True, False)


def _solid_of(face, fix: bool):
    """A solid bounded by one closed face (ShapeFix_Solid orients it when ``fix``)."""
    from OCP.BRep import BRep_Builder
    from OCP.ShapeFix import ShapeFix_Solid
    from OCP.TopoDS import TopoDS_Shell, TopoDS_Solid

    builder = BRep_Builder()
    shell = TopoDS_Shell()
    builder.MakeShell(shell)
    builder.Add(shell, face)
    shell.Closed(True)
    solid = TopoDS_Solid()
    builder.MakeSolid(solid)
    builder.Add(solid, shell)
    if not fix:
        return solid
    sf = ShapeFix_Solid(solid)
    sf.Perform()
    return sf.Solid()


def make_solid(surf: LoftSurface, name: str = ""):
    """A valid closed OCP ``TopoDS_Solid`` bounded by the surface.

    Raises
    ------
    StageError
        If OpenCASCADE cannot make a face, or the solid fails the validity check.
    """
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace
    from OCP.BRepCheck import BRepCheck_Analyzer

    mf = BRepBuilderAPI_MakeFace(occ_surface(surf), DEGENERATE_TOL_MM)
    if not mf.IsDone():
        raise StageError(f"{name or 'bone'}: OpenCASCADE could not make a face of the surface")
    solid = _solid_of(mf.Face(), fix=True)
    if volume(solid) < 0 < surf.volume():
        # ShapeFix orients the shell with a point classifier, which a surface that touches
        # itself can fool; the B-spline's own (exact) volume says which side is inside, so the
        # face is taken as built, or reversed (the face, not the solid: STEP keeps it)
        for face in (mf.Face(), mf.Face().Reversed()):
            solid = _solid_of(face, fix=False)
            if volume(solid) > 0:
                break
        log.debug("%s: ShapeFix orientation overridden (it disagreed with the surface)", name)
    if not BRepCheck_Analyzer(solid).IsValid():
        raise StageError(f"{name or 'bone'}: the rebuilt solid fails the OpenCASCADE check")
    if volume(solid) <= 0:
        raise StageError(f"{name or 'bone'}: the rebuilt solid has a non-positive volume")
    return solid


def volume(shape) -> float:
    """Volume (mm^3) of an OCP shape."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, props)
    return float(props.Mass())


def is_valid_closed(shape) -> bool:
    """True when the shape passes ``BRepCheck_Analyzer`` and has closed shells only."""
    from OCP.BRepCheck import BRepCheck_Analyzer, BRepCheck_Shell, BRepCheck_Status
    from OCP.TopAbs import TopAbs_SHELL
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    if not BRepCheck_Analyzer(shape).IsValid():
        return False
    ex = TopExp_Explorer(shape, TopAbs_SHELL)
    n = 0
    while ex.More():
        if (
            BRepCheck_Shell(TopoDS.Shell(ex.Current())).Closed()
            != BRepCheck_Status.BRepCheck_NoError
        ):
            return False
        n += 1
        ex.Next()
    return n > 0


def write_step(solid, path: str | Path, name: str = "") -> Path:
    """Write a solid to a STEP file (mm) atomically; return the path."""
    import build123d

    shape = build123d.Solid(solid)
    if name:
        shape.label = name
    with atomic_path(path) as tmp:
        if not build123d.export_step(shape, tmp):
            raise StageError(f"STEP export failed for {path}")
    return Path(path)


def read_step(path: str | Path):
    """The OCP shape of a STEP file."""
    import build123d

    return build123d.import_step(str(path)).wrapped
