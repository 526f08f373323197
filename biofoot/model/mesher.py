"""Gmsh in a child process, with fixed seeds and one thread: same surfaces, same tets.

The 3-D mesh of the foot is made by Gmsh (Delaunay + Netgen optimisation) in a child Python
process. Two reasons:

- **a native crash is contained**: Gmsh is C++; a segmentation fault in it (an insole of
  1e9 mm made one) would kill the whole ``biofoot run``. In the child it becomes a
  :class:`MesherCrash` naming what was being meshed and the signal, and earlier stage outputs
  are untouched (the stage's temporary folder is discarded by the runner);
- **determinism**: each mesh starts from a fresh Gmsh (no state left by an earlier mesh in the
  same process), with every option that steers randomness or threading pinned
  (:data:`DETERMINISTIC_OPTIONS`), and numpy/BLAS held to one thread in the child.

A Gmsh error quoting ``surface 8`` or ``volume 1003`` is rewritten with the name of that
surface or volume (``surface 8 (bone 'talus')``).
"""

from __future__ import annotations

import logging
import os
import pickle
import re
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biofoot.errors import BiofootError, InputError

log = logging.getLogger(__name__)

#: Gmsh options fixed for every foot mesh: one thread everywhere, the random seed and the
#: perturbation factors at their documented defaults (stated so a Gmsh release that changes a
#: default cannot change our meshes), 3-D Delaunay with Netgen optimisation.
DETERMINISTIC_OPTIONS = {
    "General.Terminal": 0,
    "General.NumThreads": 1,
    "Mesh.MaxNumThreads1D": 1,
    "Mesh.MaxNumThreads2D": 1,
    "Mesh.MaxNumThreads3D": 1,
    "Mesh.RandomSeed": 1,
    "Mesh.RandomFactor": 1e-9,
    "Mesh.RandomFactor3D": 1e-12,
    "Mesh.Algorithm3D": 1,
    "Mesh.Optimize": 1,
    "Mesh.OptimizeNetgen": 1,
    "Mesh.OptimizeThreshold": 0.3,
}

#: Environment of the child: numerical libraries on one thread (results must not depend on
#: the number of cores).
ONE_THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


class MesherCrash(BiofootError):
    """The native mesher died (signal or abnormal exit); the message names what it meshed."""


@dataclass(frozen=True)
class GmshJob:
    """Everything the child needs to mesh the foot (plain arrays, picklable).

    Attributes
    ----------
    vertices : (n, 3) float
        All surface vertices, mm.
    surfaces : list of (str, (k, 3) int)
        Discrete surface label and its triangles into ``vertices``; tag = position + 1.
    volumes : list of (int, list of list of int, str)
        Volume tag, its surface loops (lists of surface tags; the first loop is the outer
        one) and its label.
    max_size : float
        Largest tet edge, mm.
    what : str
        What is meshed, for messages ("the foot", "the VHF right foot").
    """

    vertices: np.ndarray
    surfaces: list
    volumes: list
    max_size: float
    what: str = "the foot"


