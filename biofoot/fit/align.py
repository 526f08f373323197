"""The standard frame of a foot or a last (thesis 3.1; ISO 7250-1 foot axis).

x runs along the foot axis from the pternion (the most posterior heel point, x = 0) towards the
toe tip, z is up with the sole on z = 0, y = z x x points medially once a left foot has been
mirrored into the right-foot frame. The procedure:

1. **coarse**: the principal axis of largest spread (area-weighted surface moments) is the
   long axis; the sole plane is the convex-hull facet whose 3 mm contact band spreads over more
   than :data:`SOLE_SPREAD` of the length (the flat cap of a cut leg or of a last's cone
   spreads little), above which one end stands much higher than the other
   (:data:`SOLE_END_RATIO`; not so above the side of the foot) and which covers the most
   surface; the heel is the higher end;
2. **fine**, repeated until the rotation changes by less than :data:`CONVERGED_DEG`:
   about x, the major axis of the ellipse of the surface's second moments in the
   metatarsal-head region (:data:`BALL_WINDOW` of the length) is made horizontal; about y, the
   lowest points under the heel (:data:`HEEL_WINDOW`) and under the metatarsal heads
   (:data:`TREAD_WINDOW`) are put at the same height (a last: the heel seat ``heel_height``
   above the tread); about z, the centre of a sphere fitted to the heel
   (:data:`HEEL_SPHERE_WINDOW`) and the apex of a quadric fitted to the toe tip (the last
   :data:`TOE_BAND_MM` mm) are put on the x axis;
3. **translations**: the pternion to x = 0, the foot axis to y = 0, the sole (a last: the
   tread) to z = 0.

Extreme points (lowest, most posterior, the toe apex) are never single vertices: a quadric is
fitted to the surface within a few mm of the extreme and its extreme is used, so scanner noise
does not bias them. Every fit is weighted by vertex area, so the result does not depend on the
meshing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from biofoot.errors import InputError

log = logging.getLogger(__name__)

#: Metatarsal-head region of the roll ellipse (fractions of the length from the pternion).
BALL_WINDOW = (0.53, 0.68)
#: Number of section planes in the roll window.
ROLL_PLANES = 7
#: Where the lowest point under the heel is looked for (fractions of the length).
HEEL_WINDOW = (0.0, 0.25)
#: Where the lowest point under the metatarsal heads (the tread) is looked for.
TREAD_WINDOW = (0.60, 0.80)
#: Heel region of the sphere fit: x fraction of the length, and z range (mm) above the sole.
HEEL_SPHERE_WINDOW = (0.0, 0.18)
HEEL_SPHERE_Z = (3.0, 50.0)
#: The pternion (the most posterior heel point) lies below this height (mm): above it a
#: plantar-flexed leg may reach farther back than the heel.
PTERNION_MAX_Z = 45.0
#: Depth (mm) of the toe-tip region fitted by a quadric.
TOE_BAND_MM = 12.0
#: Depth (mm) of the region fitted around a lowest / most posterior point.
EXTREME_BAND_MM = 3.0
#: Fits of an extreme: the band is re-centred on the fitted extreme (not the noisiest vertex).
EXTREME_PASSES = 3
#: The sole facet's contact band must spread over this share of the length.
SOLE_SPREAD = 0.55
#: Above the sole, one end (the first or last :data:`END_SHARE` of the length) stands at least
#: this many times higher than the other (a foot: heel and ankle 70-160 mm, toes 20-35 mm;
#: above the side of the foot, heel and toe-box widths differ by less than 1.6 times).
SOLE_END_RATIO = 2.0
END_SHARE = 0.15
#: Surface points (a regular subsample of the vertices) scored against each hull facet.
COARSE_SAMPLES = 3000
#: Contact band (mm) of a convex-hull facet.
SOLE_BAND_MM = 3.0
#: Fine iterations stop when the rotation changes by less than this (degrees).
CONVERGED_DEG = 0.002
MAX_ITERATIONS = 12
#: The medial and lateral ball points (metatarsal 1 and 5 heads) are the widest points in this
#: window (fractions of the length), below this share of the length above the sole.
BALL_POINTS = (0.55, 0.85)
BALL_MAX_Z = 0.15
#: |side score| below this: the side is uncertain (a warning; right assumed).
SIDE_MIN_SCORE = 0.5


@dataclass(frozen=True)
class Frame:
    """The map from a model's file coordinates to the standard frame.

    Attributes
    ----------
    matrix : (4, 4) float
        Homogeneous map file mm → frame mm (a left foot's mirror included: det < 0).
    side : {"right", "left"}
    mirrored : bool
        A left foot (or last) mirrored into the right-foot frame.
    side_score : float
        > 0 right, < 0 left (see :func:`side_score`); ``nan`` when the side was given.
    kind : {"foot", "last"}
    heel_height : float
        Heel-seat height above the tread used in the pitch (mm; 0 for a foot).
    length : float
        Pternion to toe tip along x (mm).
    iterations : int
    fits : dict
        The fitted features in the frame (heel sphere centre/radius, toe tip, lows), mm.
    notes : list of str
    """

    matrix: np.ndarray
    side: str
    mirrored: bool
    side_score: float
    kind: str
    heel_height: float
    length: float
    iterations: int
    fits: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points (n, 3) in file mm → frame mm."""
        p = np.asarray(points, float)
        return p @ self.matrix[:3, :3].T + self.matrix[:3, 3]

    def to_dict(self) -> dict:
        return {
            "matrix": np.round(self.matrix, 9).tolist(),
            "side": self.side,
            "mirrored": self.mirrored,
            "side_score": None if np.isnan(self.side_score) else round(self.side_score, 4),
            "kind": self.kind,
            "heel_height_mm": self.heel_height,
            "length_mm": round(self.length, 4),
            "iterations": self.iterations,
            "fits": {k: np.round(np.asarray(v), 4).tolist() for k, v in self.fits.items()},
            "notes": list(self.notes),
        }


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """A third of the area of the faces around each vertex (n,), mm^2."""
    tri = vertices[faces]
    a = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    w = np.zeros(len(vertices))
    np.add.at(w, faces.ravel(), np.repeat(a / 3.0, 3))
    return w


def _quad_design(u: np.ndarray) -> np.ndarray:
    return np.column_stack(
        [np.ones(len(u)), u[:, 0], u[:, 1], u[:, 0] ** 2, u[:, 0] * u[:, 1], u[:, 1] ** 2]
    )


def robust_extreme(p: np.ndarray, w: np.ndarray, axis: int, sign: float, band=EXTREME_BAND_MM):
    """The extreme point of a surface patch along ``sign * axis``, from a fitted quadric.

    The points within ``band`` mm of the extreme are fitted by ``p[axis] = q(other two)``
    (weighted least squares); the quadric's extreme over those points is returned, with its
    coordinate along ``axis`` taken from the fit, so single noisy vertices do not decide it.

    Parameters
    ----------
    p : (n, 3) float
        Candidate points (mm).
    w : (n,) float
        Weights (vertex areas).
    axis : int
    sign : {1, -1}
    band : float

    Returns
    -------
    (3,) float
    """
    if len(p) == 0:
        raise InputError("no surface points in a landmark region (is the model a foot or last?)")
    s = sign * p[:, axis]
    other = [k for k in range(3) if k != axis]
    top = float(s.max())
    out = p[int(np.argmax(s))].copy()
    for _ in range(EXTREME_PASSES):
        near = s > top - band
        q = p[near]
        if len(q) < 12:
            return out
        c = q[:, other].mean(0)
        a = _quad_design(q[:, other] - c)
        sw = np.sqrt(w[near])
        coef, *_ = np.linalg.lstsq(a * sw[:, None], q[:, axis] * sw, rcond=None)
        fit = sign * (a @ coef)
        i = int(np.argmax(fit))
        out = q[i].copy()
        out[axis] = sign * fit[i]
        top = float(fit[i])
    return out


def quadric_apex(p: np.ndarray, w: np.ndarray, axis: int, sign: float, band: float):
    """Apex of a quadric ``p[axis] = q(others)`` fitted to the ``band`` mm tip of a patch.

    The stationary point of the quadric when it is a maximum (along ``sign * axis``) inside the
    patch; otherwise the fitted extreme over the points (:func:`robust_extreme`).
    """
    s = sign * p[:, axis]
    near = s > s.max() - band
    q = p[near]
    if len(q) < 12:
        return robust_extreme(p, w, axis, sign, band)
    other = [k for k in range(3) if k != axis]
    c = q[:, other].mean(0)
    u = q[:, other] - c
    sw = np.sqrt(w[near])
    coef, *_ = np.linalg.lstsq(_quad_design(u) * sw[:, None], sign * q[:, axis] * sw, rcond=None)
    h = np.array([[2 * coef[3], coef[4]], [coef[4], 2 * coef[5]]])
    if np.all(np.linalg.eigvalsh(h) < 0):
        x0 = np.linalg.solve(h, -coef[1:3])
        if np.all(x0 >= u.min(0)) and np.all(x0 <= u.max(0)):
            val = sign * float(_quad_design(x0[None])[0] @ coef)
            out = np.zeros(3)
            out[other] = x0 + c
            out[axis] = val
            return out
    return robust_extreme(p, w, axis, sign, band)


def fit_sphere(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float]:
    """Weighted least-squares sphere (centre (3,), radius) through points (n, 3)."""
    if len(p) < 8:
        raise InputError(f"heel sphere fit: only {len(p)} points in the heel region")
    a = np.column_stack([2 * p, np.ones(len(p))])
    sw = np.sqrt(w)
    sol, *_ = np.linalg.lstsq(a * sw[:, None], (p * p).sum(1) * sw, rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(max(sol[3] + c @ c, 0.0)))


def _rot(axis: int, ang: float) -> np.ndarray:
    c, s = np.cos(ang), np.sin(ang)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j] = -s
    r[j, i] = s
    return r


