"""The foot frame: plantar support (insole) plane, leg axis, forward and medial directions.

Everything is found from named bones and the skin as scanned, in patient mm; nothing assumes the
foot stands flat on the CT table. The support plane passes through the lowest skin points under
the heel (calcaneus) and under the first and fifth metatarsal heads, so a plantar-flexed foot
(the shared VHF feet) gets an oblique plane that follows the foot as scanned. The leg axis is the
principal axis of the tibia, pointing up (from the talus to the tibia).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError

#: Bones the frame is built from.
FRAME_BONES = ("calcaneus", "talus", "tibia", "metatarsal_1", "metatarsal_5")
#: Radius (mm) around a landmark within which the lowest skin point is searched.
SEARCH_RADIUS_MM = 18.0


@dataclass(frozen=True)
class FootFrame:
    """Orthonormal foot frame in patient mm.

    Attributes
    ----------
    origin : (3,) float
        A point of the support plane (under the heel), mm.
    up : (3,) float
        Unit normal of the support plane, pointing into the foot.
    forward : (3,) float
        Unit vector in the plane from the heel towards the metatarsal heads.
    medial : (3,) float
        Unit vector in the plane towards the big-toe side.
    leg_axis : (3,) float
        Unit tibial axis pointing up the leg.
    landmarks : dict
        name -> (3,) mm: heel, mt1_head, mt5_head support points; achilles insertion etc.
    """

    origin: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    medial: np.ndarray
    leg_axis: np.ndarray
    landmarks: dict

    def height(self, points: np.ndarray) -> np.ndarray:
        """Height (n,) mm of points above the support plane."""
        return (np.asarray(points, float) - self.origin) @ self.up

    def to_local(self, points: np.ndarray) -> np.ndarray:
        """Points (n, 3) in (forward, medial, up) coordinates, mm, origin under the heel."""
        basis = np.stack([self.forward, self.medial, self.up], axis=1)
        return (np.asarray(points, float) - self.origin) @ basis


def require_bones(names, needed, what: str) -> None:
    """Raise InputError naming every bone in ``needed`` that is missing from ``names``."""
    missing = [n for n in needed if n not in names]
    if missing:
        raise InputError(
            f"{what} needs bone(s) {', '.join(missing)}, missing from the segmentation "
            f"(present: {', '.join(sorted(names)) or 'none'})"
        )


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if n == 0:
        raise InputError("degenerate foot frame: zero-length direction")
    return v / n


def principal_axis(points: np.ndarray) -> np.ndarray:
    """Unit direction (3,) of largest variance of ``points`` (n, 3)."""
    p = np.asarray(points, float)
    _, _, vt = np.linalg.svd(p - p.mean(axis=0), full_matrices=False)
    return vt[0]


def metatarsal_head(mt, heel_c: np.ndarray) -> np.ndarray:
    """Distal end (3,) of a metatarsal: its vertex farthest from the heel along its long axis."""
    v = np.asarray(mt.vertices)
    ax = principal_axis(v)
    if (v.mean(axis=0) - heel_c) @ ax < 0:
        ax = -ax
    s = (v - v.mean(axis=0)) @ ax
    return v[s >= s.max() - 6.0].mean(axis=0)


def _lowest(skin_v: np.ndarray, centre: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Lowest (along ``up``) skin vertex within :data:`SEARCH_RADIUS_MM` of the line through
    ``centre`` along ``up``."""
    rel = skin_v - centre
    lateral = rel - np.outer(rel @ up, up)
    near = np.linalg.norm(lateral, axis=1) < SEARCH_RADIUS_MM
    if not near.any():
        raise InputError("no skin found under a landmark: is the skin surface the right one?")
    cand = skin_v[near]
    return cand[np.argmin(cand @ up)]


