"""Reading foot and last models: STL/PLY/OBJ (trimesh), STEP/IGES (build123d), Rhino .3dm.

Every reader returns a :class:`Model` in millimetres. Units are checked from the extent (the
largest bounding-box side): a foot or a last is :data:`MM_RANGE` mm long, so an extent below
:data:`METRES_MAX` is taken as metres and one in :data:`INCHES_RANGE` as inches. With
``units="auto"`` such a model is converted with a :class:`UnitsWarning`; ``units="mm"`` refuses
it; ``"m"``/``"in"`` scale without asking. A model whose separate bodies differ in size by more
than :data:`MIXED_RATIO` (part in mm, part in metres) is refused as having mixed units.
"""

from __future__ import annotations

import hashlib
import logging
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: Plausible largest extent (mm) of a foot (with or without the lower leg) or a last.
MM_RANGE = (60.0, 700.0)
#: A largest extent below this is read as metres (a foot is 0.1-0.4 m).
METRES_MAX = 1.0
#: A largest extent in this range is read as inches (a foot is 4-16 in).
INCHES_RANGE = (2.5, 30.0)
#: Scale factors to mm.
TO_MM = {"mm": 1.0, "m": 1000.0, "in": 25.4, "cm": 10.0}
#: Bodies whose extents differ by more than this factor mean a file with mixed units.
MIXED_RATIO = 20.0
#: Bodies smaller than this share of the largest one's faces are ignored by the mixed-units check.
MIXED_MIN_FACES = 0.05
#: Chord tolerance (mm) of the tessellation of STEP/IGES/3dm surfaces.
TESSELLATION_MM = 0.2
FORMATS = {
    ".stl": "trimesh",
    ".ply": "trimesh",
    ".obj": "trimesh",
    ".off": "trimesh",
    ".step": "step",
    ".stp": "step",
    ".iges": "iges",
    ".igs": "iges",
    ".3dm": "3dm",
}
#: Rhino UnitSystem names → mm factor.
RHINO_UNITS = {"Millimeters": 1.0, "Centimeters": 10.0, "Meters": 1000.0, "Inches": 25.4}


class UnitsWarning(UserWarning):
    """A model's extent says it is not in millimetres; it was converted."""


@dataclass(frozen=True)
class Model:
    """A foot or last surface in mm.

    Attributes
    ----------
    vertices : (n, 3) float
        mm, in the file's own frame.
    faces : (m, 3) int
    name : str
    source : str
        The file it came from ("" if built in memory).
    sha256 : str
        Hash of the source file's bytes (or of the arrays when built in memory).
    notes : list of str
        What was done on reading (unit conversion, tessellation).
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = ""
    source: str = ""
    sha256: str = ""
    notes: list = field(default_factory=list)


def array_hash(vertices: np.ndarray, faces: np.ndarray) -> str:
    """SHA-256 of a mesh's arrays (float64 vertices, int64 faces)."""
    h = hashlib.sha256(np.ascontiguousarray(vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, np.int64).tobytes())
    return h.hexdigest()


