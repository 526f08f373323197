"""A database of feet and lasts: SQLite by default, any SQLAlchemy URL (PostgreSQL) alike.

Schema (``SCHEMA_VERSION``): ``biofoot_meta`` (key/value, marks a biofoot database),
``subjects`` (code, sex, group), ``scans`` (one measured model: source file, its SHA-256 — the
same file is never stored twice —, kind, side, visit date, measures.json), ``feet`` and
``lasts`` (what a scan is: a subject's foot, or a last with its size and heel height),
``sections`` (the 5 mm table) and ``dimensions`` (name, value mm).

Queries: :func:`closest_lasts` (the lasts nearest a foot by the comfort TOML's dimension
bands), :func:`group_dimensions` (the feet of a group, for sizing statistics),
:func:`history` (the same foot over visits), :func:`export_csv`.
"""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

SCHEMA_VERSION = "1"
SQLITE_MAGIC = b"SQLite format 3\x00"


def _tables():
    import sqlalchemy as sa

    md = sa.MetaData()
    sa.Table(
        "biofoot_meta",
        md,
        sa.Column("key", sa.String(64), primary_key=True),
        sa.Column("value", sa.String(256), nullable=False),
    )
    sa.Table(
        "subjects",
        md,
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("code", sa.String(128), unique=True, nullable=False),
        sa.Column("sex", sa.String(16)),
        sa.Column("group_name", sa.String(128)),
    )
    sa.Table(
        "scans",
        md,
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("sha256", sa.String(64), unique=True, nullable=False),
        sa.Column("source", sa.Text),
        sa.Column("name", sa.String(256)),
        sa.Column("kind", sa.String(8), nullable=False),
        sa.Column("side", sa.String(8)),
        sa.Column("mirrored", sa.Boolean),
        sa.Column("visit", sa.String(32)),
        sa.Column("measures_json", sa.Text),
    )
    sa.Table(
        "feet",
        md,
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("scan_id", sa.ForeignKey("scans.id"), nullable=False),
        sa.Column("subject_id", sa.ForeignKey("subjects.id")),
        sa.Column("side", sa.String(8)),
    )
    sa.Table(
        "lasts",
        md,
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("scan_id", sa.ForeignKey("scans.id"), nullable=False),
        sa.Column("name", sa.String(256)),
        sa.Column("size", sa.String(32)),
        sa.Column("heel_height", sa.Float),
    )
    sa.Table(
        "sections",
        md,
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("scan_id", sa.ForeignKey("scans.id"), nullable=False, index=True),
        sa.Column("number", sa.Integer),
        sa.Column("x", sa.Float),
        sa.Column("area", sa.Float),
        sa.Column("girth", sa.Float),
        sa.Column("hull_girth", sa.Float),
        sa.Column("width", sa.Float),
        sa.Column("height", sa.Float),
        sa.Column("gap", sa.Boolean),
    )
    sa.Table(
        "dimensions",
        md,
        sa.Column("id", sa.Integer, primary_key=True),
        sa.Column("scan_id", sa.ForeignKey("scans.id"), nullable=False, index=True),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("value", sa.Float),
    )
    return md


def _url(db: str | Path) -> tuple[str, Path | None]:
    s = str(db)
    if "://" in s:
        return s, None
    return f"sqlite:///{Path(s).resolve()}", Path(s)


