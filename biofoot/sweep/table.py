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


#: Unit suffixes recognised at the end of a column or target name (``peak_pressure_kPa``).
UNIT_SUFFIXES = ("mm", "mm2", "mm3", "MPa", "kPa", "Pa", "N", "Nmm", "s", "deg", "pct", "J", "mJ")
#: Units of material keys (``materials.<material>.<key>``), as in the materials file.
MATERIAL_UNITS = {"E": "MPa", "nu": "1", "mu": "MPa", "kappa": "MPa", "C10": "MPa", "D1": "1/MPa"}


def axis_label(name: str, target: str = "") -> str:
    """``name (unit)`` for a table column: the unit from the name's or the target's suffix
    (``_mm``, ``_kPa``...), a material key's unit, or ``unit as in the case`` when neither says.

    Parameters
    ----------
    name : str
        Column name (``insole_E_MPa``, ``peak_pressure_kPa``).
    target : str
        The parameter's target or the output's summary path.
    """
    for word in (name, str(target).split(".")[-1]):
        suffix = word.rsplit("_", 1)[-1] if "_" in word else ""
        if suffix in UNIT_SUFFIXES:
            return f"{name} ({suffix})"
    parts = str(target).split(".")
    if parts[0] == "materials" and parts[-1] in MATERIAL_UNITS:
        return f"{name} ({MATERIAL_UNITS[parts[-1]]})"
    return f"{name} (unit as in the case)"


def _ok_columns(sweep, records: list[dict]):
    ok = [r for r in records if r["status"] == "ok"]
    params = [p for p in sweep.parameters if all(_num(r["values"][p.name]) for r in ok)]
    outs = [k for k in sweep.outputs if ok and all(_num(r["outputs"].get(k)) for r in ok)]
    if not ok or not params or not outs:
        return ok, {}, {}, {}
    X = {p.name: np.array([float(r["values"][p.name]) for r in ok]) for p in params}
    Y = {k: np.array([float(r["outputs"][k]) for r in ok]) for k in outs}
    targets = {p.name: p.target for p in params}
    return ok, X, Y, targets


def outputs_figure(sweep, records: list[dict]):
    """Each output against each parameter (ok runs); ``None`` when there is nothing numeric
    to plot.

    Parameters
    ----------
    sweep : biofoot.sweep.spec.Sweep
    records : list of dict
        One per run: ``status``, ``values`` (parameter -> value), ``outputs`` (name -> value).
    """
    from biofoot.viz import rules

    ok, X, Y, targets = _ok_columns(sweep, records)
    if not X:
        return None
    fig, axes = rules.new_figure(
        3.2 * len(X), 2.6 * len(Y) + 0.4, nrows=len(Y), ncols=len(X), squeeze=False
    )
    for i, k in enumerate(Y):
        for j, p in enumerate(X):
            ax = axes[i, j]
            ax.scatter(X[p], Y[k], s=14)
            ax.set_xlabel(axis_label(p, targets[p]))
            ax.set_ylabel(axis_label(k, sweep.outputs.get(k, "")))
    fig.suptitle(f"sweep {sweep.name}: {len(ok)} of {len(records)} runs ok")
    return fig


def tornado_figure(sweep, records: list[dict]):
    """Tornado chart per output: the range of the output's mean over each parameter's
    values (:func:`tornado`), the median of the output marked; ``None`` when there is nothing
    numeric to plot."""
    from biofoot.viz import rules

    _, X, Y, _ = _ok_columns(sweep, records)
    if not X:
        return None
    fig, axes = rules.new_figure(4.2 * len(Y) + 1.0, 0.6 * len(X) + 1.8, ncols=len(Y))
    axes = np.atleast_1d(axes)
    for ax, k in zip(axes, Y, strict=True):
        eff = tornado(X, Y[k])
        names = sorted(eff, key=lambda n: eff[n][1] - eff[n][0])
        for row, n in enumerate(names):
            lo, hi = eff[n]
            ax.barh(row, hi - lo, left=lo, color="tab:blue")
        ax.axvline(float(np.median(Y[k])), color="k", lw=0.8)
        ax.set_yticks(range(len(names)), names)
        ax.set_xlabel(axis_label(k, sweep.outputs.get(k, "")) + "\nmean over the others")
    fig.suptitle("tornado: range of each output's mean\nover each parameter's values; line: median")
    return fig


def write_outputs(out: Path, sweep, records: list[dict]) -> dict[str, str]:
    """Write ``table.parquet``, ``table.csv``, ``outputs_vs_parameters.png``, ``tornado.png``."""
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from biofoot.viz import rules

    t = table(sweep, records)
    with atomic_path(out / "table.parquet") as tmp:
        pq.write_table(t, tmp)
    with atomic_path(out / "table.csv") as tmp:
        pcsv.write_csv(t, tmp)
    files = {"parquet": "table.parquet", "csv": "table.csv"}
    fig = outputs_figure(sweep, records)
    if fig is None:
        return files
    rules.save(fig, out / "outputs_vs_parameters.png", dpi=90)
    rules.save(tornado_figure(sweep, records), out / "tornado.png", dpi=90)
    files.update(plots="outputs_vs_parameters.png", tornado="tornado.png")
    return files


def _num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)
