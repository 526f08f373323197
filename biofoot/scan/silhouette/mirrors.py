"""Self-calibration of one camera and two planar mirrors from silhouettes alone (after
Forbes, Nicolls, de Jager, Voigt 2006, "Shape-from-silhouette with two mirrors and an
uncalibrated camera").

One image shows five silhouettes: the object ``O`` and its reflections ``V1 = R1 O``,
``V2 = R2 O``, ``V12 = R1 R2 O`` and ``V21 = R2 R1 O`` (``R_i``: reflection in mirror ``i``).
Each is the object seen by a camera ``P M_k`` (``M_k`` the reflection or rotation), so the
one image is five calibrated views once ``P`` and the mirrors are known.

1. **Epipoles from bitangents.** Two views related by a single reflection are
   auto-epipolar: their epipole is the vanishing point of the mirror normal, and the two
   outer common tangent lines of the two silhouettes pass through it. ``(O, V1)`` and
   ``(V2, V12)`` are related by mirror 1 (four lines meet at ``e1``), ``(O, V2)`` and
   ``(V1, V21)`` by mirror 2 (``e2``), ``(V1, V12)`` by the image of mirror 2 in mirror 1
   (``e3``) and ``(V2, V21)`` by the image of mirror 1 in mirror 2 (``e4``). Which silhouette
   is which is found by trying every assignment: the right one makes the four lines of ``e1``
   and of ``e2`` concurrent and the four epipoles collinear (the horizon: every normal is
   perpendicular to the hinge).
2. **Mirror angle and focal length in closed form.** The normals of the four planes are
   equally spaced by the angle ``theta`` between the mirrors, so the cross-ratio of
   ``e3, e1, e2, e4`` on the horizon is ``4 c^2 / (4 c^2 - 1)`` with ``c = cos theta``. With
   the principal point at the image centre, the angle between the rays to two epipoles is
   the angle between their normals: a quadratic in ``f^2`` per pair.
3. **Camera pose about the hinge** (the one remaining unknown up to scale): a scan of the
   camera's angle in the wedge on the epipolar-tangency cost of all ten silhouette pairs.
4. **Levenberg-Marquardt** (``scipy.optimize.least_squares(method="lm")``) of focal length,
   hinge direction, mirror directions, opening and camera angle on the same cost: for every
   pair, the tangent line from the epipole to one silhouette, transferred to the other view,
   must touch the other silhouette (distances in px).

The result is up to scale: lengths are in units of the camera's distance from the hinge,
``scale`` converts them to mm.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.camera import Camera

log = logging.getLogger(__name__)

#: view names, in the order of :attr:`MirrorCalibration.cameras`
VIEWS = ("object", "mirror1", "mirror2", "mirror12", "mirror21")
#: silhouette pairs related by one reflection, per epipole (e1: mirror 1, e2: mirror 2,
#: e3: mirror 2 seen in mirror 1, e4: mirror 1 seen in mirror 2)
MIRROR_PAIRS = {"e1": ((0, 1), (2, 3)), "e2": ((0, 2), (1, 4)), "e3": ((1, 3),), "e4": ((2, 4),)}
PAIRS = tuple(itertools.combinations(range(5), 2))


@dataclass(frozen=True)
class Outline:
    """A silhouette's convex outline in normalised image coordinates.

    Attributes
    ----------
    hull : (n, 2) float, vertices ``(u - cx, v - cy) / s`` of the convex hull, counter-clockwise
    centroid : (2,) float, normalised
    """

    hull: np.ndarray
    centroid: np.ndarray


@dataclass(frozen=True)
class MirrorCalibration:
    """Recovered camera, mirrors and the five views (camera frame, unit = distance of the
    camera centre from the hinge).

    Attributes
    ----------
    focal_px : float
    opening_deg : float, dihedral angle of the mirror wedge
    axis : (3,) unit hinge direction (camera frame)
    axis_point : (3,) the hinge's point nearest the camera centre
    normals : (2, 3) mirror normals pointing into the wedge
    epipoles_px : dict name -> (3,) homogeneous image point (px, last coordinate 1 where
        finite)
    rms_px : float, RMS epipolar-tangency residual after refinement
    initial : dict, the closed-form estimates (focal_px, opening_deg) before refinement
    """

    focal_px: float
    opening_deg: float
    axis: np.ndarray
    axis_point: np.ndarray
    normals: np.ndarray
    epipoles_px: dict
    rms_px: float
    initial: dict
    size: tuple[int, int]
    principal: tuple[float, float] | None = None

    @property
    def K(self) -> np.ndarray:
        cx, cy = principal_point(self.size, self.principal)
        return np.array([[self.focal_px, 0, cx], [0, self.focal_px, cy], [0, 0, 1]])

    def transforms(self, scale: float = 1.0) -> list[np.ndarray]:
        """``4 x 4`` maps ``M_k`` (camera frame, lengths times ``scale``) of the five views."""
        return _transforms(self.normals, self.axis_point * scale)

    def frame(self, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The mirror frame: ``x_cam = R @ X + t`` for ``X`` with its origin on the hinge at
        the camera's height, z along the hinge (up in the image), x towards the camera."""
        z = self.axis if self.axis[1] <= 0 else -self.axis  # image y runs down
        x = -self.axis_point / np.linalg.norm(self.axis_point)
        y = np.cross(z, x)
        return np.column_stack([x, y, z]), self.axis_point * scale

    def cameras(self, scale: float = 1.0) -> list[Camera]:
        """The five views as cameras in the mirror frame (mm with ``scale`` mm per unit);
        reflected views have a left-handed rotation (``det R = -1``)."""
        R0, t0 = self.frame(scale)
        out = []
        for M in self.transforms(scale):
            R = M[:3, :3] @ R0
            t = M[:3, :3] @ t0 + M[:3, 3]
            out.append(Camera(self.K, self.size, R, t))
        return out


