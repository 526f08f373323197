"""Seeded fuzzing of every input kind: success or a clean one-line error, nothing else.

360 mutated inputs in process (40 per kind: a 4-slice DICOM series, a pipeline case, a
material set, an FE case, a scan manifest, a seed file, STL, PLY, VTU) plus a few through the
CLI, which must exit 0 or 1 with one line on stderr and leave an earlier output untouched.
``benchmarks/fuzz.py`` runs thousands more in child processes (crashes counted).
"""

from __future__ import annotations

import collections
import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from biofoot import fuzz

ROOT = Path(__file__).resolve().parents[1]
PER_KIND = 40


def _tree_hash(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(folder).as_posix().encode() + p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return fuzz.make_corpus(tmp_path_factory.mktemp("corpus"))


def test_fuzz_readers_in_process(corpus, tmp_path):
    before = _tree_hash(corpus["dicom"].parent)
    res = fuzz.run_many(dict.fromkeys(fuzz.READERS, PER_KIND), corpus, tmp_path)
    assert len(res) >= 300
    bad = [o for o in res if o.result in ("internal", "hang")]
    assert bad == [], "\n".join(f"{o.id}: {o.result}: {o.message[:300]}" for o in bad[:10])
    counts = collections.Counter((o.id.split("#")[0], o.result) for o in res)
    for kind in fuzz.READERS:  # every kind's mutations reach its checks
        assert counts[(kind, "error")] > 0, kind
    assert _tree_hash(corpus["dicom"].parent) == before  # inputs are never modified


def _cli(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "biofoot.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def test_fuzz_through_the_cli_keeps_earlier_outputs(corpus, tmp_path):
    out = tmp_path / "solve"
    r = _cli(["solve", str(corpus["fe_case"]), "--out", str(out), "-q"])
    assert r.returncode == 0, r.stderr
    earlier = _tree_hash(out)
    runs = 0
    for seed in range(40):  # the first mutated FE cases that are refused
        path, _ = fuzz.prepare("fe_case", seed, corpus, tmp_path / f"m{seed}")
        if fuzz.run_one("fe_case", seed, corpus, tmp_path / "probe").result != "error":
            continue
        r = _cli(["solve", str(path), "--out", str(out), "-q"])
        assert r.returncode == 1, (seed, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "internal error" not in r.stderr
        assert _tree_hash(out) == earlier
        runs += 1
        if runs == 2:
            break
    assert runs == 2
    for kind, argv in [("dicom", ["info"]), ("manifest", ["scan", "fpp"])]:
        for seed in range(40):
            if fuzz.run_one(kind, seed, corpus, tmp_path / "probe").result == "error":
                break
        path, _ = fuzz.prepare(kind, seed, corpus, tmp_path / f"{kind}{seed}")
        r = _cli(
            [*argv, str(path), *(["--out", str(tmp_path / "fpp")] if kind == "manifest" else [])]
        )
        assert r.returncode == 1, (kind, seed, r.stderr)
        assert "internal error" not in r.stderr and r.stderr.strip(), r.stderr
        assert not (tmp_path / "fpp").exists()
