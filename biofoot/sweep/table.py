"""The sweep table (Parquet + CSV through pyarrow) and its plots (outputs against parameters,
a tornado chart of each parameter's effect on each output)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biofoot.io.atomic import atomic_path


def _column(vals: list):
    import pyarrow as pa

    if all(v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in vals):
        return pa.array([None if v is None else float(v) for v in vals], pa.float64())
    return pa.array([None if v is None else str(v) for v in vals], pa.string())


def table(sweep, records: list[dict]):
    """A pyarrow Table: run, status, error, seconds, one column per parameter and output."""
    import pyarrow as pa

    cols = {
        "run": pa.array([r["run"] for r in records], pa.string()),
        "status": pa.array([r["status"] for r in records], pa.string()),
        "error": pa.array([r.get("error") for r in records], pa.string()),
        "seconds": pa.array([float(r.get("seconds", 0.0)) for r in records], pa.float64()),
    }
    for p in sweep.parameters:
        cols[p.name] = _column([r["values"][p.name] for r in records])
    for k in sweep.outputs:
        cols[k] = _column([r.get("outputs", {}).get(k) for r in records])
    return pa.table(cols)


def tornado(x: dict[str, np.ndarray], y: np.ndarray) -> dict[str, tuple[float, float]]:
    """Effect of each parameter on one output: the output's mean at each value of the
    parameter (over the other parameters), lowest and highest of those means.

    Parameters
    ----------
    x : dict
        parameter name -> (n,) values of the ok runs.
    y : (n,) float
        The output of the same runs.
    """
    out = {}
    for name, xv in x.items():
        levels = np.unique(xv)
        if len(levels) > 12:  # continuous (Latin hypercube): quartile bins
            edges = np.quantile(xv, [0, 0.25, 0.5, 0.75, 1.0])
            idx = np.clip(np.searchsorted(edges, xv, side="right") - 1, 0, 3)
            means = [y[idx == k].mean() for k in range(4) if np.any(idx == k)]
        else:
            means = [y[xv == v].mean() for v in levels]
        out[name] = (float(min(means)), float(max(means)))
    return out


def write_outputs(out: Path, sweep, records: list[dict]) -> dict[str, str]:
    """Write ``table.parquet``, ``table.csv``, ``outputs_vs_parameters.png``, ``tornado.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    t = table(sweep, records)
    with atomic_path(out / "table.parquet") as tmp:
        pq.write_table(t, tmp)
    with atomic_path(out / "table.csv") as tmp:
        pcsv.write_csv(t, tmp)
    files = {"parquet": "table.parquet", "csv": "table.csv"}
    ok = [r for r in records if r["status"] == "ok"]
    params = [p for p in sweep.parameters if all(_num(r["values"][p.name]) for r in ok)]
    outs = [k for k in sweep.outputs if ok and all(_num(r["outputs"].get(k)) for r in ok)]
    if not ok or not params or not outs:
        return files
    X = {p.name: np.array([float(r["values"][p.name]) for r in ok]) for p in params}
    Y = {k: np.array([float(r["outputs"][k]) for r in ok]) for k in outs}
    fig, axes = plt.subplots(
        len(outs), len(params), figsize=(3.2 * len(params), 2.6 * len(outs)), squeeze=False
    )
    for i, k in enumerate(outs):
        for j, p in enumerate(params):
            ax = axes[i, j]
            ax.scatter(X[p.name], Y[k], s=14)
            ax.set_xlabel(p.name)
            ax.set_ylabel(k)
    fig.suptitle(f"sweep {sweep.name}: {len(ok)} of {len(records)} runs ok")
    fig.tight_layout()
    with atomic_path(out / "outputs_vs_parameters.png") as tmp:
        fig.savefig(tmp, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)
    fig, axes = plt.subplots(1, len(outs), figsize=(4.2 * len(outs), 0.6 * len(params) + 1.6))
    axes = np.atleast_1d(axes)
    for ax, k in zip(axes, outs, strict=True):
        eff = tornado(X, Y[k])
        names = sorted(eff, key=lambda n: eff[n][1] - eff[n][0])
        ref = float(np.median(Y[k]))
        for row, n in enumerate(names):
            lo, hi = eff[n]
            ax.barh(row, hi - lo, left=lo, color="tab:blue")
        ax.axvline(ref, color="k", lw=0.8)
        ax.set_yticks(range(len(names)), names)
        ax.set_xlabel(f"{k} (mean over the others)")
    fig.suptitle("tornado: range of each output's mean over each parameter's values")
    fig.tight_layout()
    with atomic_path(out / "tornado.png") as tmp:
        fig.savefig(tmp, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)
    files.update(plots="outputs_vs_parameters.png", tornado="tornado.png")
    return files


def _num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