def file_hash(path: str | Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _body_extents(vertices: np.ndarray, faces: np.ndarray) -> list[tuple[float, int]]:
    """(largest extent, faces) of each connected body."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    k, lab = connected_components(g, directed=False)
    if k == 1:
        return [(float(np.ptp(vertices, axis=0).max()), len(faces))]
    out = []
    flab = lab[faces[:, 0]]
    nf = np.bincount(flab, minlength=k)
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    np.minimum.at(lo, lab, vertices)
    np.maximum.at(hi, lab, vertices)
    for i in range(k):
        if nf[i]:
            out.append((float((hi[i] - lo[i]).max()), int(nf[i])))
    return out


def check_units(vertices: np.ndarray, faces: np.ndarray, units: str, label: str):
    """Scale factor to mm for a model, with the note to keep (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    units : {"auto", "mm", "m", "in", "cm"}
    label : str
        File or model name for messages.

    Returns
    -------
    scale : float
    note : str
        Empty when nothing was converted.
    """
    if units not in ("auto", *TO_MM):
        raise InputError(f"{label}: units must be one of auto, mm, m, cm, in; got {units!r}")
    bodies = _body_extents(vertices, faces)
    big = max(b[1] for b in bodies)
    sizes = [e for e, nf in bodies if nf >= MIXED_MIN_FACES * big and e > 0]
    if len(sizes) > 1 and max(sizes) / min(sizes) > MIXED_RATIO:
        raise InputError(
            f"{label}: mixed units: its bodies have extents from {min(sizes):.4g} to "
            f"{max(sizes):.4g} (ratio {max(sizes) / min(sizes):.0f} > {MIXED_RATIO:g}); "
            "export every part in one unit"
        )
    ext = float(np.ptp(vertices, axis=0).max())
    if units != "auto":
        scale = TO_MM[units]
        if units == "mm" and not MM_RANGE[0] <= ext <= MM_RANGE[1]:
            raise InputError(
                f"{label}: largest extent {ext:.4g} is not a foot or last in mm "
                f"(expected {MM_RANGE[0]:g}-{MM_RANGE[1]:g}); pass --units m|in|cm|auto"
            )
        return scale, ("" if scale == 1.0 else f"scaled from {units} to mm (x{scale:g})")
    if MM_RANGE[0] <= ext <= MM_RANGE[1]:
        return 1.0, ""
    if ext < METRES_MAX:
        guess = "m"
    elif INCHES_RANGE[0] <= ext <= INCHES_RANGE[1]:
        guess = "in"
    else:
        raise InputError(
            f"{label}: largest extent {ext:.4g} fits neither mm ({MM_RANGE[0]:g}-"
            f"{MM_RANGE[1]:g}), metres (< {METRES_MAX:g}) nor inches ({INCHES_RANGE[0]:g}-"
            f"{INCHES_RANGE[1]:g}); pass --units"
        )
    scale = TO_MM[guess]
    warnings.warn(
        f"{label}: largest extent {ext:.4g} suggests {guess}; scaled by {scale:g} to mm "
        "(pass --units mm to refuse such files)",
        UnitsWarning,
        stacklevel=3,
    )
    return scale, f"extent {ext:.4g} read as {guess}; scaled by {scale:g} to mm"


def _read_trimesh(path: Path):
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception as exc:  # trimesh raises many types on bad files
        raise InputError(f"{path}: cannot read as a mesh: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path}: holds no triangles (a point cloud? mesh it first)")
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), []


def _read_cad(path: Path, kind: str):
    import build123d as bd

    try:
        shape = bd.import_step(str(path)) if kind == "step" else bd.import_iges(str(path))
    except Exception as exc:  # OCCT reader errors
        raise InputError(f"{path}: cannot read as {kind.upper()}: {exc}") from exc
    verts, tris = shape.tessellate(TESSELLATION_MM)
    if not tris:
        raise InputError(f"{path}: {kind.upper()} file has no surfaces to tessellate")
    v = np.array([[p.X, p.Y, p.Z] for p in verts], float)
    return v, np.asarray(tris, np.int64), [f"{kind.upper()} tessellated at {TESSELLATION_MM} mm"]


def _read_3dm(path: Path):
    try:
        import rhino3dm
    except ImportError as exc:  # pragma: no cover - rhino3dm is a dependency
        raise InputError(f"{path}: reading .3dm needs rhino3dm (pip install rhino3dm)") from exc
    model = rhino3dm.File3dm.Read(str(path))
    if model is None:
        raise InputError(f"{path}: not a readable Rhino .3dm file")
    vs, fs, n = [], [], 0
    skipped = 0
    for obj in model.Objects:
        geo = obj.Geometry
        meshes = []
        if isinstance(geo, rhino3dm.Mesh):
            meshes = [geo]
        elif isinstance(geo, rhino3dm.Brep):
            for face in geo.Faces:
                m = face.GetMesh(rhino3dm.MeshType.Any)
                if m is not None:
                    meshes.append(m)
            skipped += not meshes
        elif isinstance(geo, rhino3dm.Extrusion):
            m = geo.GetMesh(rhino3dm.MeshType.Any)
            meshes = [m] if m is not None else []
            skipped += not meshes
        for m in meshes:
            v = np.array([[p.X, p.Y, p.Z] for p in m.Vertices], float)
            tri = []
            for i in range(len(m.Faces)):
                a, b, c, d = m.Faces[i]
                tri.append((a, b, c))
                if d != c:
                    tri.append((a, c, d))
            vs.append(v)
            fs.append(np.asarray(tri, np.int64) + n)
            n += len(v)
    if not fs:
        why = f" ({skipped} Brep/extrusion objects have no cached render mesh)" if skipped else ""
        raise InputError(
            f"{path}: no meshes in the .3dm file{why}; save it with render meshes or export STL"
        )
    unit = str(model.Settings.ModelUnitSystem).split(".")[-1]
    notes = [f".3dm model units: {unit}"]
    v = np.vstack(vs)
    if unit in RHINO_UNITS and RHINO_UNITS[unit] != 1.0:
        v = v * RHINO_UNITS[unit]
        notes.append(f"scaled from {unit} to mm")
    return v, np.vstack(fs), notes


def read_model(path: str | Path, *, units: str = "auto") -> Model:
    """Read a foot or last surface, in mm.

    Parameters
    ----------
    path : str or Path
        ``.stl .ply .obj .off .step .stp .iges .igs .3dm``.
    units : {"auto", "mm", "m", "cm", "in"}
        See the module docstring.

    Returns
    -------
    Model
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    kind = FORMATS.get(path.suffix.lower())
    if kind is None:
        raise InputError(
            f"{path}: unknown format {path.suffix!r}; expected one of {', '.join(FORMATS)}"
        )
    if kind == "trimesh":
        v, f, notes = _read_trimesh(path)
    elif kind == "3dm":
        v, f, notes = _read_3dm(path)
    else:
        v, f, notes = _read_cad(path, kind)
    model = from_arrays(v, f, name=path.stem, units=units, label=str(path))
    return Model(
        model.vertices,
        model.faces,
        name=path.stem,
        source=str(path),
        sha256=file_hash(path),
        notes=notes + model.notes,
    )


def from_arrays(vertices, faces, *, name: str = "", units: str = "auto", label: str = "") -> Model:
    """A :class:`Model` from arrays (checked, unit-converted; inputs not changed)."""
    v = np.array(vertices, float)
    f = np.array(faces, np.int64)
    label = label or name or "model"
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise InputError(
            f"{label}: vertices must be (n, 3) and faces (m, 3), got {v.shape}, {f.shape}"
        )
    if len(f) < 4 or not np.all(np.isfinite(v)):
        raise InputError(f"{label}: needs >= 4 triangles with finite vertices, got {len(f)}")
    scale, note = check_units(v, f, units, label)  # warns (UnitsWarning) when it scales
    return Model(
        v * scale, f, name=name, source="", sha256=array_hash(v, f), notes=[note] if note else []
    )
