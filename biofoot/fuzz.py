"""Seeded fuzzing of biofoot's input readers (the test suite and ``benchmarks/fuzz.py``).

:func:`make_corpus` writes one small valid input of every kind biofoot reads (a 4-slice DICOM
series, a pipeline case, a material set, an FE case, a scan manifest, a seed file, STL, PLY and
VTU meshes); :func:`mutations` derives seeded variants of them (byte flips, truncation,
inserted bytes, deleted keys or DICOM tags, swapped value types, extreme and non-finite
numbers); :func:`run_one` feeds one variant to the library entry point that reads it and
classifies the outcome:

``ok``
    read (a mutation may leave the file valid);
``error``
    refused with a :class:`~biofoot.errors.BiofootError` whose message is one line;
``internal``
    any other exception, or a message over several lines;
``hang``
    no answer within the time limit.

Every mutation is a pure function of ``(kind, seed)``, so a failure is reproduced by its id.
"""

from __future__ import annotations

import contextlib
import re
import shutil
import signal
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import BiofootError

#: Values that replace a number in a text file or a DICOM tag (extreme, non-finite, wrong type).
BAD_NUMBERS = (
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e30",
    "0",
    "-1",
    "999999999",
    "1e-300",
    '"x"',
    "[]",
    "true",
    "{}",
)
#: Strings that replace a DICOM value (malformed decimal strings, empty, huge).
BAD_DICOM = ("nan", "inf", "-inf", "1e30", "0", "-1", "0\xdb0", "", "abc", "1\\2\\3\\4\\5\\6\\7")
#: DICOM keywords the CT reader uses (tags deleted or corrupted by the mutations).
DICOM_TAGS = (
    "ImagePositionPatient",
    "ImageOrientationPatient",
    "PixelSpacing",
    "SliceThickness",
    "RescaleSlope",
    "RescaleIntercept",
    "Rows",
    "Columns",
    "BitsAllocated",
    "BitsStored",
    "PixelRepresentation",
    "PhotometricInterpretation",
    "SamplesPerPixel",
    "Modality",
    "SeriesInstanceUID",
    "SeriesNumber",
    "PixelData",
)
#: Seconds one input may take before it counts as a hang.
TIME_LIMIT_S = 20.0

_NUM = re.compile(rb"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?")
_KEYLINE = re.compile(rb"^\s*[A-Za-z_][\w.-]*\s*=.*$", re.M)


@dataclass(frozen=True)
class Outcome:
    """One fuzzed input: its id, the class of its outcome and the message."""

    id: str
    result: str
    message: str = ""


# --- the corpus ---------------------------------------------------------------------------

_CASE = """[case]
name = "fz"
stages = ["ct", "read", "segment", "rebuild", "mesh", "solve", "report"]
[stages.ct]
source = "phantom"
seed = 1
spacing = 1.0
side = "right"
[stages.segment]
method = "truth"
skin_faces = 4000
[stages.rebuild]
method = "raw"
spacing = 1.0
[stages.mesh]
preset = "tiny"
insole_thickness = 8.0
contact_depth = 1.5
tilt_deg = 0.0
[stages.solve]
materials = "materials.toml"
ground_reaction_N = 350.0
achilles_fraction = 0.5
insole = "insole_soft"
fascia = true
"""

_MATERIALS = """[materials.bone]
E = 7300.0
nu = 0.3
density = 1500.0
[materials.soft_tissue]
E = 0.45
nu = 0.45
[materials.insole_soft]
E = 0.3
nu = 0.3
"""

_FE_CASE = """[case]
name = "fzblock"
[mesh.box]
lengths = [10.0, 10.0, 10.0]
divisions = [2, 2, 2]
origin = [0.0, 0.0, 0.0]
[materials]
set = "materials.toml"
[regions]
matrix = "soft_tissue"
[sets.bottom]
kind = "plane"
point = [0.0, 0.0, 0.0]
normal = [0.0, 0.0, 1.0]
[sets.top]
kind = "plane"
point = [0.0, 0.0, 10.0]
normal = [0.0, 0.0, 1.0]
[[bc]]
set = "bottom"
fix = "all"
[[load]]
kind = "pressure"
set = "top"
pressure = 0.01
[solver]
name = "direct"
"""

