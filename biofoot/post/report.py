"""``report.html``: the pictures, the numbers and the case inputs of one solved foot case."""

from __future__ import annotations

import html
from pathlib import Path

from biofoot.io.atomic import write_text

_CSS = (
    "body{font-family:sans-serif;max-width:1150px;margin:1em auto;color:#222}"
    "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
    "text-align:left}img{max-width:100%;border:1px solid #ddd;margin:4px 0}"
    "pre{background:#f6f6f6;padding:8px;overflow-x:auto;font-size:12px}"
)


def _table(rows: dict) -> str:
    out = ["<table>"]
    for k, v in rows.items():
        if isinstance(v, float):
            v = f"{v:.4g}"
        out.append(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def write_report(
    path: Path, title: str, summary: dict, images: dict, inputs: dict, notes: list[str] = ()
) -> Path:
    """Write a self-contained HTML report (images referenced by relative file name).

    Parameters
    ----------
    summary : dict
        Sections -> {name: value} tables (e.g. "pressure", "measures", "solver").
    images : dict
        caption -> image path relative to the report.
    inputs : dict
        label -> text of an input file (case TOML, FE case, materials).
    notes : list of str
        Free lines shown at the top (fallbacks used, warnings).
    """
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
        f"</title><style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"
    ]
    if notes:
        parts.append("<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>")
    for section, rows in summary.items():
        parts.append(f"<h2>{html.escape(section)}</h2>")
        parts.append(_table(rows) if isinstance(rows, dict) else f"<p>{html.escape(str(rows))}</p>")
    parts.append("<h2>Pictures</h2>")
    for cap, img in images.items():
        parts.append(
            f"<figure><img src='{html.escape(str(img))}' alt='{html.escape(cap)}'>"
            f"<figcaption>{html.escape(cap)}</figcaption></figure>"
        )
    parts.append("<h2>Case inputs</h2>")
    for label, text in inputs.items():
        parts.append(f"<h3>{html.escape(label)}</h3><pre>{html.escape(text)}</pre>")
    parts.append("</body></html>")
    return write_text(path, "\n".join(parts))
