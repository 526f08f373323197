"""Fuzz every input reader with thousands of seeded mutations (issue 18).

Run: .venv/bin/python benchmarks/fuzz.py [--n 5000] [--chunk 250] [--seed-base 1000]

The inputs (``biofoot.fuzz``: a 4-slice DICOM series, pipeline case, material set, FE case,
scan manifest, seed file, STL, PLY, VTU) are mutated with seeds that the test suite does not
use, spread evenly over the kinds, and read in child processes of ``--chunk`` inputs each, so a
native crash kills one child and is counted (with the chunk) instead of ending the run. Each
input has ``biofoot.fuzz.TIME_LIMIT_S`` seconds (a hang). After the run the corpus is hashed
again ("lost files": an input changed or removed). Prints the counts per kind and outcome, and
every internal error, hang or crash.
"""

from __future__ import annotations

import argparse
import collections
import hashlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, sys
from pathlib import Path
from biofoot import fuzz
corpus = {k: Path(v) for k, v in json.loads(sys.argv[1]).items()}
work = Path(sys.argv[2])
for kind, seed in json.loads(sys.argv[3]):
    o = fuzz.run_one(kind, seed, corpus, work / kind)
    print(json.dumps([o.id, o.result, o.message[:300]]), flush=True)
"""


def _tree_hash(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(folder).as_posix().encode() + p.read_bytes())
    return h.hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5000, help="inputs in all (default 5000)")
    ap.add_argument("--chunk", type=int, default=250, help="inputs per child process")
    ap.add_argument("--seed-base", type=int, default=1000, help="first seed (tests use 0..39)")
    args = ap.parse_args()

    from biofoot import fuzz

    tmp = Path(tempfile.mkdtemp(prefix="biofoot-fuzz-"))
    corpus = fuzz.make_corpus(tmp / "corpus")
    before = _tree_hash(tmp / "corpus")
    kinds = list(fuzz.READERS)
    todo = [(kinds[i % len(kinds)], args.seed_base + i // len(kinds)) for i in range(args.n)]
    counts: collections.Counter = collections.Counter()
    bad: list[str] = []
    t0 = time.perf_counter()
    spec = json.dumps({k: str(v) for k, v in corpus.items()})
    for start in range(0, len(todo), args.chunk):
        chunk = todo[start : start + args.chunk]
        r = subprocess.run(
            [sys.executable, "-c", CHILD, spec, str(tmp / "work"), json.dumps(chunk)],
            capture_output=True,
            text=True,
            timeout=60 + 2 * fuzz.TIME_LIMIT_S * len(chunk),
        )
        lines = [json.loads(x) for x in r.stdout.splitlines() if x.startswith("[")]
        for oid, result, msg in lines:
            counts[(oid.split("#")[0], result)] += 1
            if result in ("internal", "hang"):
                bad.append(f"{oid}: {result}: {msg}")
        if r.returncode != 0:
            kind, seed = chunk[len(lines)] if len(lines) < len(chunk) else chunk[-1]
            counts[(kind, "crash")] += 1
            bad.append(f"{kind}#{seed}: crash (exit {r.returncode}): {r.stderr[-300:]}")
        done = start + len(chunk)
        print(f"{done}/{len(todo)} inputs, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    lost = int(_tree_hash(tmp / "corpus") != before)
    total = collections.Counter()
    for (_, result), n in counts.items():
        total[result] += n
    report = {
        "inputs": sum(counts.values()),
        "seconds": round(time.perf_counter() - t0, 1),
        "outcomes": dict(total),
        "internal_errors": total["internal"],
        "hangs": total["hang"],
        "crashes": total["crash"],
        "lost_files": lost,
        "per_kind": {
            k: {res: n for (kk, res), n in sorted(counts.items()) if kk == k} for k in kinds
        },
    }
    print(json.dumps(report, indent=1))
    for line in bad:
        print(line)
    return 1 if bad or lost else 0


if __name__ == "__main__":
    sys.exit(main())