_MANIFEST = """name = "fz"
method = "reference-plane"
[pattern]
projector_size = [64, 32]
kind = "phase-shift"
steps = 4
counts = [1, 4]
direction = "vertical"
unwrap = "hierarchical"
[images]
object = "img/*.png"
reference = "img/*.png"
[mask]
min_modulation = 5.0
[scale]
pixel_mm = 0.5
mm_per_rad = 1.0
"""

_SEEDS = """side = "right"
radius_mm = 2.0
[points]
talus = [1.0, 2.0, 3.0]
calcaneus = [4.0, 5.0, 6.0]
"""


def make_corpus(folder: str | Path) -> dict[str, Path]:
    """Write one small valid input of every kind into ``folder``; kind -> path."""
    import meshio
    import trimesh

    from biofoot.imaging.dicom import write_ct
    from biofoot.imaging.volume import Volume

    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    hu = rng.integers(-1000, 1500, size=(4, 8, 8)).astype(np.int16)
    affine = np.array([[0, 0, 0.8, 0], [0, 0.8, 0, 0], [1.5, 0, 0, 0], [0, 0, 0, 1.0]])
    write_ct(Volume(hu=hu, spacing=(1.5, 0.8, 0.8), affine=affine), root / "dicom", uid_seed="fz")
    (root / "materials.toml").write_text(_MATERIALS)
    (root / "case.toml").write_text(_CASE)
    (root / "fe_case.toml").write_text(_FE_CASE)
    (root / "manifest.toml").write_text(_MANIFEST)
    (root / "seeds.toml").write_text(_SEEDS)
    (root / "sweep.toml").write_text(_SWEEP.replace("case.toml", str(root / "case.toml")))
    from biofoot.fit.comfort import DEFAULT_TOML as comfort_toml

    (root / "comfort.toml").write_text(Path(comfort_toml).read_text(encoding="utf-8"))
    img = root / "img"
    img.mkdir(exist_ok=True)
    import cv2

    for k in range(8):
        cv2.imwrite(str(img / f"{k}.png"), np.full((16, 24), 30 * k, np.uint8))
    seg = root / "seg"
    seg.mkdir(exist_ok=True)
    trimesh.creation.box((30.0, 20.0, 10.0)).export(seg / "talus.stl")
    trimesh.creation.icosphere(2, 60.0).export(seg / "skin.stl")
    trimesh.creation.icosphere(1, 20.0).export(root / "bone.ply")
    pts = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [10, 10, 10]], float)
    cells = [("tetra", np.array([[0, 1, 2, 3], [1, 2, 3, 4]]))]
    meshio.write(root / "mesh.vtu", meshio.Mesh(pts, cells, cell_data={"region": [[1, 2]]}))
    return {
        "dicom": root / "dicom",
        "case": root / "case.toml",
        "material": root / "materials.toml",
        "fe_case": root / "fe_case.toml",
        "manifest": root / "manifest.toml",
        "seeds": root / "seeds.toml",
        "sweep": root / "sweep.toml",
        "comfort": root / "comfort.toml",
        "stl": seg,
        "ply": root / "bone.ply",
        "vtu": root / "mesh.vtu",
    }


#: A 2 x 2 sweep of the corpus's pipeline case (read only: nothing is run).
_SWEEP = """[sweep]
name = "fz_sweep"
case = "case.toml"
design = "grid"

[[parameter]]
name = "soft_tissue_E_MPa"
target = "materials.soft_tissue.E"
values = [0.3, 0.45]

[[parameter]]
name = "load_N"
target = "stages.solve.ground_reaction_N"
values = [300.0, 350.0]

[outputs]
peak_pressure_kPa = "solve.pressure.peak_pressure_kPa"
"""


# --- mutations ----------------------------------------------------------------------------


