"""Scan manifests: which images, which pattern, which calibration (TOML, checked keys).

See docs/scan.md for the schema and one example per shared dataset. Paths are relative to
the manifest's folder, or to ``root`` (itself relative to the manifest) when given.
"""

from __future__ import annotations

import glob as globmod
import itertools
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from biofoot.config import Table
from biofoot.errors import ConfigError
from biofoot.guards import Param

#: Numeric manifest options: unit, physical range, plausible range (docs/safety.md).
MANIFEST_PARAMS = {
    "square_mm": Param("mm", 0.0, 1000.0, plausible=(1.0, 100.0), open_lo=True),
    "min_modulation": Param("grey levels", 0.0, 65535.0, plausible=(0.0, 128.0)),
    "saturation": Param("grey levels", 0.0, 65535.0, plausible=(128.0, 65535.0)),
    "gray_min_contrast": Param("grey levels", 0.0, 65535.0, plausible=(0.0, 128.0)),
    "min_intensity": Param("grey levels", 0.0, 65535.0, plausible=(0.0, 200.0)),
    "sigma_px": Param("px", 0.0, 100.0, plausible=(0.5, 20.0), open_lo=True),
    "sigma_mm": Param("mm", 0.0, 1000.0, plausible=(0.01, 20.0), open_lo=True),
    "pixel_mm": Param("mm", 0.0, 1000.0, plausible=(1e-3, 10.0), open_lo=True),
    "mm_per_rad": Param("mm/rad", -1e6, 1e6, plausible=(-1e3, 1e3)),
}

METHODS = ("stereo", "procam", "du-wang", "reference-plane", "procam-calibration", "decode")
KINDS = ("phase-shift", "ftp")
UNWRAPS = ("hierarchical", "heterodyne", "gray", "complementary-gray", "spatial", "none")
IMAGE_ROLES = {
    "stereo": ("left", "right"),
    "procam": ("camera",),
    "du-wang": ("camera",),
    "reference-plane": ("object", "reference"),
    "procam-calibration": (),
    "decode": ("camera",),
}


@dataclass(frozen=True)
class Pattern:
    """What the projector showed, in order: every frequency's shifts, then Gray code."""

    projector_size: tuple[int, int]
    kind: str = "phase-shift"
    steps: int = 4
    counts: tuple[float, ...] = (1.0,)
    direction: str = "vertical"
    origin: float = 0.0
    shift_sign: int = 1
    unwrap: str = "hierarchical"
    gray_bits: int = 0

    @property
    def phase_images(self) -> int:
        return len(self.counts) * (self.steps if self.kind == "phase-shift" else 1)

    @property
    def n_images(self) -> int:
        return self.phase_images + self.gray_bits

    @property
    def extent(self) -> int:
        """Projector pixels along the phase axis."""
        return self.projector_size[0 if self.direction == "vertical" else 1]


@dataclass(frozen=True)
class Manifest:
    path: Path
    method: str
    pattern: Pattern | None
    images: dict[str, list[Path]]
    calibration: Path | None
    keys: dict[str, str]
    min_modulation: float = 5.0
    saturation: float = 255.0
    gray_min_contrast: float = 0.0
    pixel_mm: float = 1.0
    mm_per_rad: float = 1.0
    board: tuple[int, int] = (9, 7)
    square_mm: float = 1.0
    poses: tuple[str, ...] = ()
    extras: dict = field(default_factory=dict)
    min_intensity: float = 0.0
    depth_range: tuple[float, float] | None = None
    bilateral: tuple[float, float] | None = None  # (sigma_px, sigma_mm) when on


def _natural(p: str):
    return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", p)]


def image_list(value, base: Path, where: str) -> list[Path]:
    """A list of file names, or a glob string (sorted naturally: 2.png before 10.png)."""
    if isinstance(value, str):
        files = sorted(globmod.glob(str(base / value)), key=_natural)
        if not files:
            raise ConfigError(f"{where}: glob {value!r} matches no file under {base}")
        return [Path(f) for f in files]
    if isinstance(value, list) and all(isinstance(v, str) for v in value) and value:
        return [base / v for v in value]
    raise ConfigError(f"{where}: expected a glob string or a list of file names, got {value!r}")


