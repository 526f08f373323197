"""Measure one foot or last: align, section, find landmarks, compute dimensions.

:func:`measure` returns a :class:`Measurement`; :func:`write_measurement` writes
``measures.json`` (every dimension in mm, the landmarks, the frame), ``sections.csv`` (the
thesis's table: section number, distance, area, girth, width, height) and ``measures.png``.
"""

from __future__ import annotations

import csv
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biofoot.errors import InputError
from biofoot.fit import align as al
from biofoot.fit.io import Model
from biofoot.fit.landmarks import dimensions, find_landmarks
from biofoot.fit.sections import SectionTable, border_edges, transverse
from biofoot.fit.smooth import mls_smooth

log = logging.getLogger(__name__)

#: A model standing lower than this share of its length is a last (or a foot scan cut below
#: the ankle), not a foot with its ankle: a last's cone stands 0.30-0.45 of its length, a foot
#: with the ankle 0.5 or more (ANSUR II lateral malleolus height alone is 0.25 of the length).
LAST_MAX_HEIGHT = 0.47
SECTION_STEP_MM = 5.0


@dataclass(frozen=True)
class Measurement:
    """Everything measured on one model (standard frame, mm).

    Attributes
    ----------
    name : str
    kind : {"foot", "last"}
    frame : Frame
    vertices : (n, 3) float
        The aligned surface.
    faces : (m, 3) int
    landmarks : dict of name → (3,) float
    landmark_source : dict of name → {"auto", "file"}
    dimensions : dict of name → float or None
    table : SectionTable
    open_borders : int
        Open border edges (0 for a closed surface).
    notes : list of str
    """

    name: str
    kind: str
    frame: al.Frame
    vertices: np.ndarray
    faces: np.ndarray
    landmarks: dict
    landmark_source: dict
    dimensions: dict
    table: SectionTable
    open_borders: int
    source: str = ""
    sha256: str = ""
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        from biofoot import __version__

        return {
            "biofoot_version": __version__,
            "name": self.name,
            "kind": self.kind,
            "source": self.source,
            "sha256": self.sha256,
            "units": "mm",
            "side": self.frame.side,
            "mirrored": self.frame.mirrored,
            "dimensions_mm": {
                k: (round(v, 3) if isinstance(v, float) else v) for k, v in self.dimensions.items()
            },
            "landmarks_mm": {k: np.round(v, 3).tolist() for k, v in self.landmarks.items()},
            "landmark_source": dict(self.landmark_source),
            "frame": self.frame.to_dict(),
            "open_border_edges": self.open_borders,
            "sections": {
                "step_mm": float(self.table.x[1] - self.table.x[0])
                if len(self.table.x) > 1
                else None,
                "count": len(self.table.x),
                "with_gap": int(self.table.gap.sum()),
            },
            "notes": list(self.notes),
        }


def shape_kind(v: np.ndarray, length: float) -> tuple[str, str]:
    """ "foot" or "last" from the aligned shape, and why (see :data:`LAST_MAX_HEIGHT`)."""
    ratio = float(v[:, 2].max()) / length
    if ratio < LAST_MAX_HEIGHT:
        return "last", f"height/length {ratio:.2f} < {LAST_MAX_HEIGHT} (no ankle)"
    return "foot", f"height/length {ratio:.2f} >= {LAST_MAX_HEIGHT} (with the ankle)"


def measure(
    model: Model,
    *,
    kind: str = "foot",
    side: str | None = None,
    heel_height: float = 0.0,
    landmarks: dict | None = None,
    step: float = SECTION_STEP_MM,
    check_kind: bool = True,
) -> Measurement:
    """Align and measure a foot or last.

    Parameters
    ----------
    model : Model
        The surface in mm (:func:`biofoot.fit.io.read_model`).
    kind : {"foot", "last"}
    side : {"right", "left"}, optional
        Overrides the detected side.
    heel_height : float
        A last's heel-seat height (mm).
    landmarks : dict, optional
        Overrides (name → (3,) frame mm), e.g. from :func:`biofoot.fit.landmarks.read_landmarks`.
    step : float
        Section spacing (mm).
    check_kind : bool
        Refuse a model whose shape says it is the other kind (:func:`shape_kind`).

    Returns
    -------
    Measurement
    """
    label = model.source or model.name or "model"
    frame = al.align(
        model.vertices, model.faces, kind=kind, side=side, heel_height=heel_height, name=label
    )
    v = frame.apply(model.vertices)
    f = np.asarray(model.faces, np.int64)
    if frame.mirrored:
        f = f[:, ::-1]  # a mirror turns the surface inside out; keep the normals outward
    # measured on the MLS-smoothed surface: scanner noise would lengthen girths and push
    # widest points out (biofoot.fit.smooth)
    raw = v
    v = mls_smooth(v, f)
    notes = list(model.notes) + list(frame.notes)
    shaped, why = shape_kind(v, frame.length)
    if check_kind and shaped != kind:
        raise InputError(
            f"{label}: given as a {kind} but its shape is a {shaped}'s: {why}; "
            f"pass it as a {shaped} (or --kind {kind} --no-shape-check if you are sure)"
        )
    w = al.vertex_areas(v, f)
    lm = find_landmarks(v, w, frame, f, ball_points=(raw, al.vertex_areas(raw, f)))
    source = dict.fromkeys(lm, "auto")
    for k, val in (landmarks or {}).items():
        lm[k] = np.asarray(val, float)
        source[k] = "file"
    borders = border_edges(f)
    table = transverse(v, f, frame.length, step)
    closed = [s for s in table.sections if s.loops]
    if not closed:
        raise InputError(
            f"{label}: no closed section along its length (an open or broken "
            "surface: close the scan or mesh it first)"
        )
    if table.gap.any():
        notes.append(
            f"{int(table.gap.sum())} of {len(table.x)} sections cross an open border: "
            "their closed girth is flagged (gap), the tape girth bridges the gap"
        )
    dims = dimensions(v, f, lm, frame.length, borders)
    return Measurement(
        name=model.name,
        kind=kind,
        frame=frame,
        vertices=v,
        faces=f,
        landmarks=lm,
        landmark_source=source,
        dimensions=dims,
        table=table,
        open_borders=len(borders),
        source=model.source,
        sha256=model.sha256,
        notes=notes,
    )


def sections_csv(table: SectionTable) -> str:
    """The section table as CSV text (section, distance, area, girth, hull girth, width, height,
    gap)."""
    buf = io.StringIO()
    rows = table.rows()
    wr = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else ["section"], lineterminator="\n")
    wr.writeheader()
    wr.writerows(rows)
    return buf.getvalue()


def write_measurement(m: Measurement, out_dir: str | Path, *, png: bool = True) -> dict:
    """Write measures.json, sections.csv and measures.png into ``out_dir``; returns the JSON."""
    from biofoot.io.atomic import write_json, write_text

    out = Path(out_dir)
    data = m.to_dict()
    write_json(out / "measures.json", data)
    write_text(out / "sections.csv", sections_csv(m.table))
    if png:
        from biofoot.fit.plots import measurement_png

        measurement_png(m, out / "measures.png")
    return data