def open_db(db: str | Path):
    """Open (creating if needed) a biofoot database; returns ``(engine, tables)``.

    Refuses a file that is not SQLite, an SQLite database with other tables and no
    ``biofoot_meta``, and a biofoot database of another schema version.
    """
    import sqlalchemy as sa

    url, path = _url(db)
    if path is not None and path.exists() and path.stat().st_size > 0:
        with open(path, "rb") as fh:
            if fh.read(16) != SQLITE_MAGIC:
                raise InputError(f"{path}: not a biofoot database (not an SQLite file)")
    engine = sa.create_engine(url)
    md = _tables()
    names = set(sa.inspect(engine).get_table_names())
    if names and "biofoot_meta" not in names:
        raise InputError(
            f"{db}: not a biofoot database (tables {sorted(names)[:5]}, no biofoot_meta)"
        )
    t = md.tables
    if not names:
        md.create_all(engine)
        with engine.begin() as c:
            c.execute(t["biofoot_meta"].insert().values(key="schema_version", value=SCHEMA_VERSION))
    else:
        with engine.connect() as c:
            ver = c.execute(
                sa.select(t["biofoot_meta"].c.value).where(
                    t["biofoot_meta"].c.key == "schema_version"
                )
            ).scalar()
        if ver != SCHEMA_VERSION:
            raise InputError(
                f"{db}: biofoot database schema {ver!r}, this biofoot reads {SCHEMA_VERSION!r}"
            )
    return engine, t


def add(
    db,
    m,
    *,
    subject: str | None = None,
    sex: str | None = None,
    group: str | None = None,
    visit: str | None = None,
    size: str | None = None,
) -> tuple[int, bool]:
    """Store a measurement; returns ``(scan id, added)`` — ``added`` False for a known hash."""
    import sqlalchemy as sa

    engine, t = db
    if not m.sha256:
        raise InputError(f"{m.name}: measurement has no source hash")
    with engine.begin() as c:
        old = c.execute(sa.select(t["scans"].c.id).where(t["scans"].c.sha256 == m.sha256)).scalar()
        if old is not None:
            log.info("%s: already stored as scan %d (same SHA-256)", m.name, old)
            return int(old), False
        sid = None
        if subject:
            sid = c.execute(
                sa.select(t["subjects"].c.id).where(t["subjects"].c.code == subject)
            ).scalar()
            if sid is None:
                sid = c.execute(
                    t["subjects"].insert().values(code=subject, sex=sex, group_name=group)
                ).inserted_primary_key[0]
        scan = c.execute(
            t["scans"]
            .insert()
            .values(
                sha256=m.sha256,
                source=m.source,
                name=m.name,
                kind=m.kind,
                side=m.frame.side,
                mirrored=m.frame.mirrored,
                visit=visit,
                measures_json=json.dumps(m.to_dict(), default=float),
            )
        ).inserted_primary_key[0]
        if m.kind == "foot":
            c.execute(t["feet"].insert().values(scan_id=scan, subject_id=sid, side=m.frame.side))
        else:
            c.execute(
                t["lasts"]
                .insert()
                .values(scan_id=scan, name=m.name, size=size, heel_height=m.frame.heel_height)
            )
        c.execute(
            t["sections"].insert(),
            [
                {
                    "scan_id": scan,
                    "number": r["section"],
                    "x": r["distance_mm"],
                    "area": r["area_mm2"],
                    "girth": r["girth_mm"],
                    "hull_girth": r["hull_girth_mm"],
                    "width": r["width_mm"],
                    "height": r["height_mm"],
                    "gap": r["gap"],
                }
                for r in m.table.rows()
            ],
        )
        c.execute(
            t["dimensions"].insert(),
            [
                {"scan_id": scan, "name": k, "value": float(v)}
                for k, v in m.dimensions.items()
                if isinstance(v, float)
            ],
        )
    return int(scan), True


def list_scans(db) -> list[dict]:
    """Every stored scan: id, kind, name, side, visit, subject, foot length (mm)."""
    import sqlalchemy as sa

    engine, t = db
    s, f, sub, d = t["scans"], t["feet"], t["subjects"], t["dimensions"]
    q = (
        sa.select(s.c.id, s.c.kind, s.c.name, s.c.side, s.c.visit, sub.c.code, d.c.value)
        .select_from(
            s.outerjoin(f, f.c.scan_id == s.c.id)
            .outerjoin(sub, sub.c.id == f.c.subject_id)
            .outerjoin(d, (d.c.scan_id == s.c.id) & (d.c.name == "foot_length"))
        )
        .order_by(s.c.id)
    )
    with engine.connect() as c:
        return [
            {
                "id": r[0],
                "kind": r[1],
                "name": r[2],
                "side": r[3],
                "visit": r[4],
                "subject": r[5],
                "foot_length_mm": r[6],
            }
            for r in c.execute(q)
        ]