def load_manifest(
    path: str | os.PathLike[str], root_dir: str | os.PathLike[str] | None = None
) -> Manifest:
    """Parse and check a scan manifest (unknown keys are errors).

    ``root_dir`` overrides the manifest's ``root`` key (the folder image and calibration paths
    are relative to), e.g. to point a shipped manifest at another copy of the data.
    """
    path = Path(path)
    t = Table.from_file(path)
    method = t.string("method", choices=METHODS)
    root = t.path("root", path.parent)
    if root_dir is not None:
        root = Path(root_dir)
        if not root.is_dir():
            raise ConfigError(f"{path}: root override {root} is not a folder")
    pattern = None
    if t.has("pattern"):
        pattern = _pattern(Table(t.raw("pattern"), f"{path} [pattern]", root))
    elif method != "procam-calibration":
        raise ConfigError(f"{path}: missing required table [pattern]")
    it = Table(t.raw("images", {}), f"{path} [images]", root)
    images = {}
    for role in IMAGE_ROLES[method]:
        images[role] = image_list(it.raw(role), root, f"{path} [images] {role}")
    poses = ()
    if method == "procam-calibration":
        poses = tuple(str(p) for p in _list_of_str(it.raw("poses"), f"{path} [images] poses"))
    it.done()
    calib, keys = None, {}
    board, square = (9, 7), 1.0
    if t.has("calibration"):
        ct = Table(t.raw("calibration"), f"{path} [calibration]", root)
        if method == "procam-calibration":
            board = tuple(int(v) for v in ct.vector("board", 2))
            square = ct.param("square_mm", MANIFEST_PARAMS["square_mm"])
        else:
            calib = ct.path("file", must_exist=False)
        kt = ct.raw("keys", {})
        if not isinstance(kt, dict) or not all(isinstance(v, str) for v in kt.values()):
            raise ConfigError(f'{path} [calibration.keys]: expected role = "key" strings')
        keys = dict(kt)
        _check_roles(keys, method, f"{path} [calibration.keys]")
        ct.done()
    elif method in ("stereo", "procam", "du-wang"):
        raise ConfigError(f"{path}: method {method!r} needs a [calibration] table with file")
    mt = Table(t.raw("mask", {}), f"{path} [mask]", root)
    mp = MANIFEST_PARAMS
    min_mod = mt.param("min_modulation", mp["min_modulation"], 5.0)
    sat = mt.param("saturation", mp["saturation"], 255.0)
    gmc = mt.param("gray_min_contrast", mp["gray_min_contrast"], 0.0)
    min_int = mt.param("min_intensity", mp["min_intensity"], 0.0)
    depth_range = None
    if mt.has("depth_range"):
        depth_range = mt.vector("depth_range", 2)
        if not depth_range[0] < depth_range[1]:
            raise ConfigError(
                f"{mt.where}: key 'depth_range' must be [low, high] mm with low < high, "
                f"got {list(depth_range)}"
            )
    mt.done()
    ft = Table(t.raw("filter", {}), f"{path} [filter]", root)
    bilateral = None
    if ft.boolean("bilateral", False):
        bilateral = (
            ft.param("sigma_px", mp["sigma_px"], 2.0),
            ft.param("sigma_mm", mp["sigma_mm"], 1.0),
        )
    else:
        for k in ("sigma_px", "sigma_mm"):
            if ft.has(k):
                raise ConfigError(f"{ft.where}: key '{k}' needs bilateral = true")
    ft.done()
    ot = Table(t.raw("scale", {}), f"{path} [scale]", root)
    pixel_mm = ot.param("pixel_mm", MANIFEST_PARAMS["pixel_mm"], 1.0)
    mm_per_rad = ot.param("mm_per_rad", MANIFEST_PARAMS["mm_per_rad"], 1.0)
    if mm_per_rad == 0:
        raise ConfigError(f"{ot.where}: key 'mm_per_rad' must be non-zero, got 0")
    ot.done()
    t.raw("name", "")
    t.raw("description", "")
    t.done()
    return Manifest(
        path=path,
        method=method,
        pattern=pattern,
        images=images,
        calibration=calib,
        keys=keys,
        min_modulation=min_mod,
        saturation=sat,
        gray_min_contrast=gmc,
        pixel_mm=pixel_mm,
        mm_per_rad=mm_per_rad,
        board=board,
        square_mm=square,
        poses=tuple(str(root / p) for p in poses),
        min_intensity=min_int,
        depth_range=depth_range,
        bilateral=bilateral,
    )


