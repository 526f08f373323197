"""``report.html``: the pictures, the numbers and the case inputs of one solved foot case.

The page reads top to bottom as a researcher checks a case: notes (fallbacks used), the
pictures, then tables with human names and units (:func:`human`), then the input files. It is
self-contained (pictures referenced by file name next to it) and has no scripts.
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass
from pathlib import Path

from biofoot.io.atomic import write_text

_CSS = (
    "body{font-family:sans-serif;max-width:1150px;margin:1em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
    "text-align:left;vertical-align:top}th{background:#f0f0f0}td.num{text-align:right;"
    "font-variant-numeric:tabular-nums}img{max-width:100%;height:auto;border:1px solid #ddd}"
    ".pics{display:grid;grid-template-columns:1fr 1fr;gap:10px}.pics figure:first-child"
    "{grid-column:1/3}figure{margin:0}figcaption{font-size:90%;color:#444}"
    "pre{background:#f6f6f6;padding:8px;overflow-x:auto;font-size:12px}"
    ".notes li{color:#8a4b00}"
)

#: key suffix -> unit (longest first where they overlap)
_UNITS = (
    ("_kPa", "kPa"),
    ("_MPa", "MPa"),
    ("_mm3", "mm³"),
    ("_mm2", "mm²"),
    ("_Nmm", "N mm"),
    ("_mm", "mm"),
    ("_N", "N"),
    ("_deg", "°"),
    ("_pct", "%"),
    ("_mb", "MB"),
    ("_s", "s"),
)
#: keys whose generated names would read badly
_NAMES = {
    "dofs": "degrees of freedom",
    "force_balance_rel_error": "force balance error (relative)",
    "mt1_head_displacement_mm": "1st metatarsal head displacement",
    "mt1_head_displacement_magnitude_mm": "1st metatarsal head displacement, magnitude",
    "subtalar_normal": "subtalar joint normal (unit vector)",
    "leg_support": "leg held by a soft support",
    "peak_rss_mb": "peak memory",
    "footprint_area_mm2": "footprint area",
    "min_dihedral_deg": "smallest dihedral angle",
    "scaled_jacobian_min": "smallest scaled Jacobian",
}


def human(key: str) -> tuple[str, str]:
    """Human name and unit of a snake_case key with a unit suffix (``peak_pressure_kPa`` ->
    ``("peak pressure", "kPa")``)."""
    unit = ""
    base = key
    for suffix, u in _UNITS:
        if key.endswith(suffix):
            unit, base = u, key[: -len(suffix)]
            break
    name = _NAMES.get(key) or re.sub(r"_+", " ", base).strip()
    return name, unit


def fmt(v) -> str:
    """A value for a table cell: 4 significant digits, vectors in brackets."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list | tuple):
        return "(" + ", ".join(fmt(x) for x in v) + ")"
    return str(v)


@dataclass(frozen=True)
class Table:
    """A table with a header row: ``headers`` (str, ...) and ``rows`` of cell values."""

    headers: tuple[str, ...]
    rows: list[tuple]


def quantities(d: dict, skip=()) -> Table:
    """A ``quantity | value | unit`` table of a flat dict with unit-suffixed keys."""
    rows = []
    for k, v in d.items():
        if k in skip or isinstance(v, dict):
            continue
        name, unit = human(k)
        rows.append((name, v, unit))
    return Table(("quantity", "value", "unit"), rows)


def _cell(v, tag: str = "td") -> str:
    num = isinstance(v, int | float) and not isinstance(v, bool)
    cls = " class='num'" if num and tag == "td" else ""
    return f"<{tag}{cls}>{html.escape(fmt(v))}</{tag}>"


def _table(t: Table | dict) -> str:
    if isinstance(t, dict):
        t = quantities(t)
    out = ["<table>", "<tr>" + "".join(_cell(h, "th") for h in t.headers) + "</tr>"]
    for r in t.rows:
        out.append("<tr>" + "".join(_cell(c) for c in r) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def write_report(
    path: Path, title: str, summary: dict, images: dict, inputs: dict, notes: list[str] = ()
) -> Path:
    """Write a self-contained HTML report (images referenced by relative file name).

    Parameters
    ----------
    summary : dict
        Section title -> :class:`Table`, a flat ``{key: value}`` dict (shown as a quantity /
        value / unit table through :func:`human`) or a paragraph of text.
    images : dict
        caption -> image path relative to the report, in display order.
    inputs : dict
        label -> text of an input file (case TOML, FE case, materials).
    notes : list of str
        Lines shown at the top (fallbacks used, warnings).
    """
    parts = [
        f"<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        f"<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>"
    ]
    if notes:
        parts.append(
            "<ul class='notes'>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>"
        )
    if images:
        parts.append("<h2>Pictures</h2><div class='pics'>")
        for cap, img in images.items():
            parts.append(
                f"<figure><img src='{html.escape(str(img))}' alt='{html.escape(cap)}'>"
                f"<figcaption>{html.escape(cap)}</figcaption></figure>"
            )
        parts.append("</div>")
    for section, rows in summary.items():
        parts.append(f"<h2>{html.escape(section)}</h2>")
        if isinstance(rows, Table | dict):
            parts.append(_table(rows))
        else:
            parts.append(f"<p>{html.escape(str(rows))}</p>")
    if inputs:
        parts.append("<h2>Case inputs</h2>")
    for label, text in inputs.items():
        parts.append(f"<h3>{html.escape(label)}</h3><pre>{html.escape(text)}</pre>")
    parts.append("</body></html>")
    return write_text(path, "\n".join(parts))
