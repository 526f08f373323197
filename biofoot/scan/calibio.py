"""Calibration files: OpenCV FileStorage (YAML / XML) with configurable key names.

Other people's files name the same matrices differently (``M1``/``cam_int``/``K``), so every
reader takes a ``keys`` mapping from our role names to the file's keys; a missing key is an
:class:`~biofoot.errors.InputError` naming the file and the key.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.io.atomic import atomic_path

#: Default key names per calibration kind (role -> FileStorage key).
PROCAM_KEYS = {
    "cam_K": "cam_int",
    "cam_dist": "cam_dist",
    "proj_K": "proj_int",
    "proj_dist": "proj_dist",
    "R": "roration",  # sic: the key procam-calibration writes
    "T": "translation",
}
STEREO_KEYS = {
    "K1": "M1",
    "D1": "D1",
    "K2": "M2",
    "D2": "D2",
    "R1": "R1",
    "P1": "P1",
    "R2": "R2",
    "P2": "P2",
    "Q": "Q",
}


def read_matrices(
    path: str | os.PathLike[str], keys: dict[str, str], optional: tuple[str, ...] = ()
) -> dict[str, np.ndarray]:
    """Read named matrices (or scalars, as 0-d arrays) from a FileStorage file.

    Parameters
    ----------
    path : YAML or XML FileStorage file
    keys : role -> key in the file
    optional : roles that may be absent

    Returns
    -------
    dict role -> float array
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise InputError(f"{path}: not an OpenCV FileStorage YAML/XML file")
    out = {}
    try:
        for role, key in keys.items():
            node = fs.getNode(key)
            if node.empty() or node.isNone():
                if role in optional:
                    continue
                raise InputError(
                    f"{path}: calibration key '{key}' (for {role}) is missing; "
                    f"set it in the manifest's [calibration.keys] table"
                )
            if node.isReal() or node.isInt():
                out[role] = np.asarray(node.real(), float)
            elif node.isSeq():
                out[role] = np.asarray([node.at(i).real() for i in range(node.size())], float)
            else:
                m = node.mat()
                if m is None:
                    raise InputError(f"{path}: key '{key}' is not a matrix or number")
                out[role] = np.asarray(m, float)
    finally:
        fs.release()
    return out


def write_matrices(path: str | os.PathLike[str], values: dict[str, object]) -> Path:
    """Write matrices / numbers as FileStorage (format from the suffix: .yml/.yaml/.xml)."""
    import cv2

    path = Path(path)
    if path.suffix.lower() not in (".yml", ".yaml", ".xml"):
        raise InputError(f"{path}: calibration files must end in .yml, .yaml or .xml")
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        for key, val in values.items():
            if np.ndim(val) == 0:
                fs.write(key, float(val))
            else:
                fs.write(key, np.asarray(val, float))
        fs.release()
    return path


def check_shape(m: dict[str, np.ndarray], role: str, shapes: tuple, where: str) -> np.ndarray:
    """``m[role]`` reshaped/validated against allowed element counts; names the file."""
    a = m[role]
    for s in shapes:
        if a.size == int(np.prod(s)):
            return a.reshape(s)
    raise InputError(
        f"{where}: {role} has {a.size} values, expected shape {' or '.join(map(str, shapes))}"
    )


#: Default keys of a single-camera FileStorage file (OpenCV's calibration sample names).
CAMERA_KEYS = {
    "K": "camera_matrix",
    "dist": "distortion_coefficients",
    "R": "R",
    "t": "T",
    "width": "image_width",
    "height": "image_height",
}


def read_middlebury(path: str | os.PathLike[str], mm_per_unit: float = 1.0):
    """Cameras of a Middlebury ``*_par.txt`` file (``name k11..k33 r11..r33 t1 t2 t3``).

    The first line is the number of views; ``P = K [R t]``. Translations are scaled by
    ``mm_per_unit`` (1000 for the Middlebury data, which are in metres).

    Returns
    -------
    dict image name -> ``(K (3, 3), R (3, 3), t (3,) mm)``
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    try:
        n = int(lines[0][0])
    except (IndexError, ValueError):
        raise InputError(f"{path}: first line must be the number of views") from None
    out = {}
    for k, parts in enumerate(lines[1:], start=2):
        if len(parts) != 22:
            raise InputError(f"{path}: line {k} has {len(parts)} fields, expected 22 (name K R t)")
        try:
            v = np.asarray(parts[1:], float)
        except ValueError:
            raise InputError(f"{path}: line {k} has a non-numeric value") from None
        out[parts[0]] = (v[:9].reshape(3, 3), v[9:18].reshape(3, 3), v[18:] * mm_per_unit)
    if len(out) != n:
        raise InputError(f"{path}: header says {n} views, found {len(out)}")
    return out


def read_camera(path: str | os.PathLike[str], keys: dict[str, str] | None = None):
    """One camera from a FileStorage file: ``(K, dist, R, t, size or None)``.

    ``R``/``t`` (world -> camera, mm) default to the identity when absent; ``size`` is
    ``(width, height)`` when the file records it.
    """
    keys = {**CAMERA_KEYS, **(keys or {})}
    m = read_matrices(path, keys, optional=("dist", "R", "t", "width", "height"))
    where = str(path)
    K = check_shape(m, "K", ((3, 3),), where)
    R = np.eye(3)
    if "R" in m:
        R = check_shape(m, "R", ((3, 3), (3,)), where)
        if R.shape == (3,):  # a Rodrigues vector
            import cv2

            R = cv2.Rodrigues(R)[0]
    t = check_shape(m, "t", ((3,),), where) if "t" in m else np.zeros(3)
    dist = m["dist"].ravel() if "dist" in m else np.zeros(5)
    size = None
    if "width" in m and "height" in m:
        size = (int(m["width"]), int(m["height"]))
    return K, dist, R, t, size
