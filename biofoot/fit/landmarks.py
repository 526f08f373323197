"""Landmarks and standard dimensions of an aligned foot or last (ISO 7250-1 / ISO 19407 style).

All in the standard frame (:mod:`biofoot.fit.align`): x from the pternion along the foot axis,
y medial, z up from the sole, mm. Landmarks (each found automatically, each can be overridden
from a JSON file ``{"mt1": [x, y, z], ...}``):

- ``pternion``: most posterior heel point (x = 0); ``toe_tip``: apex of the longest toe;
- ``mt1`` / ``mt5``: medial / lateral ball points (metatarsal 1 / 5 heads): the widest points
  of the forefoot (:data:`MT1_WINDOW` / :data:`MT5_WINDOW` of the length, low on the foot).
  The forefoot border is nearly straight along x, so the x of its single widest point is
  ill-conditioned (a 0.1 deg frame tilt or 0.2 mm of noise moves it by mm). The ball point is
  therefore taken on the smoothed half-width profile (:func:`ball_point`): its x is the centroid
  of the stations with soft weights ``exp(-d / BALL_SOFT_MM) (1 - d / BALL_SOFT_CUT_MM)+`` of
  the drop ``d`` of the half-width below its maximum; its y the profile there: the middle of
  the most prominent stretch of the border, which is where the metatarsal head bulges it;
- ``heel_medial`` / ``heel_lateral``: widest heel points (first :data:`HEEL_BREADTH_WINDOW`
  of the length, below :data:`HEEL_BREADTH_MAX_Z`), the window's edges included: where the
  foot still widens there (FIND, VHF) the point is on an edge, found on exact sections
  (:func:`heel_point`), not on the last vertex inside;
- ``instep``: top of the transverse section at :data:`INSTEP_AT` of the length;
- ``toe1_top`` / ``toe5_top``: highest points of the hallux and the lateral toes.

Dimensions: foot length (pternion → toe tip along x), ball-of-foot length (pternion → mt1
along x), foot breadth (mt1 → mt5 across y), heel breadth, **ball girth** (the section by the
vertical plane through mt1 and mt5 — oblique, not transverse), instep girth (transverse
section through the instep point), short heel girth (the tape girth of the plane through the
instep point and the heel's back-bottom point, across y), ankle girth (the smallest
horizontal girth of the leg, where the model has one), arch height (dorsum height at 50 %
of the length: Williams and McClay 2000's dorsal arch height), toe heights. Girths are tape
(convex-hull) girths unless named ``*_closed``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

from biofoot.errors import InputError
from biofoot.fit import align as al
from biofoot.fit.sections import Section, border_edges, sections

log = logging.getLogger(__name__)

#: Windows (shares of the length) of the medial and lateral ball points: ANSUR II ball-of-foot
#: length is 0.74 +/- 0.02 of the foot length; the 5th metatarsal head lies farther back. The
#: medial window starts at 0.58 (the arch, narrower, weighs little): a last's length
#: includes its toe allowance, and from 0.62 of a last 30 mm longer than its foot the window
#: cut into the ball's stretch (the ball girth of a synthetic last was off by 0.42 mm).
MT1_WINDOW = (0.58, 0.85)
MT5_WINDOW = (0.55, 0.80)
#: Ball points: the half-width profile is sampled every :data:`BALL_STEP_MM` (each sample the
#: fitted extreme of the points within :data:`BALL_SLAB_MM` of the station), smoothed by a
#: Gaussian of :data:`BALL_SMOOTH_MM`, and the ball point's x is the centroid of the stations
#: weighted by :data:`BALL_SOFT_MM`.
BALL_STEP_MM = 0.5
BALL_SLAB_MM = 2.0
BALL_SMOOTH_MM = 3.0
#: Soft weight scale (mm of half-width below the profile's maximum): a station 3 mm narrower
#: than the widest weighs 1/e. (A hard band 2 mm under the maximum moved the point by up to
#: 0.44 mm between poses on the phantom, 0.27 on VHF: its floor followed the maximum.)
BALL_SOFT_MM = 3.0
#: ... tapered to 0 at this drop (mm), so the stretch of a last's toe box far in front of the
#: ball does not pull the point (untapered: the 30 mm longer synthetic last's ball girth was
#: recovered 0.43 mm off; tapered at 12 mm, 0.14).
BALL_SOFT_CUT_MM = 12.0
HEEL_BREADTH_WINDOW = (0.0, 0.25)
HEEL_BREADTH_MAX_Z = 40.0
#: Spacing (mm) of the horizontal sections the heel points are found on.
HEEL_SECTION_STEP_MM = 2.0
#: The instep point is the highest point of the section at this share of the length.
INSTEP_AT = 0.5
#: Dorsal arch height: the dorsum height at this share of the length (Williams & McClay 2000);
#: it is the instep point's height.
ARCH_AT = INSTEP_AT
#: Hallux region (share of the length) and lateral toe region for the toe heights.
TOE1_WINDOW = (0.88, 1.0)
TOE5_WINDOW = (0.80, 0.93)
#: Ankle girth: smallest horizontal girth between these shares of the length above the sole
#: and at least :data:`ANKLE_TOP_MARGIN` mm below the model's top (ANSUR II: the minimum girth
#: above the malleoli).
ANKLE_MIN_Z = 0.3
ANKLE_MAX_Z = 0.5
ANKLE_TOP_MARGIN = 10.0
ANKLE_MIN_SPAN = 15.0
#: Instep point: the parabola fitted to the section outline within this depth of its top (mm).
TOP_BAND_MM = 2.0
#: Short heel girth: tilts scanned (degrees either side of the plane through (0, 0, 0)), the
#: scan's step, the golden-section tolerance, and how far in front of the instep point the
#: planes may cut the surface (mm).
SHG_SCAN_DEG = 12.0
SHG_SCAN_STEP_DEG = 3.0
SHG_TOL_DEG = 0.2
SHG_FRONT_MM = 60.0
LANDMARK_NAMES = (
    "pternion",
    "toe_tip",
    "mt1",
    "mt5",
    "heel_medial",
    "heel_lateral",
    "instep",
    "toe1_top",
    "toe5_top",
)


def find_landmarks(
    p: np.ndarray, w: np.ndarray, frame, faces=None, ball_points=None
) -> dict[str, np.ndarray]:
    """Automatic landmarks (name → (3,) mm) of aligned points ``p`` (n, 3) with areas ``w``.

    ``faces`` (m, 3) int: the surface's triangles over ``p``; with them the heel points are
    found on exact horizontal sections (:func:`heel_point`), without them on the points.
    ``ball_points``: (points (k, 3), areas (k,)) the ball points' x is found on instead of
    ``p``, their y and z then on ``p`` at that x (:func:`biofoot.fit.measure.measure` passes
    the aligned surface before its MLS smoothing: on the VHF skin the smoothed border's flat
    maximum moved the ball point's x by up to 0.38 mm between poses, the unsmoothed one by
    0.18 mm, while the breadth is steadier on the smoothed surface, 0.14 against 0.32 mm).
    """
    length = frame.length
    out = {
        "pternion": np.asarray(frame.fits["pternion"], float),
        "toe_tip": np.asarray(frame.fits["toe_tip"], float),
    }
    x = p[:, 0] / length
    low = p[:, 2] < al.BALL_MAX_Z * length
    med = (x >= MT1_WINDOW[0]) & (x <= MT1_WINDOW[1]) & low
    lat = (x >= MT5_WINDOW[0]) & (x <= MT5_WINDOW[1]) & low
    if ball_points is None:
        out["mt1"] = ball_point(p[med], w[med], 1.0)
        out["mt5"] = ball_point(p[lat], w[lat], -1.0)
    else:  # x from the unsmoothed surface, y and z from this one there
        bp, bw = ball_points
        bx = bp[:, 0] / length
        blow = bp[:, 2] < al.BALL_MAX_Z * length
        bmed = (bx >= MT1_WINDOW[0]) & (bx <= MT1_WINDOW[1]) & blow
        blat = (bx >= MT5_WINDOW[0]) & (bx <= MT5_WINDOW[1]) & blow
        x1 = ball_point(bp[bmed], bw[bmed], 1.0)[0]
        x5 = ball_point(bp[blat], bw[blat], -1.0)[0]
        out["mt1"] = ball_point(p[med], w[med], 1.0, at_x=x1)
        out["mt5"] = ball_point(p[lat], w[lat], -1.0, at_x=x5)
    heel = (
        (x >= HEEL_BREADTH_WINDOW[0])
        & (x <= HEEL_BREADTH_WINDOW[1])
        & (p[:, 2] < HEEL_BREADTH_MAX_Z)
    )
    if faces is None:
        out["heel_medial"] = al.robust_extreme(p[heel], w[heel], 1, 1.0)
        out["heel_lateral"] = al.robust_extreme(p[heel], w[heel], 1, -1.0)
    else:
        secs = heel_sections(p, faces)
        out["heel_medial"] = heel_point(p, faces, length, 1.0, secs)
        out["heel_lateral"] = heel_point(p, faces, length, -1.0, secs)
    top = section_top(p, faces, INSTEP_AT * length) if faces is not None else None
    if top is None:
        ins = np.abs(p[:, 0] - INSTEP_AT * length) < 3.0
        top = al.robust_extreme(p[ins], w[ins], 2, 1.0)
        top[0] = INSTEP_AT * length
    out["instep"] = top
    t1 = (x >= TOE1_WINDOW[0]) & (x <= TOE1_WINDOW[1]) & (p[:, 1] >= 0)
    out["toe1_top"] = al.robust_extreme(p[t1], w[t1], 2, 1.0)
    t5 = (x >= TOE5_WINDOW[0]) & (x <= TOE5_WINDOW[1]) & (p[:, 1] <= out["mt5"][1] + 20.0)
    out["toe5_top"] = al.robust_extreme(p[t5], w[t5], 2, 1.0)
    return out


def ball_point(p: np.ndarray, w: np.ndarray, sign: float, at_x: float | None = None) -> np.ndarray:
    """The ball point of a forefoot border patch: the centre of its most prominent stretch.

    Parameters
    ----------
    p : (n, 3) float
        Aligned surface points of the window (mm).
    w : (n,) float
        Their areas (mm^2).
    sign : {1, -1}
        +1: the medial border (largest y); -1: the lateral one.
    at_x : float, optional
        Take the point at this x instead of the centroid (mm).

    Returns
    -------
    (3,) float
        x: centroid of the stations weighted by ``exp(-d / BALL_SOFT_MM)`` tapered to 0 at
        ``d = BALL_SOFT_CUT_MM``, where ``d`` is the drop of the smoothed half-width profile
        ``sign * y(x)`` below its maximum (continuous in the data, so the point does not
        jump); y: the profile there; z: that of the fitted extreme at the nearest station (mm).
    """
    if len(p) < 12:
        raise InputError("no surface points in a ball-point region (is the model a foot or last?)")
    # stations on a grid anchored at x = 0 (the pternion), not at the window's first point,
    # so the stations of two poses of one foot coincide
    lo = np.ceil((p[:, 0].min() + BALL_SLAB_MM) / BALL_STEP_MM) * BALL_STEP_MM
    xs = np.arange(lo, p[:, 0].max() - BALL_SLAB_MM, BALL_STEP_MM)
    if at_x is not None:  # the profile near that x only (4 smoothing widths either side)
        xs = xs[np.abs(xs - at_x) <= 4 * BALL_SMOOTH_MM]
    prof, zs, keep = [], [], []
    for x0 in xs:
        m = np.abs(p[:, 0] - x0) <= BALL_SLAB_MM
        if m.sum() < 3:
            continue
        e = al.robust_extreme(p[m], w[m], 1, sign)
        prof.append(sign * e[1])
        zs.append(e[2])
        keep.append(x0)
    if len(keep) < 3:
        return al.robust_extreme(p, w, 1, sign)
    xs, prof, zs = np.asarray(keep), np.asarray(prof), np.asarray(zs)
    sm = gaussian_filter1d(prof, BALL_SMOOTH_MM / BALL_STEP_MM, mode="nearest")
    if at_x is None:
        # soft weights: the profile's maximum only normalises them, so it does not move the
        # point (a band under the maximum did: its floor followed the maximum)
        drop = sm.max() - sm
        wt = np.exp(-drop / BALL_SOFT_MM) * np.clip(1.0 - drop / BALL_SOFT_CUT_MM, 0.0, None)
        x = float(np.sum(wt * xs) / np.sum(wt))
    else:
        x = float(at_x)
    y = sign * float(np.interp(x, xs, sm))
    z = float(zs[int(np.argmin(np.abs(xs - x)))])
    return np.array([x, y, z])


def heel_sections(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, list]:
    """Heights (mm) and horizontal sections of the heel-point search (:func:`heel_point`)."""
    zs = np.arange(HEEL_BREADTH_MAX_Z, 0.0, -HEEL_SECTION_STEP_MM)[::-1]
    return zs, sections(v, f, np.zeros(3), (0.0, 0.0, 1.0), zs, e1=(1.0, 0.0, 0.0))


def heel_point(v: np.ndarray, f: np.ndarray, length: float, sign: float, secs=None) -> np.ndarray:
    """The widest heel point (along ``sign * y``) in the heel window, its edges included.

    On many feet the width still grows forward and upward at the window's edges (x =
    :data:`HEEL_BREADTH_WINDOW` [1] of the length, z = :data:`HEEL_BREADTH_MAX_Z`), so the widest
    point lies on them: it is taken on exact horizontal sections every
    :data:`HEEL_SECTION_STEP_MM` up to the top edge itself, each clipped at the x edges by
    interpolation, so it does not hang on whichever vertex lies last inside the window.

    Parameters
    ----------
    v : (n, 3) float
        Aligned vertices (mm).
    f : (m, 3) int
        Faces.
    length : float
        Foot length (mm).
    sign : {1, -1}
        +1: medial (largest y); -1: lateral.
    secs : tuple, optional
        :func:`heel_sections` of ``v, f`` (computed when not given).

    Returns
    -------
    (3,) float
    """
    x0, x1 = HEEL_BREADTH_WINDOW[0] * length, HEEL_BREADTH_WINDOW[1] * length
    zs, secs = heel_sections(v, f) if secs is None else secs
    best = None
    for z, sec in zip(zs, secs, strict=True):
        for loop in sec.loops:
            a, b = loop, np.roll(loop, -1, axis=0)
            pts = [loop[(loop[:, 0] >= x0) & (loop[:, 0] <= x1)]]
            for edge in (x0, x1):
                cross = (a[:, 0] - edge) * (b[:, 0] - edge) < 0
                t = (edge - a[cross, 0]) / (b[cross, 0] - a[cross, 0])
                pts.append(a[cross] + t[:, None] * (b[cross] - a[cross]))
            q = np.vstack(pts)
            if len(q) == 0:
                continue
            i = int(np.argmax(sign * q[:, 1]))
            if best is None or sign * q[i, 1] > sign * best[1]:
                best = np.array([q[i, 0], q[i, 1], z])
    if best is None:
        raise InputError("no closed section in the heel window (is the model a foot or last?)")
    return best


def section_top(v: np.ndarray, f: np.ndarray, x: float) -> np.ndarray | None:
    """The top of the transverse section at ``x`` (3,) mm, or None without a closed loop.

    The section's outline (smoothed, :func:`biofoot.fit.sections.smoothed`) is fitted by a
    parabola ``z = a + b y + c y^2`` over its points within :data:`TOP_BAND_MM` of its highest
    one; the parabola's vertex is the top. The point lies on the section itself: a fit of the
    surface points of a slab peaked at the slab's back edge (the dorsum rises backward), above
    the station, and moved 0.2 mm with the meshing.
    """
    from biofoot.fit.sections import smoothed

    sec = sections(v, f, np.zeros(3), (1.0, 0.0, 0.0), np.array([x]), e1=(0.0, 1.0, 0.0))[0]
    if not sec.loops:
        return None
    pts = np.vstack([smoothed(lp) for lp in sec.loops])
    i = int(np.argmax(pts[:, 1]))
    near = pts[:, 1] > pts[i, 1] - TOP_BAND_MM
    y, z = pts[near, 0], pts[near, 1]
    out = np.array([x, pts[i, 0], pts[i, 1]])
    if len(y) >= 5 and np.ptp(y) > 1.0:
        c2, c1, c0 = np.polyfit(y - pts[i, 0], z, 2)
        if c2 < 0:
            y0 = -c1 / (2 * c2)
            if abs(y0) <= 0.5 * np.ptp(y):
                out = np.array([x, pts[i, 0] + y0, c0 - c1 * c1 / (4 * c2)])
    return out


def read_landmarks(path: str | Path) -> dict[str, np.ndarray]:
    """Landmark overrides from a JSON file ``{"name": [x, y, z], ...}`` (frame mm)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: cannot read landmarks JSON: {exc}") from exc
    if isinstance(data, dict) and "landmarks" in data:
        data = data["landmarks"]
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected an object of landmark name -> [x, y, z]")
    out = {}
    for k, val in data.items():
        if k not in LANDMARK_NAMES:
            raise InputError(f"{path}: unknown landmark {k!r}; known: {', '.join(LANDMARK_NAMES)}")
        a = np.asarray(val, float)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise InputError(f"{path}: landmark {k!r} must be [x, y, z] in mm, got {val!r}")
        out[k] = a
    return out