def foot_frame(bones: dict, skin) -> FootFrame:
    """Find the support plane, leg axis and foot directions from named bones and the skin.

    Parameters
    ----------
    bones : dict
        name -> ``trimesh.Trimesh``; needs :data:`FRAME_BONES` (and uses ``fibula`` for the
        lateral side when present).
    skin : trimesh.Trimesh

    Returns
    -------
    FootFrame
    """
    require_bones(bones, FRAME_BONES, "the foot frame (support plane and leg axis)")
    cen = {n: np.asarray(m.vertices).mean(axis=0) for n, m in bones.items()}
    leg = principal_axis(np.asarray(bones["tibia"].vertices))
    if (cen["tibia"] - cen["talus"]) @ leg < 0:
        leg = -leg
    heel_c = cen["calcaneus"]
    heads = {k: metatarsal_head(bones[k], heel_c) for k in ("metatarsal_1", "metatarsal_5")}
    fwd0 = _unit((heads["metatarsal_1"] + heads["metatarsal_5"]) / 2 - heel_c)
    up = _unit(leg - (leg @ fwd0) * fwd0)
    skin_v = np.asarray(skin.vertices)
    # the heel support lies behind the calcaneus centroid (under the tuberosity)
    for _ in range(2):
        pts = {
            "heel": _lowest(skin_v, heel_c - 0.35 * _calc_half_length(bones, fwd0) * fwd0, up),
            "mt1_head": _lowest(skin_v, heads["metatarsal_1"], up),
            "mt5_head": _lowest(skin_v, heads["metatarsal_5"], up),
        }
        n = np.cross(pts["mt1_head"] - pts["heel"], pts["mt5_head"] - pts["heel"])
        n = _unit(n if n @ up > 0 else -n)
        up = n
    # the plane touches the skin at its lowest point among the three
    origin = pts["heel"]
    low = min(pts.values(), key=lambda p: p @ up)
    origin = origin + ((low - origin) @ up) * up
    forward = _unit(fwd0 - (fwd0 @ up) * up)
    medial = np.cross(up, forward)  # right foot: medial; flipped below if the fibula says so
    if "fibula" in cen:
        lateral_dir = cen["fibula"] - cen["tibia"]
        if lateral_dir @ medial > 0:
            medial = -medial
    landmarks = {**pts, **{f"{k}_centre": v for k, v in heads.items()}}
    return FootFrame(origin, up, forward, medial, leg, landmarks)


def _calc_half_length(bones: dict, fwd: np.ndarray) -> float:
    s = np.asarray(bones["calcaneus"].vertices) @ fwd
    return float(s.max() - s.min()) / 2.0


def tilted(frame: FootFrame, skin, tilt_deg: float) -> FootFrame:
    """The support plane rotated by ``tilt_deg`` about the medial axis and moved to touch the skin.

    Positive angles lift the forefoot off the plane (heel strike: the foot dorsiflexed against
    the ground), negative angles lift the heel (push-off).
    """
    if tilt_deg == 0:
        return frame
    t = np.radians(tilt_deg)
    up = _unit(np.cos(t) * frame.up + np.sin(t) * frame.forward)
    forward = _unit(np.cross(frame.medial, up))
    v = np.asarray(skin.vertices)
    low = v[np.argmin(v @ up)]
    return FootFrame(low, up, forward, frame.medial, frame.leg_axis, dict(frame.landmarks))


def frame_to_dict(frame: FootFrame) -> dict:
    """JSON-ready dict of a frame (mm, unit vectors)."""
    return {
        "origin": frame.origin.tolist(),
        "up": frame.up.tolist(),
        "forward": frame.forward.tolist(),
        "medial": frame.medial.tolist(),
        "leg_axis": frame.leg_axis.tolist(),
        "landmarks": {k: np.asarray(v).tolist() for k, v in frame.landmarks.items()},
    }


def frame_from_dict(d: dict) -> FootFrame:
    """Inverse of :func:`frame_to_dict`."""
    a = {k: np.asarray(d[k], float) for k in ("origin", "up", "forward", "medial", "leg_axis")}
    marks = {k: np.asarray(v, float) for k, v in d.get("landmarks", {}).items()}
    return FootFrame(landmarks=marks, **a)