def _known_roles(method: str) -> tuple[str, ...]:
    from biofoot.scan import calibio
    from biofoot.scan.fpp.calib_height import DU_WANG_KEYS

    return tuple(
        {"stereo": calibio.STEREO_KEYS, "procam": calibio.PROCAM_KEYS, "du-wang": DU_WANG_KEYS}.get(
            method, {}
        ).keys()
    )


def _check_roles(keys: dict, method: str, where: str) -> None:
    """A misspelt role would silently fall back to the default key: refuse it."""
    known = _known_roles(method)
    unknown = sorted(set(keys) - set(known))
    if unknown:
        raise ConfigError(
            f"{where}: unknown role(s) {', '.join(map(repr, unknown))} for method {method!r}; "
            f"known roles: {', '.join(known) or 'none'}"
        )


def _list_of_str(v, where):
    if not isinstance(v, list) or not v or not all(isinstance(s, str) for s in v):
        raise ConfigError(f"{where}: expected a non-empty list of folder names, got {v!r}")
    return v


def _pattern(pt: Table) -> Pattern:
    size = pt.vector("projector_size", 2)
    if min(size) < 2 or any(int(s) != s for s in size):
        raise ConfigError(f"{pt.where}: projector_size must be two integers >= 2, got {size}")
    size = (int(size[0]), int(size[1]))
    kind = pt.string("kind", "phase-shift", choices=KINDS)
    direction = pt.string("direction", "vertical", choices=("vertical", "horizontal"))
    extent = size[0 if direction == "vertical" else 1]
    steps = pt.number(
        "steps",
        4 if kind == "phase-shift" else 1,
        integer=True,
        check=lambda v: v >= 3 or kind == "ftp",
        expect=">= 3",
    )
    if pt.has("counts") == pt.has("periods_px"):
        raise ConfigError(f"{pt.where}: give exactly one of 'counts' or 'periods_px'")
    if pt.has("counts"):
        raw = pt.raw("counts")
        key = "counts"
    else:
        raw = pt.raw("periods_px")
        key = "periods_px"
    if (
        not isinstance(raw, list)
        or not raw
        or not all(isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in raw)
    ):
        raise ConfigError(
            f"{pt.where}: key '{key}' must be a list of positive numbers, got {raw!r}"
        )
    counts = tuple(float(v) for v in raw) if key == "counts" else tuple(extent / v for v in raw)
    if any(b <= a for a, b in itertools.pairwise(counts)):
        raise ConfigError(
            f"{pt.where}: key '{key}' must run coarse to fine (fewest fringes first: counts "
            f"ascending, periods_px descending), got {raw!r}; list the frequencies, and the "
            "images, coarse to fine"
        )
    if pt.has("origin_deg"):
        origin = math.radians(pt.number("origin_deg"))
    else:
        origin = pt.number("origin", 0.0)
    sign = pt.number("shift_sign", 1, integer=True, check=lambda v: v in (1, -1), expect="1 or -1")
    unwrap = pt.string("unwrap", "hierarchical" if len(counts) > 1 else "spatial", choices=UNWRAPS)
    bits = pt.number("gray_bits", 0, integer=True, check=lambda v: 0 <= v <= 16, expect="0..16")
    if unwrap in ("gray", "complementary-gray") and bits == 0:
        raise ConfigError(f"{pt.where}: unwrap = {unwrap!r} needs gray_bits > 0")
    if unwrap in ("gray", "complementary-gray"):
        period_bits = bits - 1 if unwrap == "complementary-gray" else bits
        need = math.ceil(counts[-1] - 1e-9)
        if 2**period_bits < need:
            raise ConfigError(
                f"{pt.where}: gray_bits = {bits} ({period_bits} period bits with unwrap = "
                f"{unwrap!r}) encode {2**period_bits} periods, but the finest frequency has "
                f"{counts[-1]:g} ({key}); need 2**period_bits >= {need}"
            )
    pt.done()
    return Pattern(
        size, kind, int(steps), counts, direction, float(origin), int(sign), unwrap, int(bits)
    )