def _window(p: np.ndarray, lo_x: float, length: float, frac) -> np.ndarray:
    x = (p[:, 0] - lo_x) / length
    return (x >= frac[0]) & (x <= frac[1])


def coarse_rotation(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rows x, y, z of the coarse frame (principal axis + sole facet + heel end), (3, 3)."""
    from scipy.spatial import ConvexHull

    c = (w[:, None] * v).sum(0) / w.sum()
    d = v - c
    cov = (w[:, None] * d).T @ d / w.sum()
    _, vec = np.linalg.eigh(cov)
    ax = vec[:, 2]
    t = d @ ax
    length = float(np.ptp(t))
    step = max(1, len(v) // COARSE_SAMPLES)
    sv, sw = v[::step], w[::step]
    hull = ConvexHull(v)
    n, off = hull.equations[:, :3], hull.equations[:, 3]
    cand = np.abs(n @ ax) < np.sin(np.radians(50.0))
    if not cand.any():
        raise InputError("no sole plane found: the model has no side along its long axis")
    n, off = n[cand], off[cand]
    # nearly coplanar facets (a flat sole is hundreds of them) count once
    key = np.column_stack([np.round(n / 0.01), np.round(off / 1.0)])
    _, first = np.unique(key, axis=0, return_index=True)
    n, off = n[np.sort(first)], off[np.sort(first)]
    dist = -(sv @ n.T + off)  # >= 0 inside
    band = dist < SOLE_BAND_MM
    area = (sw[:, None] * band).sum(0)
    ts = (sv - c) @ ax
    lo = np.where(band, ts[:, None], np.inf).min(0)
    hi = np.where(band, ts[:, None], -np.inf).max(0)
    # thickness above the plane at the two ends: above the sole, the heel end (with the ankle,
    # or a last's cone) stands several times higher than the toes; above the side of the foot
    # both ends are about as thick (heel and toe-box widths)
    u = (ts - ts.min()) / length
    e1 = np.where((u < END_SHARE)[:, None], dist, -np.inf).max(0)
    e2 = np.where((u > 1 - END_SHARE)[:, None], dist, -np.inf).max(0)
    asym = np.maximum(e1, e2) / np.maximum(np.minimum(e1, e2), 1e-9)
    ok = ((hi - lo) > SOLE_SPREAD * length) & (asym > SOLE_END_RATIO)
    if not ok.any():
        raise InputError(
            f"no sole plane found: no convex-hull facet touches the surface over more than "
            f"{SOLE_SPREAD:.0%} of its length with one end standing {SOLE_END_RATIO:g} times "
            "higher above it than the other"
        )
    k = int(np.flatnonzero(ok)[np.argmax(area[ok])])
    z = -n[k]
    x = ax - (ax @ z) * z
    x /= np.linalg.norm(x)
    # the heel is the higher end: the rear third stands higher above the sole than the front
    h = (v - c) @ z
    tx = (v - c) @ x
    rear = tx < np.quantile(tx, 1 / 3)
    front = tx > np.quantile(tx, 2 / 3)
    if np.average(h[rear], weights=w[rear]) < np.average(h[front], weights=w[front]):
        x = -x
    return np.stack([x, np.cross(z, x), z])


@dataclass(frozen=True)
class _Fine:
    roll: float
    pitch: float
    yaw: float
    fits: dict


def _section_moments(p: np.ndarray, faces: np.ndarray, xs: np.ndarray) -> np.ndarray | None:
    """Central second moments of area (2, 2) in (y, z) of the sections x = ``xs`` together.

    The ellipse with these moments is the section ellipse of the roll fit; area integrals
    (Green's theorem on the loops) average scanner noise out. ``None`` when no plane has a
    closed loop.
    """
    from biofoot.geometry.sections import slice_loops

    fx = p[faces, 0]
    near = (fx.max(1) >= xs.min()) & (fx.min(1) <= xs.max())  # only faces the planes can cut
    planes = slice_loops(p, faces[near], np.zeros(3), np.array([1.0, 0.0, 0.0]), xs)
    s = np.zeros(6)
    for loops in planes:  # a plane without a closed loop (an open border) is skipped
        for lp in loops:
            y, z = lp[:, 1], lp[:, 2]
            y1, z1 = np.roll(y, -1), np.roll(z, -1)
            c = y * z1 - y1 * z
            s += [
                c.sum() / 2,
                ((y + y1) * c).sum() / 6,
                ((z + z1) * c).sum() / 6,
                ((y * y + y * y1 + y1 * y1) * c).sum() / 12,
                ((z * z + z * z1 + z1 * z1) * c).sum() / 12,
                ((y * z1 + 2 * y * z + 2 * y1 * z1 + y1 * z) * c).sum() / 24,
            ]
    a, sy, sz, iyy, izz, iyz = s
    if a <= 0:
        return None
    cy, cz = sy / a, sz / a
    return np.array(
        [[iyy / a - cy * cy, iyz / a - cy * cz], [iyz / a - cy * cz, izz / a - cz * cz]]
    )


def _fine_step(p: np.ndarray, w: np.ndarray, faces: np.ndarray, heel_height: float) -> _Fine:
    """Corrections (rad) about x, y, z from the features of points ``p`` in the current frame."""
    zmin = float(p[:, 2].min())
    lo_x = float(p[p[:, 2] < zmin + PTERNION_MAX_Z, 0].min())
    length = float(p[:, 0].max()) - lo_x
    # about x: the ellipse of second moments of the metatarsal-head region
    cov = _section_moments(p, faces, lo_x + length * np.linspace(*BALL_WINDOW, ROLL_PLANES))
    if cov is None:  # an open scan: no closed section; moments of the surface band
        m = _window(p, lo_x, length, BALL_WINDOW)
        q, wq = p[m][:, 1:], w[m]
        cq = np.average(q, axis=0, weights=wq)
        cov = ((q - cq) * wq[:, None]).T @ (q - cq) / wq.sum()
    _, vec = np.linalg.eigh(cov)
    major = vec[:, 1] * np.sign(vec[0, 1] or 1.0)
    roll = -np.arctan2(major[1], major[0])
    # about y: heel low and tread low
    low = p[:, 2] < zmin + 0.25 * np.ptp(p[:, 2])
    hm = _window(p, lo_x, length, HEEL_WINDOW) & low
    tm = _window(p, lo_x, length, TREAD_WINDOW) & low
    heel = robust_extreme(p[hm], w[hm], 2, -1.0)
    tread = robust_extreme(p[tm], w[tm], 2, -1.0)
    dx = tread[0] - heel[0]
    dz = heel[2] - tread[2]
    target = np.arcsin(np.clip(heel_height / np.hypot(dx, dz), -1, 1))
    pitch = target - np.arctan2(dz, dx)  # about y: heel - tread -> heel_height
    # about z: heel sphere centre and toe-tip apex on the x axis
    base = min(heel[2], tread[2])
    sm = (
        _window(p, lo_x, length, HEEL_SPHERE_WINDOW)
        & (p[:, 2] > base + HEEL_SPHERE_Z[0])
        & (p[:, 2] < base + HEEL_SPHERE_Z[1])
    )
    centre, radius = fit_sphere(p[sm], w[sm])
    tm2 = p[:, 0] > p[:, 0].max() - 2 * TOE_BAND_MM
    toe = quadric_apex(p[tm2], w[tm2], 0, 1.0, TOE_BAND_MM)
    yaw = -np.arctan2(toe[1] - centre[1], toe[0] - centre[0])
    # the toe tip's x (the foot length) from the local fit of the last few mm: the quadric of
    # the 12 mm tip is the right shape for the axis (y, z) but a blunt toe is no quadric over
    # 12 mm, and its apex overshot the surface by 0.6 mm (phantom), by an amount that moved
    # 0.2 mm with the meshing
    toe = toe.copy()
    toe[0] = robust_extreme(p[tm2], w[tm2], 0, 1.0)[0]
    fits = {
        "heel_centre": centre,
        "heel_radius": radius,
        "toe_tip": toe,
        "heel_low": heel,
        "tread_low": tread,
    }
    return _Fine(roll, pitch, yaw, fits)


def side_score(p: np.ndarray, w: np.ndarray, length: float) -> float:
    """> 0 for a right foot in a right-handed frame (+y = left of the axis), < 0 for a left one.

    Two asymmetries of feet and lasts, each scaled to about 1 for a typical foot: the medial
    ball point (metatarsal 1 head) lies in front of the lateral one (ball-line obliquity,
    about 5 % of the length), and the ball's middle lies lateral of the heel-toe axis (about
    10 % of the ball width).
    """
    m = _window(p, 0.0, length, BALL_POINTS) & (p[:, 2] < BALL_MAX_Z * length)
    q, wq = p[m], w[m]
    pos = robust_extreme(q, wq, 1, 1.0)
    neg = robust_extreme(q, wq, 1, -1.0)
    width = pos[1] - neg[1]
    oblique = (pos[0] - neg[0]) / length / 0.05
    lateral = -0.5 * (pos[1] + neg[1]) / width / 0.1
    return float(oblique + lateral)


def align(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    kind: str = "foot",
    side: str | None = None,
    heel_height: float = 0.0,
    name: str = "model",
) -> Frame:
    """The standard frame of a foot or last surface (see the module docstring).

    Parameters
    ----------
    vertices : (n, 3) float
        mm, any pose.
    faces : (m, 3) int
    kind : {"foot", "last"}
    side : {"right", "left"}, optional
        Overrides the detected side.
    heel_height : float
        A last's heel-seat height above the tread (mm, >= 0); must be 0 for a foot.
    name : str
        For messages.

    Returns
    -------
    Frame
    """
    if kind not in ("foot", "last"):
        raise InputError(f"{name}: kind must be 'foot' or 'last', got {kind!r}")
    if side not in (None, "right", "left"):
        raise InputError(f"{name}: side must be 'right' or 'left', got {side!r}")
    if heel_height < 0 or (kind == "foot" and heel_height != 0):
        raise InputError(f"{name}: heel height must be >= 0 mm (0 for a foot), got {heel_height}")
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    w = vertex_areas(v, f)
    rot = coarse_rotation(v, w)
    o = (w[:, None] * v).sum(0) / w.sum()
    it = 0
    fine = None
    for it in range(1, MAX_ITERATIONS + 1):
        p = (v - o) @ rot.T
        fine = _fine_step(p, w, f, heel_height)
        d = _rot(2, fine.yaw) @ _rot(1, fine.pitch) @ _rot(0, fine.roll)
        rot = d @ rot
        change = np.degrees(np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1)))
        log.debug("%s: iteration %d, rotation change %.4f deg", name, it, change)
        if change < CONVERGED_DEG:
            break
    else:
        log.warning("%s: alignment did not converge in %d iterations", name, MAX_ITERATIONS)
    p = (v - o) @ rot.T
    fine = _fine_step(p, w, f, heel_height)
    # translations: pternion x = 0, axis y = 0, sole (last: tread) z = 0
    ty = -fine.fits["heel_centre"][1]
    tz = -(
        fine.fits["tread_low"][2]
        if kind == "last"
        else min(fine.fits["heel_low"][2], fine.fits["tread_low"][2])
    )
    q = p + np.array([0.0, ty, tz])
    heel = q[:, 2] < PTERNION_MAX_Z
    back = heel & (q[:, 0] < q[heel, 0].min() + 2 * EXTREME_BAND_MM)
    ptern = robust_extreme(q[back], w[back], 0, -1.0)
    shift = np.array([-ptern[0], ty, tz])
    q = q + np.array([-ptern[0], 0.0, 0.0])
    fits = {
        k: (np.asarray(val) + shift if np.ndim(val) == 1 else val) for k, val in fine.fits.items()
    }
    fits["pternion"] = ptern + np.array([-ptern[0], 0.0, 0.0])
    length = float(fits["toe_tip"][0])
    notes = []
    score = side_score(q, w, length)
    if side is None:
        if abs(score) < SIDE_MIN_SCORE:
            notes.append(f"side uncertain (score {score:+.2f}); taken as right (pass --side)")
            log.warning("%s: %s", name, notes[-1])
        side_out = "left" if score <= -SIDE_MIN_SCORE else "right"
    else:
        side_out = side
        notes.append(f"side given: {side} (detected score {score:+.2f})")
    mirror = np.diag([1.0, -1.0 if side_out == "left" else 1.0, 1.0])
    if side_out == "left":
        notes.append("left model mirrored into the right-foot frame (y -> -y)")
        fits = {
            k: (np.asarray(val) * [1, -1, 1] if np.ndim(val) == 1 else val)
            for k, val in fits.items()
        }
    r_full = mirror @ rot
    matrix = np.eye(4)
    matrix[:3, :3] = r_full
    matrix[:3, 3] = mirror @ (-rot @ o + shift)
    return Frame(
        matrix=matrix,
        side=side_out,
        mirrored=side_out == "left",
        side_score=score if side is None else float("nan"),
        kind=kind,
        heel_height=float(heel_height),
        length=length,
        iterations=it,
        fits=fits,
        notes=notes,
    )