def principal_point(size, principal=None) -> tuple[float, float]:
    """The principal point (px): given, or the image centre ``((w - 1) / 2, (h - 1) / 2)``."""
    if principal is not None:
        return float(principal[0]), float(principal[1])
    return (size[0] - 1) / 2, (size[1] - 1) / 2


def _transforms(normals: np.ndarray, point: np.ndarray) -> list[np.ndarray]:
    refl = []
    for n in normals:
        T = np.eye(4)
        T[:3, :3] -= 2 * np.outer(n, n)
        T[:3, 3] = 2 * n * (n @ point)
        refl.append(T)
    r1, r2 = refl
    return [np.eye(4), r1, r2, r1 @ r2, r2 @ r1]


# -- outlines and tangents ----------------------------------------------------------------


def outlines(
    image: np.ndarray,
    threshold: float,
    *,
    min_area_px: int = 200,
    where: str = "image",
    principal: tuple[float, float] | None = None,
) -> tuple[list[Outline], np.ndarray, list[np.ndarray]]:
    """The five largest silhouettes of a bright object and its reflections on a dark ground.

    Parameters
    ----------
    image : (rows, cols) or (rows, cols, 3) uint8 / uint16
    threshold : fraction of full scale of the brightest channel
    min_area_px : smaller blobs are noise
    principal : principal point (px) the normalised coordinates are centred on (default:
        the image centre)

    Returns
    -------
    outlines : five :class:`Outline` (sub-pixel iso-contour at the threshold, convex hull)
    labels : (rows, cols) int, component index 0..4 per pixel (-1 background)
    contours : the sub-pixel outline of each, ``(n, 2)`` px (u, v)

    Raises
    ------
    InputError
        Fewer than five silhouettes (names ``where`` and the count found).
    """
    import cv2
    from scipy.spatial import ConvexHull
    from skimage.measure import find_contours

    img = np.asarray(image)
    full = 255.0 if img.dtype == np.uint8 else 65535.0 if img.dtype == np.uint16 else 1.0
    g = (img.max(axis=2) if img.ndim == 3 else img).astype(np.float64) / full
    g = cv2.GaussianBlur(g, (0, 0), 0.7)
    m = (g > threshold).astype(np.uint8)
    _, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    big = np.nonzero(areas >= min_area_px)[0] + 1
    if len(big) < 5:
        raise InputError(
            f"{where}: found {len(big)} silhouette(s) of >= {min_area_px} px, expected five "
            "(the object and its four reflections in two mirrors); "
            f"areas {sorted(areas.tolist(), reverse=True)[:6]} px"
        )
    if len(big) > 5:
        log.info("%s: %d blobs, keeping the five largest", where, len(big))
    big = big[np.argsort(-areas[big - 1], kind="stable")[:5]]
    h, w = g.shape
    (cx, cy), s = principal_point((w, h), principal), float(max(w, h))
    out, labels, contours = [], np.full(lab.shape, -1), []
    for k, c in enumerate(big):
        sel = lab == c
        if sel[0].any() or sel[-1].any() or sel[:, 0].any() or sel[:, -1].any():
            raise InputError(f"{where}: silhouette {k} touches the image border (cut off)")
        labels[sel] = k
        ys, xs = np.nonzero(sel)
        y0, y1, x0, x1 = ys.min() - 2, ys.max() + 3, xs.min() - 2, xs.max() + 3
        patch = np.where(
            cv2.dilate(sel.astype(np.uint8), np.ones((5, 5), np.uint8))[y0:y1, x0:x1] > 0,
            g[y0:y1, x0:x1],
            0.0,
        )
        cs = find_contours(patch, threshold)
        pts = np.vstack(cs)[:, ::-1] + [x0, y0]
        contours.append(pts)
        q = (pts - [cx, cy]) / s
        hv = q[ConvexHull(q).vertices]
        out.append(Outline(hv, q.mean(axis=0)))
    return out, labels, contours


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def tangents(e: np.ndarray, o: Outline) -> tuple[np.ndarray, np.ndarray]:
    """The two tangent lines from the homogeneous point ``e`` to an outline.

    Returns
    -------
    points : (2, 3) homogeneous tangent points (hull vertices)
    lines : (2, 3) lines ``e x point``, each scaled to a unit normal
    """
    e = e / np.linalg.norm(e)
    sgn = 1.0 if e[2] >= 0 else -1.0
    vc = sgn * (e[2] * o.centroid - e[:2])
    vp = sgn * (e[2] * o.hull - e[:2])
    ang = np.arctan2(vc[0] * vp[:, 1] - vc[1] * vp[:, 0], vp @ vc)
    i, j = int(np.argmin(ang)), int(np.argmax(ang))
    pts = np.column_stack([o.hull[[i, j]], np.ones(2)])
    lines = np.cross(e, pts)
    return pts, lines / np.linalg.norm(lines[:, :2], axis=1, keepdims=True)