def _tape(sec: Section) -> float:
    return sec.hull_girth


def oblique_girth(v, f, a, b, borders=None) -> Section:
    """Section by the vertical plane through points ``a`` and ``b`` (3,) (the ball girth)."""
    d = np.asarray(b, float) - np.asarray(a, float)
    d[2] = 0.0
    if np.linalg.norm(d) < 1e-6:
        raise InputError("ball girth: mt1 and mt5 coincide in plan view")
    n = np.cross(d, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    return sections(v, f, a, n, np.array([0.0]), e1=d, borders=borders)[0]


def short_heel_girth(v, f, instep: np.ndarray, borders=None) -> tuple[float | None, float]:
    """Tape girth over the instep point and round the back-bottom of the heel.

    The planes contain the y direction and the instep point; tilted backward, their girth
    grows while the plane's lower end slides back along the sole and shrinks again once it
    climbs the back of the heel: the tape round the heel's back-bottom edge is the largest
    of them. That maximum is taken (a scan of :data:`SHG_SCAN_DEG` about the plane through
    the heel's back-bottom point (0, 0, 0), refined by golden section): being a maximum, it
    does not change to first order with its tilt. The plane through the fixed point (0, 0, 0)
    (the former definition) crossed the rounded heel at a grazing angle and moved 2.6 mm per
    mm of instep height.

    Parameters
    ----------
    v : (n, 3) float
        Aligned vertices (mm).
    f : (m, 3) int
    instep : (3,) float
        The instep point (mm).
    borders : (b, 2) int, optional

    Returns
    -------
    (girth mm or None, tilt of the plane from vertical in degrees)
    """
    ins = np.asarray(instep, float)
    fx = v[f, 0].min(1)
    sub = f[fx < ins[0] + SHG_FRONT_MM]  # the planes cut nothing far in front of the instep

    def girth(tilt: float) -> float:
        t = np.radians(tilt)
        n = np.array([np.cos(t), 0.0, -np.sin(t)])
        s = sections(v, sub, ins, n, np.array([0.0]), e1=(0.0, 1.0, 0.0), borders=borders)[0]
        return s.hull_girth if s.loops else -np.inf

    t0 = float(np.degrees(np.arctan2(ins[0], ins[2])))
    ts = t0 + np.arange(-SHG_SCAN_DEG, SHG_SCAN_DEG + 1e-9, SHG_SCAN_STEP_DEG)
    gs = np.array([girth(t) for t in ts])
    if not np.isfinite(gs).any():
        return None, t0
    i = int(np.argmax(gs))
    if i in (0, len(ts) - 1):
        log.info("short heel girth: largest at the edge of the tilt scan (%.1f deg)", ts[i])
        return float(gs[i]), float(ts[i])
    a, b = ts[i - 1], ts[i + 1]
    r = (np.sqrt(5.0) - 1) / 2
    c, d = b - r * (b - a), a + r * (b - a)
    gc, gd = girth(c), girth(d)
    while b - a > SHG_TOL_DEG:
        if gc > gd:
            b, d, gd = d, c, gc
            c = b - r * (b - a)
            gc = girth(c)
        else:
            a, c, gc = c, d, gd
            d = a + r * (b - a)
            gd = girth(d)
    best = max((gs[i], ts[i]), (gc, c), (gd, d))
    return float(best[0]), float(best[1])


def ankle_girth(v, f, length: float, borders=None) -> float | None:
    """Smallest horizontal tape girth of the leg (mm), or None when the model has no leg."""
    z0 = ANKLE_MIN_Z * length
    z1 = min(float(v[:, 2].max()) - ANKLE_TOP_MARGIN, ANKLE_MAX_Z * length)
    if z1 - z0 < ANKLE_MIN_SPAN:
        return None
    zs = np.arange(z0, z1, 2.0)
    secs = sections(v, f, np.zeros(3), (0.0, 0.0, 1.0), zs, e1=(1.0, 0.0, 0.0), borders=borders)
    vals = [s.hull_girth for s in secs if s.loops and not s.gap]
    return float(min(vals)) if vals else None


def dimensions(v, f, lm: dict, length: float, borders=None) -> dict:
    """The standard dimensions (mm) from aligned vertices/faces and landmarks (see module)."""
    if borders is None:
        borders = border_edges(f)
    out: dict[str, float | bool | None] = {
        "foot_length": float(lm["toe_tip"][0] - lm["pternion"][0]),
        "ball_of_foot_length": float(lm["mt1"][0] - lm["pternion"][0]),
        "foot_breadth": float(lm["mt1"][1] - lm["mt5"][1]),
        "ball_width_oblique": float(np.linalg.norm((lm["mt1"] - lm["mt5"])[:2])),
        "heel_breadth": float(lm["heel_medial"][1] - lm["heel_lateral"][1]),
    }
    ball = oblique_girth(v, f, lm["mt1"], lm["mt5"], borders)
    if not ball.loops:
        raise InputError("ball girth: the plane through mt1 and mt5 has no closed section")
    out["ball_girth"] = ball.hull_girth
    out["ball_girth_closed"] = ball.girth
    out["ball_girth_gap"] = ball.gap
    ins = sections(
        v,
        f,
        np.zeros(3),
        (1.0, 0.0, 0.0),
        np.array([lm["instep"][0]]),
        e1=(0.0, 1.0, 0.0),
        borders=borders,
    )[0]
    out["instep_girth"] = ins.hull_girth if ins.loops else None
    out["short_heel_girth"], out["short_heel_tilt_deg"] = short_heel_girth(
        v, f, lm["instep"], borders
    )
    out["ankle_girth"] = ankle_girth(v, f, length, borders)
    out["arch_height"] = float(lm["instep"][2])  # the instep point lies at ARCH_AT
    out["toe1_height"] = float(lm["toe1_top"][2])
    out["toe5_height"] = float(lm["toe5_top"][2])
    return out