def mesh_in_child(job: GmshJob) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh ``job`` with Gmsh in a child process (``python -m biofoot.model.mesher``).

    The job travels as a pickle in a temporary folder and the mesh comes back as ``.npy``
    files; the child is a fresh interpreter (not a fork: no state, threads or locks of the
    parent, and no re-import of the caller's ``__main__``).

    Returns
    -------
    nodes : (n, 3) float
        mm, only the nodes used by tets.
    tets : (m, 4) int
        Linear tets (Gmsh orientation).
    volume : (m,) int
        Volume tag of each tet.

    Raises
    ------
    MesherCrash
        The child died without an answer (e.g. signal 11 inside Gmsh).
    InputError
        Gmsh reported an error; the message names the surface or volume it means.
    """
    with tempfile.TemporaryDirectory(prefix="biofoot-gmsh-") as tmp:
        tmp = Path(tmp)
        with open(tmp / "job.pkl", "wb") as fh:
            pickle.dump(job, fh, protocol=pickle.HIGHEST_PROTOCOL)
        env = {**os.environ, **ONE_THREAD_ENV, RELAY_ENV: "1"}
        with open(tmp / "stderr.txt", "wb+") as errf:
            proc = subprocess.Popen(
                [sys.executable, "-m", "biofoot.model.mesher", str(tmp)],
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=errf,
            )
            with proc.stdout:
                for raw in proc.stdout:  # Gmsh's terminal lines, relayed as they come
                    _relay(raw.decode(errors="replace").rstrip())
            proc.wait()
        stderr = (tmp / "stderr.txt").read_bytes()
        err = tmp / "error.txt"
        if err.is_file():
            raise InputError(
                f"Gmsh failed to mesh {job.what} ({name_entities(err.read_text(), job)}); "
                "surfaces probably intersect or a bone pokes out of the skin"
            )
        if proc.returncode != 0 or not (tmp / "done").is_file():
            tail = stderr.decode(errors="replace").strip().splitlines()[-1:]
            detail = f"; its last words: {tail[0][:200]}" if tail else ""
            raise MesherCrash(
                f"the mesher crashed on {job.what}: Gmsh {_death(proc.returncode)}{detail}"
            )
        return tuple(np.load(tmp / f"{k}.npy") for k in ("nodes", "tets", "volume"))


#: Set in the child's environment: Gmsh prints its progress to stdout for the parent to relay.
RELAY_ENV = "BIOFOOT_GMSH_RELAY"
#: Gmsh lines logged at INFO (the progress of the 3-D mesh); the rest go to DEBUG.
PROGRESS_WORDS = ("Meshing 3D", "Optimizing", "Done meshing", "Done optimizing", "tetrahedra")


def _relay(line: str) -> None:
    if not line:
        return
    text = line.split(":", 1)[1].strip() if line.startswith(("Info", "Warning")) else line
    level = logging.INFO if any(w in line for w in PROGRESS_WORDS) else logging.DEBUG
    log.log(level, "gmsh: %s", text)


def _death(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by signal {-code} ({signal.Signals(-code).name})"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code} without a result"


def name_entities(message: str, job: GmshJob) -> str:
    """Gmsh's ``surface 8`` / ``volume 1003`` in ``message`` followed by their labels."""
    surf = {k: label for k, (label, _) in enumerate(job.surfaces, start=1)}
    vol = {tag: label for tag, _, label in job.volumes}

    def sub(m: re.Match) -> str:
        kind, tag = m.group(1), int(m.group(2))
        label = (surf if kind.lower() == "surface" else vol).get(tag)
        return m.group(0) if label is None else f"{m.group(0)} ({label})"

    return re.sub(r"\b(surface|volume)\s+(\d+)", sub, str(message), flags=re.IGNORECASE)


def _child_main(folder: str) -> int:
    """Child process body: mesh ``folder/job.pkl``; write the arrays, or ``error.txt``."""
    tmp = Path(folder)
    with open(tmp / "job.pkl", "rb") as fh:
        job = pickle.load(fh)
    try:
        arrays = run_gmsh(job)
    except Exception as exc:  # Gmsh raises plain Exception; its text goes to the parent
        (tmp / "error.txt").write_text(str(exc))
        return 0
    for k, a in zip(("nodes", "tets", "volume"), arrays, strict=True):
        np.save(tmp / f"{k}.npy", a)
    (tmp / "done").write_text("ok")
    return 0


def run_gmsh(job: GmshJob) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh ``job`` with Gmsh in this process (see :func:`mesh_in_child`)."""
    import gmsh

    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        for k, v in DETERMINISTIC_OPTIONS.items():
            gmsh.option.setNumber(k, v)
        gmsh.model.add("foot")
        V = np.asarray(job.vertices, float)
        used = np.zeros(len(V), bool)
        for k, (_, f) in enumerate(job.surfaces, start=1):
            gmsh.model.addDiscreteEntity(2, k)
            new = np.unique(f)
            new = new[~used[new]]
            used[new] = True
            if len(new):
                gmsh.model.mesh.addNodes(2, k, (new + 1).tolist(), V[new].ravel().tolist())
            gmsh.model.mesh.addElementsByType(k, 2, [], (np.asarray(f) + 1).ravel().tolist())
        geo = gmsh.model.geo
        for tag, loops, _ in job.volumes:
            geo.addVolume([geo.addSurfaceLoop(list(loop)) for loop in loops], tag)
        geo.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", job.max_size)
        if os.environ.get(RELAY_ENV):  # progress lines on stdout (no effect on the mesh)
            gmsh.option.setNumber("General.Terminal", 1)
        gmsh.model.mesh.generate(3)
        return _collect(gmsh)
    finally:
        gmsh.finalize()


def _collect(gmsh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes (n, 3), linear tets (m, 4) and volume tags (m,) from the Gmsh model."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    pts = np.asarray(coords).reshape(-1, 3)
    pos = np.zeros(int(np.max(tags)) + 1, np.int64)
    pos[np.asarray(tags, np.int64)] = np.arange(len(tags))
    elems, vols = [], []
    for _, vtag in sorted(gmsh.model.getEntities(3)):
        types, _, conn = gmsh.model.mesh.getElements(3, vtag)
        for t, c in zip(types, conn, strict=True):
            if t == 4:  # 4-node tetrahedron
                e = pos[np.asarray(c, np.int64).reshape(-1, 4)]
                elems.append(e)
                vols.append(np.full(len(e), vtag, np.int64))
    if not elems:
        return pts[:0], np.zeros((0, 4), np.int64), np.zeros(0, np.int64)
    elem = np.vstack(elems)
    used = np.unique(elem)
    remap = -np.ones(len(pts), np.int64)
    remap[used] = np.arange(len(used))
    return pts[used], remap[elem], np.concatenate(vols)


if __name__ == "__main__":  # the child: python -m biofoot.model.mesher FOLDER
    sys.exit(_child_main(sys.argv[1]))