def dimensions_of(db, scan_id: int) -> dict[str, float]:
    import sqlalchemy as sa

    engine, t = db
    d = t["dimensions"]
    with engine.connect() as c:
        rows = c.execute(sa.select(d.c.name, d.c.value).where(d.c.scan_id == scan_id)).all()
    if not rows:
        raise InputError(f"no scan {scan_id} in the database")
    return {r[0]: r[1] for r in rows}


def closest_lasts(db, foot_dims: dict, n: int = 5, params: dict | None = None) -> list[dict]:
    """The ``n`` stored lasts nearest a foot: distance = RMS over the comfort TOML's dimension
    bands of (last - foot - band middle) / tolerance."""
    import sqlalchemy as sa

    from biofoot.fit.comfort import DIMENSION_KEYS, load_params

    params = params or load_params()
    engine, t = db
    with engine.connect() as c:
        lasts = c.execute(
            sa.select(t["lasts"].c.scan_id, t["lasts"].c.name, t["lasts"].c.size)
        ).all()
    out = []
    for scan_id, name, size in lasts:
        ld = dimensions_of(db, scan_id)
        z = [
            ((ld[DIMENSION_KEYS[k]] - foot_dims[DIMENSION_KEYS[k]]) - 0.5 * (b.lo + b.hi))
            / b.tolerance
            for k, (b, _) in params["dimensions"].items()
        ]
        out.append(
            {
                "scan_id": scan_id,
                "name": name,
                "size": size,
                "distance": float(np.sqrt(np.mean(np.square(z)))),
            }
        )
    return sorted(out, key=lambda r: r["distance"])[:n]


def group_dimensions(db, group: str) -> list[dict]:
    """Dimensions of every foot whose subject is in ``group``."""
    import sqlalchemy as sa

    engine, t = db
    f, sub = t["feet"], t["subjects"]
    with engine.connect() as c:
        ids = c.execute(
            sa.select(f.c.scan_id, sub.c.code)
            .select_from(f.join(sub, sub.c.id == f.c.subject_id))
            .where(sub.c.group_name == group)
        ).all()
    return [{"scan_id": i, "subject": code, **dimensions_of(db, i)} for i, code in ids]


def history(db, subject: str, side: str, dimension: str) -> list[tuple[str, float]]:
    """(visit, value mm) of one dimension of a subject's foot, ordered by visit."""
    import sqlalchemy as sa

    engine, t = db
    s, f, sub, d = t["scans"], t["feet"], t["subjects"], t["dimensions"]
    q = (
        sa.select(s.c.visit, d.c.value)
        .select_from(
            f.join(s, s.c.id == f.c.scan_id)
            .join(sub, sub.c.id == f.c.subject_id)
            .join(d, d.c.scan_id == s.c.id)
        )
        .where((sub.c.code == subject) & (f.c.side == side) & (d.c.name == dimension))
        .order_by(s.c.visit)
    )
    with engine.connect() as c:
        return [(r[0] or "", float(r[1])) for r in c.execute(q)]


def export_csv(db, path: str | Path) -> Path:
    """One row per scan, one column per dimension (mm), written atomically."""
    from biofoot.io.atomic import atomic_path

    rows = list_scans(db)
    dims = [dimensions_of(db, r["id"]) for r in rows]
    names = sorted({k for d in dims for k in d})
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["id", "kind", "name", "side", "visit", "subject", *names])
        for r, d in zip(rows, dims, strict=True):
            w.writerow(
                [
                    r["id"],
                    r["kind"],
                    r["name"],
                    r["side"],
                    r["visit"],
                    r["subject"],
                    *[("" if d.get(k) is None else round(d[k], 3)) for k in names],
                ]
            )
    return Path(path)