def mutate_bytes(data: bytes, rng: np.random.Generator, text: bool) -> tuple[bytes, str]:
    """One seeded mutation of a file's bytes; returns (new bytes, what was done)."""
    ops = ["flip", "truncate", "insert"]
    if text:
        ops += ["delete_key", "swap_type", "extreme", "extreme", "swap_type"]
    op = ops[int(rng.integers(len(ops)))]
    b = bytearray(data)
    n = max(len(b), 1)
    if op == "flip":
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(n))
            if i < len(b):
                b[i] ^= 1 << int(rng.integers(8))
        return bytes(b), op
    if op == "truncate":
        return bytes(b[: int(rng.integers(0, n))]), op
    if op == "insert":
        i = int(rng.integers(n + 1))
        junk = rng.integers(0, 256, size=int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
        return bytes(b[:i]) + junk + bytes(b[i:]), op
    if op == "delete_key":
        lines = list(_KEYLINE.finditer(data))
        if not lines:
            return data, op
        m = lines[int(rng.integers(len(lines)))]
        return data[: m.start()] + data[m.end() :], op
    nums = list(_NUM.finditer(data))
    if not nums:
        return data, op
    m = nums[int(rng.integers(len(nums)))]
    if op == "extreme":
        new = BAD_NUMBERS[int(rng.integers(10))].encode()
    else:
        new = BAD_NUMBERS[int(rng.integers(len(BAD_NUMBERS)))].encode()
    return data[: m.start()] + new + data[m.end() :], op


def mutate_dicom(path: Path, rng: np.random.Generator) -> str:
    """Corrupt one DICOM file in place: a tag deleted or set to a bad value, or raw bytes."""
    import pydicom

    op = ["delete_tag", "bad_value", "bad_value", "bytes"][int(rng.integers(4))]
    if op == "bytes":
        data, what = mutate_bytes(path.read_bytes(), rng, text=False)
        path.write_bytes(data)
        return f"bytes:{what}"
    ds = pydicom.dcmread(path)
    name = DICOM_TAGS[int(rng.integers(len(DICOM_TAGS)))]
    if op == "delete_tag":
        if name in ds:
            delattr(ds, name)
    else:
        from pydicom.datadict import dictionary_VR, tag_for_keyword
        from pydicom.dataelem import RawDataElement

        tag = tag_for_keyword(name)
        bad = BAD_DICOM[int(rng.integers(len(BAD_DICOM)))]
        vr = dictionary_VR(tag)
        if name == "Modality":
            bad = ("MR", "", "OT", "ct")[int(rng.integers(4))]
        elif name == "PhotometricInterpretation":
            bad = ("RGB", "PALETTE COLOR", "", "YBR_FULL")[int(rng.integers(4))]
        if vr in ("US", "UL", "SS", "SL"):
            v = int(rng.choice([0, 1, 3, 7, 64, 65535]))
            ds[tag].value = v
        elif name == "PixelData":
            ds.PixelData = ds.PixelData[: int(rng.integers(len(ds.PixelData)))]
        else:
            raw = bad.encode("latin-1")
            raw += b" " * (len(raw) % 2)
            ds[tag] = RawDataElement(tag, vr, len(raw), raw, 0, False, True)
    try:
        ds.save_as(path, enforce_file_format=False)
    except Exception:  # pydicom refused to write the bad value: write raw bytes instead
        data, what = mutate_bytes(path.read_bytes(), rng, text=False)
        path.write_bytes(data)
        return f"{op}:{name}:unwritable->{what}"
    return f"{op}:{name}"


# --- entry points -------------------------------------------------------------------------


def _read_dicom(p: Path) -> None:
    from biofoot.imaging.dicom import read_ct

    read_ct(p)


def _read_case(p: Path) -> None:
    from biofoot.pipeline.runner import load_case

    load_case(p)


def _read_material(p: Path) -> None:
    from biofoot.fem.materials import load_material_set

    load_material_set(p)


def _read_fe_case(p: Path) -> None:
    from biofoot.fem.case import build_model, read_case

    build_model(read_case(p))


def _read_manifest(p: Path) -> None:
    from biofoot.scan.manifest import load_manifest

    load_manifest(p)


def _read_seeds(p: Path) -> None:
    from biofoot.imaging.segment.seeds import read_seeds

    read_seeds(p)


def _read_sweep(p: Path) -> None:
    from biofoot.sweep import read_sweep

    read_sweep(p)


def _read_comfort(p: Path) -> None:
    from biofoot.fit.comfort import load_params

    load_params(p)


def _read_stl(p: Path) -> None:
    from biofoot.model.surfaces import read_surfaces

    read_surfaces(p)


def _read_ply(p: Path) -> None:
    from biofoot.geometry.checks import checked_mesh, load_surface

    checked_mesh(load_surface(p), name="bone", repair=False, intersections=False)


def _read_vtu(p: Path) -> None:
    from biofoot.fem.mesh import load_mesh

    load_mesh(p)


#: Kind -> (reader, file inside the corpus entry to mutate or None for the entry itself).
READERS: dict[str, tuple[Callable[[Path], None], str | None]] = {
    "dicom": (_read_dicom, None),
    "case": (_read_case, None),
    "material": (_read_material, None),
    "fe_case": (_read_fe_case, None),
    "manifest": (_read_manifest, None),
    "seeds": (_read_seeds, None),
    "sweep": (_read_sweep, None),
    "comfort": (_read_comfort, None),
    "stl": (_read_stl, "talus.stl"),
    "ply": (_read_ply, None),
    "vtu": (_read_vtu, None),
}
TEXT_KINDS = ("case", "material", "fe_case", "manifest", "seeds", "sweep", "comfort")


@contextlib.contextmanager
def _time_limit(seconds: float) -> Iterator[None]:
    def _alarm(signum, frame):
        raise TimeoutError(f"no answer within {seconds:g} s")

    if not hasattr(signal, "setitimer"):
        yield
        return
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def prepare(kind: str, seed: int, corpus: dict[str, Path], work: Path) -> tuple[Path, str]:
    """Copy the corpus entry of ``kind`` into ``work`` and mutate it; returns (path, what)."""
    src = corpus[kind]
    rng = np.random.default_rng([seed, sum(kind.encode())])
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    # the files a text input refers to (material set, images) sit next to it
    for sib in ("materials.toml", "img"):
        s = src.parent / sib
        if s.exists() and kind in TEXT_KINDS:
            (shutil.copytree if s.is_dir() else shutil.copyfile)(s, work / sib)
    if src.is_dir():
        target = work / src.name
        shutil.copytree(src, target)
        if kind == "dicom":
            files = sorted(target.iterdir())
            return target, mutate_dicom(files[int(rng.integers(len(files)))], rng)
        f = target / READERS[kind][1]
        data, what = mutate_bytes(f.read_bytes(), rng, text=False)
        f.write_bytes(data)
        return target, what
    target = work / src.name
    data, what = mutate_bytes(src.read_bytes(), rng, text=kind in TEXT_KINDS)
    target.write_bytes(data)
    return target, what


def run_one(kind: str, seed: int, corpus: dict[str, Path], work: Path) -> Outcome:
    """Mutate the ``kind`` input with ``seed``, read it and classify the outcome."""
    path, what = prepare(kind, seed, corpus, work)
    oid = f"{kind}#{seed} ({what})"
    reader = READERS[kind][0]
    try:
        with _time_limit(TIME_LIMIT_S), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader(path)
    except TimeoutError as exc:
        return Outcome(oid, "hang", str(exc))
    except BiofootError as exc:
        msg = str(exc)
        return Outcome(oid, "error" if "\n" not in msg and msg else "internal", msg)
    except (Exception, SystemExit) as exc:
        return Outcome(oid, "internal", f"{type(exc).__name__}: {exc}")
    return Outcome(oid, "ok")


def run_many(kinds: dict[str, int], corpus: dict[str, Path], work: Path, start: int = 0):
    """Run ``kinds[kind]`` seeded inputs of every kind (seeds from ``start``); list of Outcome."""
    out = []
    for kind, n in kinds.items():
        for seed in range(start, start + n):
            out.append(run_one(kind, seed, corpus, work / kind))
    return out
