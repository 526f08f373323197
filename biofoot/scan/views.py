"""Calibrated views for the multi-view scanners (stereo, silhouette): images + cameras.

A manifest's ``[calibration]`` table names either a Middlebury ``*_par.txt`` file
(``format = "middlebury"``, views matched by image name) or one OpenCV FileStorage file per
view (``format = "opencv"``, ``files`` a glob or list matched in order to the images).
Every camera is checked against its image: a recorded image size must equal the image's,
and the principal point must lie inside the image (a calibration for another image size).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.config import Table
from biofoot.errors import ConfigError, InputError
from biofoot.scan import calibio
from biofoot.scan.camera import Camera
from biofoot.scan.fpp.manifest import image_list

FORMATS = ("middlebury", "opencv")


@dataclass(frozen=True)
class View:
    """One calibrated image: its file and camera (world mm)."""

    path: Path
    camera: Camera


def read_image(path: Path, where: str) -> np.ndarray:
    """An image as ``(rows, cols)`` grey or ``(rows, cols, 3)`` BGR uint8/uint16."""
    import cv2

    if not Path(path).is_file():
        raise InputError(f"{where}: image {path} not found")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{where}: {path} is not a readable image")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    return img


def image_size(path: Path, where: str) -> tuple[int, int]:
    img = read_image(path, where)
    return int(img.shape[1]), int(img.shape[0])


def check_camera(cam_size, K: np.ndarray, size: tuple[int, int], where: str) -> None:
    """Refuse a calibration made for another image size (``where`` names the file)."""
    w, h = size
    if cam_size is not None and tuple(cam_size) != (w, h):
        raise InputError(
            f"{where}: calibration is for {cam_size[0]} x {cam_size[1]} px images, "
            f"the image is {w} x {h} px"
        )
    cx, cy = K[0, 2], K[1, 2]
    if not (0 <= cx < w and 0 <= cy < h):
        raise InputError(
            f"{where}: principal point ({cx:g}, {cy:g}) px lies outside the {w} x {h} px "
            "image: a calibration for another image size?"
        )


def load_views(images: list[Path], ct: Table, where: str) -> list[View]:
    """Cameras for ``images`` from a ``[calibration]`` table (keys: format, file/files,
    mm_per_unit, keys); reads ``ct`` to the end (unknown keys are errors)."""
    fmt = ct.string("format", "middlebury", choices=FORMATS)
    scale = ct.number("mm_per_unit", 1.0, check=lambda v: v > 0, expect="> 0")
    views = []
    if fmt == "middlebury":
        path = ct.path("file")
        cams = calibio.read_middlebury(path, scale)
        for img in images:
            if img.name not in cams:
                raise InputError(f"{path}: no camera for image {img.name} ({where})")
            K, R, t = cams[img.name]
            size = image_size(img, where)
            check_camera(None, K, size, f"{path} ({img.name})")
            views.append(View(img, Camera(K, size, R, t)))
    else:
        files = image_list(ct.raw("files"), ct.base, f"{ct.where} files")
        keys = ct.raw("keys", {})
        if not isinstance(keys, dict) or not all(isinstance(v, str) for v in keys.values()):
            raise ConfigError(f'{ct.where} keys: expected role = "key" strings')
        unknown = sorted(set(keys) - set(calibio.CAMERA_KEYS))
        if unknown:
            raise ConfigError(
                f"{ct.where} keys: unknown role(s) {', '.join(map(repr, unknown))}; "
                f"expected {', '.join(calibio.CAMERA_KEYS)}"
            )
        if len(files) != len(images):
            raise ConfigError(
                f"{ct.where} files: {len(files)} calibration files for {len(images)} images"
            )
        for img, f in zip(images, files, strict=True):
            K, dist, R, t, csize = calibio.read_camera(f, keys)
            size = image_size(img, where)
            check_camera(csize, K, size, str(f))
            views.append(View(img, Camera(K, size, R, t * scale, dist)))
    ct.done()
    return views


class ManifestReader:
    """The parts every multi-view scanner manifest shares (stereo, silhouette, mirrors,
    laser): the top-level ``root``, ``name`` and ``description`` keys, ``[images] files``
    and sections whose relative paths resolve against ``root``.

    Parameters
    ----------
    path : the manifest (TOML)
    root : a data folder overriding the manifest's ``root`` key (paths are relative to it)
    """

    def __init__(self, path: str | Path, root: str | Path | None = None):
        self.path = Path(path)
        self.top = Table.from_file(self.path)
        base = self.top.path("root", self.path.parent)
        self.base = Path(root) if root is not None else base
        self.top.raw("name", "")
        self.top.raw("description", "")

    def section(self, key: str, optional: bool = False) -> Table:
        """``[key]`` as a :class:`Table` (``optional``: an absent table reads as empty)."""
        data = self.top.raw(key, {}) if optional else self.top.raw(key)
        return Table(data, f"{self.path} [{key}]", self.base)

    def images(self, extra: tuple[str, ...] = ()) -> tuple[list[Path], dict]:
        """``[images] files`` (a glob or a list) and the optional lists named in ``extra``
        (``None`` where absent); reads ``[images]`` to the end."""
        it = self.section("images")
        files = image_list(it.raw("files"), self.base, f"{self.path} [images] files")
        more = {}
        for k in extra:
            more[k] = (
                image_list(it.raw(k), self.base, f"{self.path} [images] {k}") if it.has(k) else None
            )
        it.done()
        return files, more

    def views(self, images: list[Path]) -> list[View]:
        """Calibrated views of ``images`` from ``[calibration]`` (:func:`load_views`)."""
        return load_views(images, self.section("calibration"), str(self.path))

    def done(self) -> None:
        """Unknown top-level keys are errors."""
        self.top.done()


def threshold_value(st: Table, key: str = "threshold", otsu: bool = True):
    """A threshold as a fraction of full scale in (0, 1), or ``None`` for ``"otsu"`` (the
    default where ``otsu`` is allowed; otherwise the default is ``None``: automatic)."""
    thr = st.raw(key, "otsu" if otsu else None)
    if otsu and thr == "otsu":
        return None
    if not otsu and thr is None:
        return None
    if isinstance(thr, bool) or not isinstance(thr, int | float) or not 0 < thr < 1:
        alt = ' or "otsu"' if otsu else ""
        raise ConfigError(f"{st.where} {key}: expected a fraction in (0, 1){alt}, got {thr!r}")
    return float(thr)


def bounds_value(t: Table, key: str = "bounds") -> np.ndarray:
    """A search box ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` (mm) as ``(2, 3)`` floats."""
    b = t.raw(key)
    try:
        bounds = np.asarray(b, float)
    except (TypeError, ValueError):
        bounds = np.zeros(0)
    if bounds.shape != (2, 3) or not (bounds[1] > bounds[0]).all():
        raise ConfigError(
            f"{t.where} {key}: expected [[xmin, ymin, zmin], [xmax, ymax, zmax]] mm, got {b!r}"
        )
    return bounds
