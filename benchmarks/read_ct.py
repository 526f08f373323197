"""Read time and peak memory of `read_ct` on the VHF feet series (target <= 3 s).

Run: .venv/bin/python benchmarks/read_ct.py [CT_DIR] [--repeat N]
Each repeat runs in a fresh process so the page cache is warm but Python state is not.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

DEFAULT = Path(__file__).resolve().parents[2] / "shared" / "data" / "ct" / "vhf-feet"

CHILD = r"""
import json, resource, sys, time
import numpy as np, pydicom  # imports are not part of the read time
from biofoot.imaging import read_ct
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
vol = read_ct(sys.argv[1])
dt = time.perf_counter() - t
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"seconds": dt, "peak_rss_mb": rss / 1024, "rss_before_mb": rss0 / 1024,
                  "shape": list(vol.shape), "mb_volume": vol.hu.nbytes / 2**20}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("ct_dir", nargs="?", default=str(DEFAULT))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    runs = []
    for _ in range(args.repeat):
        out = subprocess.run(
            [sys.executable, "-c", CHILD, args.ct_dir], capture_output=True, text=True, check=True
        )
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    best = min(r["seconds"] for r in runs)
    print(f"read_ct {args.ct_dir}")
    print(f"  shape {runs[0]['shape']}, volume array {runs[0]['mb_volume']:.0f} MB")
    for i, r in enumerate(runs, 1):
        print(
            f"  run {i}: {r['seconds']:.2f} s, peak RSS {r['peak_rss_mb']:.0f} MB "
            f"(after imports {r['rss_before_mb']:.0f} MB)"
        )
    print(f"  best {best:.2f} s (target <= 3 s): {'OK' if best <= 3 else 'SLOW'}")


if __name__ == "__main__":
    main()
