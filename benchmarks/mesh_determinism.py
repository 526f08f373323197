"""Same case, same mesh? Run a case several times into fresh folders and hash the meshes.

Usage::

    .venv/bin/python benchmarks/mesh_determinism.py cases/vhf_right.toml --runs 5
    .venv/bin/python benchmarks/mesh_determinism.py cases/vhf_right.toml --runs 2 \\
        --until mesh --reuse out/vhf_right          # the mesh stage only, earlier stages copied

Each run is a fresh ``biofoot run CASE --out out/determinism/<case>_<k>`` in its own
interpreter (``--reuse DIR`` first copies the stage folders before ``mesh`` from DIR, so only
the mesh stage and later ones are computed). Printed per run: exit status, wall time, peak RSS
of the run, the mesh stage's element count and smallest dihedral angle, and a SHA-256 of every
mesh file (``mesh.vtu``, ``mesh.msh``, ``mesh.regions.json``, ``model.json``,
``quality.json``) and, when solved, of ``solve/summary.json`` without its timings. Exit
status 0 when every run passed and all hashes agree.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

MESH_FILES = ("mesh.vtu", "mesh.msh", "mesh.regions.json", "model.json", "quality.json")
#: keys of a summary that change run to run without changing the result
VOLATILE = {"seconds", "timings_s", "times_s", "peak_rss_mb", "time_s", "setup_s", "solve_s"}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _summary_hash(path: Path) -> str | None:
    if not path.is_file():
        return None
    blob = json.dumps(_strip(json.loads(path.read_text())), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", type=Path)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--until", default=None, help="stop each run after this stage")
    ap.add_argument("--reuse", type=Path, default=None, help="copy stages before mesh from here")
    ap.add_argument("--root", type=Path, default=Path("out/determinism"))
    args = ap.parse_args()
    name = tomllib.loads(args.case.read_text())["case"]["name"]
    order = tomllib.loads(args.case.read_text())["case"]["stages"]
    before = order[: order.index("mesh")]
    rows = []
    for k in range(1, args.runs + 1):
        out = args.root / f"{name}_{k}"
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        if args.reuse is not None:
            for s in before:
                shutil.copytree(args.reuse / s, out / s)
        cmd = [sys.executable, "-m", "biofoot.cli.main", "run", str(args.case), "--out", str(out)]
        if args.until:
            cmd += ["--until", args.until]
        t = time.perf_counter()
        with open(out.with_suffix(".log"), "w") as log:
            rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=False).returncode
        wall = time.perf_counter() - t
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        mesh = out / "mesh"
        hashes = {f: _sha(mesh / f) for f in MESH_FILES if (mesh / f).is_file()}
        q = (
            json.loads((mesh / "quality.json").read_text())
            if (mesh / "quality.json").is_file()
            else {}
        )
        row = {
            "run": k,
            "rc": rc,
            "wall_s": round(wall, 1),
            "peak_rss_mb_so_far": round(rss),
            "elements": q.get("elements"),
            "per_region_cartilage": q.get("per_region", {}).get("cartilage"),
            "min_dihedral_deg": q.get("min_dihedral_deg"),
            "repair": q.get("repair"),
            "hashes": hashes,
            "solve_summary": _summary_hash(out / "solve" / "summary.json"),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    ref = rows[0]
    same = all(
        r["hashes"] == ref["hashes"] and r["solve_summary"] == ref["solve_summary"] for r in rows
    )
    ok = all(r["rc"] == 0 for r in rows) and same and bool(ref["hashes"])
    print(
        f"{name}: {sum(r['rc'] == 0 for r in rows)}/{len(rows)} runs passed; "
        f"meshes {'identical' if same else 'DIFFER'}"
        f" (mesh.vtu {ref['hashes'].get('mesh.vtu')}); threads: OMP_NUM_THREADS="
        f"{os.environ.get('OMP_NUM_THREADS', 'unset')}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
