"""Tendon and ligament attachment points found from bone names and positions; E·A/L springs.

Each spring joins two bone-surface patches (the FE engine couples a spring end to a patch,
RBE3-like). Patch centres are bone vertices chosen in the foot frame: e.g. the plantar fascia
runs from the lowest point of the calcaneal tuberosity (posterior third of the calcaneus) to the
lowest point of each metatarsal head (distal fifth of each metatarsal). Stiffness ``k = E A / L``
with ``L`` the rest length between the patch centres.

Sources (values are linear equivalents used by the foot FE literature):

- plantar fascia E 350 MPa (Wright & Rennels 1964, as used by Cheung et al. 2005,
  J Biomech 38:1045), total cross-section 58.6 mm^2 split over 5 bands (Cheung et al. 2004);
- ligaments E 260 MPa (Siegler et al. 1988, Foot Ankle 8:234, as used by Cheung et al. 2005);
  cross-sections: long plantar 40 mm^2, short plantar 30 mm^2, spring (plantar
  calcaneonavicular) 25 mm^2 — rounded values of the order reported by Siegler et al. 1988
  and used in truss-ligament foot models (documented approximations, not measured here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biofoot.model.frame import FootFrame, require_bones

#: Plantar fascia Young's modulus, MPa (Wright & Rennels 1964; Cheung et al. 2005).
E_FASCIA_MPA = 350.0
#: Plantar fascia total cross-section, mm^2 (Cheung et al. 2004), over 5 bands.
A_FASCIA_TOTAL_MM2 = 58.6
#: Ligament Young's modulus, MPa (Siegler et al. 1988; Cheung et al. 2005).
E_LIGAMENT_MPA = 260.0
#: Ligament cross-sections, mm^2 (approximate, see module docstring).
A_LIGAMENT_MM2 = {"long_plantar": 40.0, "short_plantar": 30.0, "spring": 25.0}
METATARSALS = tuple(f"metatarsal_{i}" for i in range(1, 6))


@dataclass(frozen=True)
class SpringSpec:
    """One axial spring between two bone patches.

    Attributes
    ----------
    name : str
    bone_a, bone_b : str
        Region names of the bones the ends attach to.
    a, b : (3,) float
        Patch centres, mm.
    stiffness : float
        N/mm (E A / L).
    tension_only : bool
    group : str
        ``"fascia"`` or ``"ligament"`` (cases can drop a group).
    source : str
        E, A and where they come from.
    """

    name: str
    bone_a: str
    bone_b: str
    a: np.ndarray
    b: np.ndarray
    stiffness: float
    tension_only: bool
    group: str
    source: str

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.b - self.a))


def _along(frame: FootFrame, v: np.ndarray) -> np.ndarray:
    return (v - frame.origin) @ frame.forward


def lowest_in(mesh, frame: FootFrame, lo: float, hi: float) -> np.ndarray:
    """Lowest vertex (3,) of a bone within the fraction [lo, hi] of its length along forward."""
    v = np.asarray(mesh.vertices)
    s = _along(frame, v)
    t = (s - s.min()) / max(np.ptp(s), 1e-9)
    sel = v[(t >= lo) & (t <= hi)]
    return sel[np.argmin(frame.height(sel))]


def nearest_lowest(mesh, other, frame: FootFrame, radius: float = 12.0) -> np.ndarray:
    """Lowest vertex (3,) of ``mesh`` among those within ``radius`` mm of bone ``other``."""
    from scipy.spatial import cKDTree

    v = np.asarray(mesh.vertices)
    d, _ = cKDTree(np.asarray(other.vertices)).query(v)
    sel = v[d <= max(radius, d.min() + 2.0)]
    return sel[np.argmin(frame.height(sel))]


def _spring(name, ba, bb, a, b, E, A, group, tension_only=True) -> SpringSpec:
    L = float(np.linalg.norm(b - a))
    return SpringSpec(
        name, ba, bb, a, b, E * A / L, tension_only, group, f"E {E} MPa, A {A} mm^2, L {L:.1f} mm"
    )


def foot_springs(bones: dict, frame: FootFrame, *, fascia: bool = True, ligaments: bool = True):
    """Plantar fascia bands and the main plantar ligaments of a foot.

    Parameters
    ----------
    bones : dict
        name -> ``trimesh.Trimesh`` (mm); needs the calcaneus, navicular, cuboid and the five
        metatarsals for the springs asked for.
    frame : FootFrame

    Returns
    -------
    list of SpringSpec
    """
    out: list[SpringSpec] = []
    if fascia:
        require_bones(bones, ("calcaneus", *METATARSALS), "the plantar fascia")
        origin = lowest_in(bones["calcaneus"], frame, 0.0, 0.3)
        area = A_FASCIA_TOTAL_MM2 / len(METATARSALS)
        for i, mt in enumerate(METATARSALS, start=1):
            head = lowest_in(bones[mt], frame, 0.8, 1.0)
            out.append(
                _spring(f"fascia_{i}", "calcaneus", mt, origin, head, E_FASCIA_MPA, area, "fascia")
            )
    if ligaments:
        require_bones(
            bones, ("calcaneus", "cuboid", "navicular", "metatarsal_4"), "the plantar ligaments"
        )
        cal, cub = bones["calcaneus"], bones["cuboid"]
        out.append(
            _spring(
                "long_plantar",
                "calcaneus",
                "metatarsal_4",
                lowest_in(cal, frame, 0.25, 0.5),
                lowest_in(bones["metatarsal_4"], frame, 0.0, 0.25),
                E_LIGAMENT_MPA,
                A_LIGAMENT_MM2["long_plantar"],
                "ligament",
            )
        )
        out.append(
            _spring(
                "short_plantar",
                "calcaneus",
                "cuboid",
                lowest_in(cal, frame, 0.7, 0.9),
                lowest_in(cub, frame, 0.3, 0.8),
                E_LIGAMENT_MPA,
                A_LIGAMENT_MM2["short_plantar"],
                "ligament",
            )
        )
        out.append(
            _spring(
                "spring",
                "calcaneus",
                "navicular",
                nearest_lowest(cal, bones["navicular"], frame, radius=18.0),
                lowest_in(bones["navicular"], frame, 0.0, 1.0),
                E_LIGAMENT_MPA,
                A_LIGAMENT_MM2["spring"],
                "ligament",
            )
        )
    return out