def outer_bitangents(a: Outline, b: Outline) -> np.ndarray:
    """``(2, 3)`` lines (unit normals) touching both outlines with both on one side: the
    bridges of the convex hull of their union."""
    from scipy.spatial import ConvexHull

    pts = np.vstack([a.hull, b.hull])
    tag = np.r_[np.zeros(len(a.hull)), np.ones(len(b.hull))]
    v = ConvexHull(pts).vertices
    t = tag[v]
    k = np.nonzero(t != np.roll(t, -1))[0]
    if len(k) != 2:
        raise InputError("two silhouettes overlap (their convex outlines intersect)")
    p = np.column_stack([pts[v[k]], np.ones(2)])
    q = np.column_stack([pts[v[(k + 1) % len(v)]], np.ones(2)])
    lines = np.cross(p, q)
    return lines / np.linalg.norm(lines[:, :2], axis=1, keepdims=True)


def _meet(lines: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares common point (unit homogeneous) of lines and the smallest singular
    value (0: concurrent)."""
    _, s, vt = np.linalg.svd(lines)
    return vt[-1], float(s[-1])


def labellings(outl: list[Outline], keep: int = 4) -> list[tuple[tuple[int, ...], dict, float]]:
    """Which silhouette is which view, and the four mirror epipoles from bitangent lines.

    Every assignment of the outlines to :data:`VIEWS` is scored by the concurrency of the
    four bitangents of ``e1`` and of ``e2`` and the collinearity of the four epipoles.

    Returns
    -------
    The ``keep`` best ``(order, epipoles, score)`` (wrong assignments can score better than
    the right one: :func:`calibrate` keeps only physical rigs): ``order`` the outline index
    of each view,
    ``epipoles`` name -> (3,) unit homogeneous point (normalised coordinates).
    """
    bit = {}
    for i, j in itertools.combinations(range(5), 2):
        bit[i, j] = bit[j, i] = outer_bitangents(outl[i], outl[j])
    found = []
    for perm in itertools.permutations(range(5)):
        # mirror 1 <-> 2 relabels the same solution: mirror 1's reflection lies left
        if outl[perm[1]].centroid[0] > outl[perm[2]].centroid[0]:
            continue
        eps, score = {}, 0.0
        for name, pairs in MIRROR_PAIRS.items():
            lines = np.vstack([bit[perm[a], perm[b]] for a, b in pairs])
            eps[name], r = _meet(lines)
            score += r
        _, s, _ = np.linalg.svd(np.vstack([eps[k] for k in ("e3", "e1", "e2", "e4")]))
        found.append((perm, eps, score + s[-1]))
    found.sort(key=lambda x: x[2])
    return found[:keep]


def closed_form(eps: dict) -> tuple[float, float]:
    """Angle between the mirror planes (degrees, in (0, 90], modulo the supplement) from the
    cross-ratio of the four epipoles, and the focal length (normalised units) from the
    angles between their rays.

    Raises
    ------
    InputError
        When the cross-ratio admits no angle or no focal length is positive.
    """
    E = np.vstack([eps[k] for k in ("e3", "e1", "e2", "e4")])
    E = E / np.linalg.norm(E, axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(E)
    x = E @ vt[:2].T  # 1-D homogeneous coordinates on the horizon

    def det(i, j):
        return x[i, 0] * x[j, 1] - x[i, 1] * x[j, 0]

    cr = det(0, 2) * det(1, 3) / (det(1, 2) * det(0, 3))
    c2 = cr / (4 * (cr - 1))
    if not 0 < c2 < 1:
        raise InputError(
            f"the four mirror epipoles give cross-ratio {cr:.4g}: no mirror angle "
            "(are the five silhouettes the object and its reflections in two mirrors?)"
        )
    theta = np.arccos(np.sqrt(c2))
    steps = {(0, 1): 1, (1, 2): 1, (2, 3): 1, (0, 2): 2, (1, 3): 2, (0, 3): 3}
    cands = []
    for (i, j), k in steps.items():
        cc = np.cos(k * theta) ** 2
        a, b = E[i, :2] @ E[j, :2], E[i, 2] * E[j, 2]
        p1, w1 = E[i, :2] @ E[i, :2], E[i, 2] ** 2
        p2, w2 = E[j, :2] @ E[j, :2], E[j, 2] ** 2
        r = np.roots(
            [b * b - cc * w1 * w2, 2 * a * b - cc * (p1 * w2 + p2 * w1), a * a - cc * p1 * p2]
        )
        cands += [float(v.real) for v in r if abs(v.imag) < 1e-12 and v.real > 0]
    if not cands:
        raise InputError("the mirror epipoles admit no positive focal length")

    def cost(F):
        err = 0.0
        for (i, j), k in steps.items():
            ri, rj = np.r_[E[i, :2], E[i, 2] * np.sqrt(F)], np.r_[E[j, :2], E[j, 2] * np.sqrt(F)]
            cosang = abs(ri @ rj) / np.linalg.norm(ri) / np.linalg.norm(rj)
            err += (np.arccos(min(1.0, cosang)) - np.arccos(abs(np.cos(k * theta)))) ** 2
        return err

    F = min(cands, key=cost)
    return float(np.degrees(theta)), float(np.sqrt(F))


# -- the parametric rig and its epipolar-tangency cost ------------------------------------


def _basis(a):
    """Two unit vectors spanning the plane perpendicular to ``a`` (a fixed construction)."""
    h = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    u = _unit(np.cross(a, h))
    return u, np.cross(a, u)


def _geometry(p):
    """Parameters ``[f, axis polar, axis azimuth, beta1, opening, gamma]`` (normalised focal,
    radians) -> focal, axis, axis point, inward normals."""
    f, ta, pa, b1, th, ga = p
    a = np.array([np.sin(ta) * np.cos(pa), np.sin(ta) * np.sin(pa), np.cos(ta)])
    u, v = _basis(a)
    m1 = np.cos(b1) * u + np.sin(b1) * v
    m2 = np.cos(b1 + th) * u + np.sin(b1 + th) * v
    n1, n2 = np.cross(a, m1), np.cross(m2, a)
    point = -(np.cos(ga) * u + np.sin(ga) * v)
    n = np.vstack([n1, n2]) * np.sign(th)  # a negative opening runs clockwise
    return f, a, point, n


def _projections(p):
    f, _, point, n = _geometry(p)
    Ms = np.stack(_transforms(n, point))
    Ps = np.diag([f, f, 1.0]) @ Ms[:, :3]  # (5, 3, 4)
    A, t = Ms[:, :3, :3], Ms[:, :3, 3]
    Cs = np.concatenate([-np.einsum("kji,kj->ki", A, t), np.ones((5, 1))], axis=1)
    return Ps, Cs


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of ``(..., 3)`` arrays (np.cross is slow on small arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _tangents_all(E: np.ndarray, outl: list[Outline]):
    """Tangent points and lines from ``E[a, b]`` (epipole of view b in view a) to outline a,
    for every ordered pair (vectorised :func:`tangents`): dicts keyed by ``(a, b)``."""
    tp, tl = {}, {}
    for a in range(5):
        o = outl[a]
        bs = [b for b in range(5) if b != a]
        e = E[a, bs]
        e = e / np.sqrt((e * e).sum(axis=1))[:, None]
        sgn = np.where(e[:, 2] >= 0, 1.0, -1.0)[:, None]
        vc = sgn * (e[:, 2:3] * o.centroid - e[:, :2])  # (4, 2)
        vp = sgn[:, None] * (e[:, None, 2:3] * o.hull[None] - e[:, None, :2])  # (4, n, 2)
        cr = vc[:, None, 0] * vp[..., 1] - vc[:, None, 1] * vp[..., 0]
        dt = np.einsum("bnk,bk->bn", vp, vc)
        ang = np.arctan2(cr, dt)
        ij = np.stack([ang.argmin(axis=1), ang.argmax(axis=1)], axis=1)  # (4, 2)
        pts = np.concatenate([o.hull[ij], np.ones((4, 2, 1))], axis=2)  # (4, 2, 3)
        lines = _cross(e[:, None, :], pts)
        lines = lines / np.hypot(lines[..., 0], lines[..., 1])[..., None]
        for q, b in enumerate(bs):
            tp[a, b], tl[a, b] = pts[q], lines[q]
    return tp, tl


def _residuals(p, outl: list[Outline]) -> np.ndarray:
    Ps, Cs = _projections(p)
    E = np.einsum("aij,bj->abi", Ps, Cs)
    tp, tl = _tangents_all(E, outl)
    pinv_t = np.linalg.pinv(np.transpose(Ps, (0, 2, 1)))  # (5, 3, 4): l' from a plane
    res = np.empty((len(PAIRS), 2, 2))
    for q, (j, k) in enumerate(PAIRS):
        for r, (a, b) in enumerate(((j, k), (k, j))):
            lt = (pinv_t[b] @ (tl[a, b] @ Ps[a]).T).T  # a's tangent planes seen in b
            lt = lt / np.hypot(lt[:, 0], lt[:, 1])[:, None]
            d = lt @ tp[b, a].T  # d[i, m]: distance of b's tangent point m from line i
            if d[0, 0] ** 2 + d[1, 1] ** 2 <= d[0, 1] ** 2 + d[1, 0] ** 2:
                res[q, r] = d[0, 0], d[1, 1]
            else:
                res[q, r] = d[0, 1], d[1, 0]
    return res.ravel()


def _depth(p, ordered: list[Outline]) -> float:
    """Depth (camera z) of the object's centroid triangulated linearly from the five views."""
    return float(_triangulate(p, ordered)[2])


_PATHS = ((), (0,), (1,), (0, 1), (1, 0))  # mirrors met by the camera ray, camera side first


def _triangulate(p, ordered: list[Outline]) -> np.ndarray:
    Ps, _ = _projections(p)
    rows = []
    for P, o in zip(Ps, ordered, strict=True):
        rows += [o.centroid[0] * P[2] - P[0], o.centroid[1] * P[2] - P[1]]
    X = np.linalg.svd(np.asarray(rows))[2][-1]
    return X[:3] / X[3]


def physical(p, ordered: list[Outline]) -> bool:
    """Whether a solution can be a real rig: the object (its triangulated centroid) in front
    of the camera and inside the wedge, and the ray to every reflected copy meeting the
    mirror half-planes in that view's order (a camera sees a reflection only through the
    mirror itself). Wrong assignments of the silhouettes often fit the tangencies of a
    narrower wedge but fail this."""
    _, a, point, n = _geometry(p)
    X = _triangulate(p, ordered)
    if X[2] <= 0:
        return False
    m = [_unit(np.cross(n[0], a)), _unit(np.cross(a, n[1]))]  # half-plane directions
    m = [mi if mi @ (X - point) > 0 else -mi for mi in m]
    if not all(ni @ (X - point) > 0 for ni in n):
        return False
    for M, path in zip(_transforms(n, point), _PATHS, strict=True):
        if not path:
            continue
        start, end = np.zeros(3), M[:3, :3] @ X + M[:3, 3]
        for i in path:
            seg = end - start
            den = seg @ n[i]
            if abs(den) < 1e-12:
                return False
            s = (point - start) @ n[i] / den
            q = start + s * seg
            if not (0 < s < 1 and (q - point) @ m[i] >= 0):
                return False
            end = end - 2 * n[i] * ((end - point) @ n[i])
            start = q
    return True


def _refine(ordered: list[Outline], eps: dict, f0: float, gamma_steps: int, refine=True):
    """Start values from the epipoles at ``f0`` (four wedge choices, a scan of the camera's
    angle in the wedge), then Levenberg-Marquardt on the tangency residuals."""
    from scipy.optimize import least_squares

    n_obs = [_unit(np.r_[eps[k][:2], eps[k][2] * f0]) for k in ("e1", "e2")]
    a = _unit(np.cross(n_obs[0], n_obs[1]))
    ta, pa = np.arccos(np.clip(a[2], -1, 1)), np.arctan2(a[1], a[0])
    u, v = _basis(a)
    psi = [np.arctan2(np.cross(a, n) @ v, np.cross(a, n) @ u) for n in n_obs]
    best = None
    for b1, b2 in itertools.product((psi[0], psi[0] + np.pi), (psi[1], psi[1] + np.pi)):
        th = (b2 - b1 + np.pi) % (2 * np.pi) - np.pi
        for g in np.linspace(0.03, 0.97, gamma_steps):
            p = _in_front(np.array([f0, ta, pa, b1, th, b1 + g * th]), ordered)
            if not physical(p, ordered):
                continue
            c = float(np.sum(_residuals(p, ordered) ** 2))
            if best is None or c < best[0]:
                best = (c, p)
    if not refine or best is None:
        return best
    sol = least_squares(_residuals, best[1], args=(ordered,), method="lm", x_scale="jac")
    sol.x = _in_front(sol.x, ordered)
    return sol


def _in_front(p, ordered):
    """The solution with the object in front of the camera (the point reflection of the
    whole rig through the camera centre gives the same images)."""
    if _depth(p, ordered) < 0:
        p = p.copy()
        p[3] += np.pi
        p[5] += np.pi
    return p


def calibrate(
    outl: list[Outline],
    size: tuple[int, int],
    *,
    gamma_steps: int = 12,
    labellings_tried: int = 6,
    principal: tuple[float, float] | None = None,
):
    """Focal length, mirrors and the five views from five outlines (see the module text).

    Parameters
    ----------
    outl : five outlines from :func:`outlines` (any order)
    size : (width, height) px of the image
    principal : the principal point (px) the outlines were normalised with (default: the
        image centre)

    Returns
    -------
    calibration : :class:`MirrorCalibration`
    order : outline index of each view in :data:`VIEWS`
    """
    s = float(max(size))
    starts = []
    for order, eps, score in labellings(outl, keep=labellings_tried):
        try:
            theta0, f0 = closed_form(eps)
        except InputError as exc:
            log.info("labelling %s: %s", order, exc)
            continue
        start = _refine([outl[i] for i in order], eps, f0, gamma_steps, refine=False)
        if start is None:
            log.info("labelling %s: no physical rig (closed-form angle %.2f deg)", order, theta0)
            continue
        starts.append((start[0], order, eps, score, theta0, f0))
    if not starts:
        raise InputError(
            "no assignment of the five silhouettes to the object and its reflections fits "
            "a real two-mirror rig (object inside the wedge, reflections seen through the "
            "mirrors)"
        )
    _, order, eps, score, theta0, f0 = min(starts, key=lambda x: x[0])
    ordered = [outl[i] for i in order]
    sol = _refine(ordered, eps, f0, gamma_steps)
    log.info(
        "labelling %s: closed form f = %.1f px, angle %.2f deg; refined rms %.3g px",
        order,
        f0 * s,
        theta0,
        np.sqrt(np.mean(sol.fun**2)) * s,
    )
    p = sol.x
    if not physical(p, ordered):
        log.warning("the refined two-mirror rig fails the visibility check")
    f, axis, point, normals = _geometry(p)
    normals = normals * np.sign(normals @ -point)[:, None]  # into the wedge: camera side
    opening = abs(np.degrees(p[4])) % 360
    rms = float(np.sqrt(np.mean(sol.fun**2))) * s
    # epipoles in px: the vanishing points of the four plane normals
    cx, cy = principal_point(size, principal)
    K = np.array([[f * s, 0, cx], [0, f * s, cy], [0, 0, 1]])
    n_21 = normals[1] - 2 * (normals[1] @ normals[0]) * normals[0]  # mirror 2 seen in mirror 1
    n_12 = normals[0] - 2 * (normals[0] @ normals[1]) * normals[1]  # mirror 1 seen in mirror 2
    eps_px = {}
    for name, n in (("e1", normals[0]), ("e2", normals[1]), ("e3", n_21), ("e4", n_12)):
        e = K @ n
        eps_px[name] = e / e[2] if abs(e[2]) > 1e-9 * np.abs(e).max() else e / np.linalg.norm(e)
    cal = MirrorCalibration(
        focal_px=float(f * s),
        opening_deg=float(opening),
        axis=axis,
        axis_point=point,
        normals=normals,
        epipoles_px=eps_px,
        rms_px=rms,
        initial={"focal_px": float(f0 * s), "mirror_angle_deg": theta0, "score": score},
        size=(int(size[0]), int(size[1])),
        principal=None if principal is None else principal_point(size, principal),
    )
    return cal, order


# -- two snapshots: ten views -------------------------------------------------------------


def wedge_frame(cal: MirrorCalibration) -> tuple[np.ndarray, np.ndarray]:
    """The wedge frame of a snapshot: origin on the hinge at the camera's height, z up the
    hinge, x along the wedge's bisector (the same for every snapshot of one rig, up to the
    shift along the hinge); ``x_cam = R @ X + t`` (unit lengths)."""
    R0, t0 = cal.frame()
    xc, z = R0[:, 0], R0[:, 2]
    ms = []
    for n in cal.normals:
        m = _unit(np.cross(z, n))
        ms.append(m if m @ xc > 0 else -m)  # the half-planes' directions: camera side
    b = _unit(ms[0] + ms[1])
    return np.column_stack([b, np.cross(z, b), z]), t0


def _snapshot_cameras(cal, R, t, sigma, dz):
    """The five cameras of a snapshot as (R, t) in the common wedge frame (mm):
    ``x_cam = R_w (X - dz e_z) + sigma t_w``, then each view's reflection or rotation."""
    out = []
    shift = np.array([0.0, 0.0, dz])
    for M in cal.transforms(sigma):
        A, bk = M[:3, :3], M[:3, 3]
        out.append((A @ R, A @ (sigma * t - R @ shift) + bk))
    return out


def _normalised_P(cal, Rt):
    f = cal.focal_px / float(max(cal.size))
    return [np.diag([f, f, 1.0]) @ np.column_stack([R, t]) for R, t in Rt]


def _cross_residuals(x, cal0, cams0, cal1, R1, t1, sigma0, out0, out1):
    rho, dz = np.exp(x[0]), x[1] * sigma0
    P0 = _normalised_P(cal0, cams0)
    P1 = _normalised_P(cal1, _snapshot_cameras(cal1, R1, t1, sigma0 * rho, dz))
    C0 = [np.linalg.svd(P)[2][-1] for P in P0]
    C1 = [np.linalg.svd(P)[2][-1] for P in P1]
    pinv0 = [np.linalg.pinv(P.T) for P in P0]
    pinv1 = [np.linalg.pinv(P.T) for P in P1]
    res = []
    for a in range(5):
        for b in range(5):
            pa, la = tangents(P0[a] @ C1[b], out0[a])
            pb, lb = tangents(P1[b] @ C0[a], out1[b])
            for lines, Ps, pinv_d, pts in ((la, P0[a], pinv1[b], pb), (lb, P1[b], pinv0[a], pa)):
                lt = (pinv_d @ (lines @ Ps).T).T
                lt = lt / np.hypot(lt[:, 0], lt[:, 1])[:, None]
                d = lt @ pts.T
                if d[0, 0] ** 2 + d[1, 1] ** 2 <= d[0, 1] ** 2 + d[1, 0] ** 2:
                    res += [d[0, 0], d[1, 1]]
                else:
                    res += [d[0, 1], d[1, 0]]
    return np.asarray(res)


def _centroid(cal, Rt, outl):
    """The object's centroid triangulated linearly from silhouette centroids."""
    rows = []
    for P, o in zip(_normalised_P(cal, Rt), outl, strict=True):
        rows += [o.centroid[0] * P[2] - P[0], o.centroid[1] * P[2] - P[1]]
    X = np.linalg.svd(np.asarray(rows))[2][-1]
    return X[:3] / X[3]


def merge(
    cals: list[MirrorCalibration], outlines: list[list[Outline]], sigma0: float
) -> tuple[list[Camera], dict]:
    """Ten views from two snapshots of the same mirrors and object (the camera moved).

    Each snapshot fixes its cameras relative to the mirrors (the wedge frame: hinge and
    bisector) up to its own unit of length and a shift along the hinge (its camera's
    height). The first snapshot's unit is ``sigma0`` mm; the second's scale ratio and shift
    come from the epipolar tangencies of the 25 pairs of views across the snapshots (start:
    the triangulated silhouette centroids; then Levenberg-Marquardt).

    Parameters
    ----------
    cals : two calibrations (:func:`calibrate`)
    outlines : each snapshot's five outlines in view order (:data:`VIEWS`)
    sigma0 : mm per unit of the first snapshot (its camera's distance from the hinge)

    Returns
    -------
    cameras : ten cameras (each snapshot's five, in view order) in the first snapshot's
        wedge frame, mm
    info : scale ratio, hinge shift (mm), cross-snapshot tangency RMS (px), the start
    """
    from scipy.optimize import least_squares

    (R0, t0), (R1, t1) = wedge_frame(cals[0]), wedge_frame(cals[1])
    cams0 = _snapshot_cameras(cals[0], R0, t0, sigma0, 0.0)
    X0 = _centroid(cals[0], cams0, outlines[0])
    X1 = _centroid(cals[1], _snapshot_cameras(cals[1], R1, t1, 1.0, 0.0), outlines[1])
    rho0 = np.linalg.norm(X0[:2]) / np.linalg.norm(X1[:2]) / sigma0
    dz0 = (X0[2] - X1[2] * sigma0 * rho0) / sigma0
    args = (cals[0], cams0, cals[1], R1, t1, sigma0, outlines[0], outlines[1])
    x0 = np.array([np.log(rho0), dz0])
    sol = least_squares(_cross_residuals, x0, args=args, method="lm", x_scale="jac")
    rho, dz = float(np.exp(sol.x[0])), float(sol.x[1] * sigma0)
    cams1 = _snapshot_cameras(cals[1], R1, t1, sigma0 * rho, dz)
    cameras = [Camera(cals[0].K, cals[0].size, R, t) for R, t in cams0]
    cameras += [Camera(cals[1].K, cals[1].size, R, t) for R, t in cams1]
    info = {
        "scale_ratio": rho,
        "hinge_shift_mm": dz,
        "start": {"scale_ratio": float(rho0), "hinge_shift_mm": float(dz0 * sigma0)},
        "cross_tangency_rms_px": float(np.sqrt(np.mean(sol.fun**2))) * float(max(cals[0].size)),
    }
    return cameras, info
