"""Run CalculiX (``ccx``) on an exported deck and read its nodal results back.

Used by the validation script ``benchmarks/ccx_compare.py`` and the tests (which skip when
``ccx`` is not installed: Debian/Ubuntu package ``calculix-ccx``).
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from biofoot.errors import BiofootError

log = logging.getLogger(__name__)


class CcxError(BiofootError):
    """CalculiX failed on a deck (the message quotes its last output lines)."""


def ccx_binary() -> str | None:
    """Path of the ``ccx`` executable (``$BIOFOOT_CCX`` or ``ccx`` on PATH), or None."""
    return os.environ.get("BIOFOOT_CCX") or shutil.which("ccx")


def run_ccx(inp: str | os.PathLike[str], n_nodes: int, threads: int = 2) -> dict[str, np.ndarray]:
    """Run ``ccx`` on ``inp`` (in its folder); returns ``displacement`` (n, 3) mm and
    ``stress`` (n, 6) MPa (Voigt xx, yy, zz, yz, xz, xy, ccx's extrapolated nodal average) for
    nodes ``0 .. n_nodes - 1``, ``totals`` (set name -> (3,) N, the printed reaction totals)
    and ``log`` (ccx's output).

    Raises
    ------
    CcxError
        ccx is missing, exits with an error, or writes no results.
    """
    exe = ccx_binary()
    if exe is None:
        raise CcxError("ccx (CalculiX) not found: apt-get install calculix-ccx")
    inp = Path(inp)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), CCX_NPROC_EQUATION_SOLVER=str(threads))
    p = subprocess.run(
        [exe, "-i", inp.stem], cwd=inp.parent, capture_output=True, text=True, env=env
    )
    out = p.stdout + p.stderr
    dat, frd = inp.with_suffix(".dat"), inp.with_suffix(".frd")
    if p.returncode != 0 or "*ERROR" in out or not dat.is_file():
        tail = "\n".join(out.strip().splitlines()[-8:])
        raise CcxError(f"ccx failed on {inp} (exit {p.returncode}):\n{tail}")
    return {
        "displacement": read_dat_displacements(dat, n_nodes),
        "stress": read_frd_stress(frd, n_nodes),
        "totals": read_dat_totals(dat),
        "log": out,
    }


def read_dat_totals(path: Path) -> dict[str, np.ndarray]:
    """Set name -> (3,) of the last ``total force`` block per set of a ``.dat`` file (the
    ``*NODE PRINT, TOTALS=ONLY`` RF output: a contact pair's ground-plate reaction, N)."""
    out = {}
    lines = Path(path).read_text().splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"\s*total force \(fx,fy,fz\) for set (\S+)", line)
        if m:
            vals = next(ln for ln in lines[i + 1 :] if ln.strip()).split()
            out[m.group(1)] = np.array([float(v) for v in vals[:3]])
    return out


def read_dat_displacements(path: Path, n_nodes: int) -> np.ndarray:
    """Displacements (n_nodes, 3) of the last ``*NODE PRINT`` U block of a ``.dat`` file."""
    text = Path(path).read_text()
    blocks = re.split(r"\n\s*displacements \(vx,vy,vz\)[^\n]*\n", text)
    if len(blocks) < 2:
        raise CcxError(f"{path}: no displacement block")
    u = np.full((n_nodes, 3), np.nan)
    for line in blocks[-1].splitlines():
        parts = line.split()
        if len(parts) != 4:
            if parts:
                break
            continue
        i = int(parts[0]) - 1
        if i < n_nodes:
            u[i] = [float(x) for x in parts[1:]]
    if np.isnan(u).any():
        raise CcxError(f"{path}: {int(np.isnan(u[:, 0]).sum())} node(s) without displacement")
    return u


def read_frd_stress(path: Path, n_nodes: int) -> np.ndarray:
    """Nodal stresses (n_nodes, 6) in biofoot's Voigt order from the ``STRESS`` block of a
    CalculiX ``.frd`` result file (ascii; ccx writes xx, yy, zz, xy, yz, zx)."""
    s = np.full((n_nodes, 6), np.nan)
    if not Path(path).is_file():
        return s
    inside = False
    with open(path) as fh:
        for line in fh:
            if line.startswith(" -4  STRESS"):
                inside = True
                continue
            if inside:
                if line.startswith(" -3"):
                    break
                if line.startswith(" -1"):
                    i = int(line[3:13]) - 1
                    vals = [float(line[13 + 12 * k : 25 + 12 * k]) for k in range(6)]
                    if i < n_nodes:
                        xx, yy, zz, xy, yz, zx = vals
                        s[i] = [xx, yy, zz, yz, zx, xy]
    return s
