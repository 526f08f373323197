"""Parameter sweeps of a case on Dask (``biofoot sweep SWEEP.toml``, docs/sweep.md).

:mod:`~biofoot.sweep.spec` reads the sweep file, :mod:`~biofoot.sweep.engine` runs it on a
``dask.distributed`` cluster (one ordinary case folder per run; load-only variations of one
model share one factorisation), :mod:`~biofoot.sweep.table` writes the table and plots.
"""

from biofoot.sweep.engine import run_sweep
from biofoot.sweep.spec import read_sweep

__all__ = ["read_sweep", "run_sweep"]
