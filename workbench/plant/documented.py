"""The plant's documented physical values (the spec's plant.md) and the loaded model's beside them.

:func:`compare_documented` measures each value on a loaded :class:`~workbench.plant.model.Plant`
and compares it with the documented one; ``workbench validate`` prints the mismatches and exits
with code 1 when there is one (a model edited by hand, a 10x cable mass, a link from another
arm).  The structure of the model (joints, actuators, sites) is checked on load instead
(:mod:`workbench.plant.checks`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from workbench.plant.model import KINOVA_TORQUE_LIMIT, Plant

#: relative tolerance of the comparison (the documented values carry 3 to 6 significant digits)
DEFAULT_TOLERANCE = 1e-3

#: plant.md's Kinova Gen3 link table: body -> (mass [kg], principal inertia [kg m^2], pos in its parent [m])
KINOVA_LINKS: dict[str, tuple[float, tuple[float, float, float], tuple[float, float, float] | None]] = {
    "base_link": (1.697, (0.00462407, 0.00449437, 0.00207755), None),
    "shoulder_link": (1.3773, (0.00488868, 0.00457, 0.00135132), (0.0, 0.0, 0.15643)),
    "half_arm_1_link": (1.1636, (0.0113017, 0.011088, 0.00102532), (0.0, 0.005375, -0.12838)),
    "half_arm_2_link": (1.1636, (0.0111633, 0.010932, 0.00100671), (0.0, -0.21038, -0.006375)),
    "forearm_link": (0.9302, (0.00834839, 0.008147, 0.000598606), (0.0, 0.006375, -0.21038)),
    "spherical_wrist_1_link": (0.6781, (0.00165901, 0.001596, 0.000346988), (0.0, -0.20843, -0.006375)),
    "spherical_wrist_2_link": (0.6781, (0.00170087, 0.001641, 0.00035013), (0.0, 0.00017505, -0.10593)),
    "bracelet_link": (0.5, (0.000657336, 0.000587019, 0.000320645), (0.0, -0.10593, -0.00017505)),
}
#: plant.md: the joint ranges the link table gives [rad] (the other joints turn freely)
KINOVA_JOINT_RANGES = {"q5": 2.24, "q7": 2.57, "q9": 2.09}


@dataclass(frozen=True)
class Documented:
    """One documented value: its key, what it is, its unit, the value and how to measure it on a plant."""

    key: str
    what: str
    unit: str
    value: tuple[float, ...]
    measure: Callable[[Plant], np.ndarray]


@dataclass(frozen=True)
class Comparison:
    """A documented value beside the model's: ``ok`` when every entry agrees within ``tolerance`` (relative)."""

    key: str
    what: str
    unit: str
    model: tuple[float, ...]
    documented: tuple[float, ...]
    tolerance: float
    worst_rel: float

    @property
    def ok(self) -> bool:
        return self.worst_rel <= self.tolerance

    def line(self) -> str:
        """``what: model X unit, documented Y unit (off by Z %)``."""
        def fmt(v: tuple[float, ...]) -> str:
            return f"{v[0]:.6g}" if len(v) == 1 else "(" + ", ".join(f"{x:.6g}" for x in v) + ")"

        return (f"{self.what} [{self.key}]: model {fmt(self.model)} {self.unit}, documented {fmt(self.documented)} "
                f"{self.unit} (off by {100 * self.worst_rel:.3g} %, tolerance {100 * self.tolerance:g} %)")

    def to_dict(self) -> dict[str, object]:
        return {"what": self.what, "unit": self.unit, "model": list(self.model), "documented": list(self.documented),
                "worst_rel": self.worst_rel, "ok": self.ok}


def _body(plant: Plant, name: str) -> int:
    return plant.model.body(name).id


def _links(plant: Plant, field: str) -> np.ndarray:
    m = plant.model
    if field == "mass":
        return np.array([m.body_mass[_body(plant, b)] for b in KINOVA_LINKS])
    if field == "inertia":
        return np.concatenate([m.body_inertia[_body(plant, b)] for b in KINOVA_LINKS])
    return np.concatenate([m.body_pos[_body(plant, b)] for b, v in KINOVA_LINKS.items() if v[2] is not None])


def _joint_ranges(plant: Plant) -> np.ndarray:
    m = plant.model
    out = []
    for j in KINOVA_JOINT_RANGES:
        i = m.joint(j).id
        out.extend(m.jnt_range[i] if m.jnt_limited[i] else (-np.inf, np.inf))
    return np.array(out, dtype=float)


def _arm_force_limits(plant: Plant) -> np.ndarray:
    m = plant.model
    return np.array([m.actuator_forcerange[m.actuator(f"m{i}").id, 1] for i in range(4, 11)])


DOCUMENTED: tuple[Documented, ...] = (
    Documented("total_mass_kg", "total mass (cable, platform and arm)", "kg",
               (0.3 + 4.0 + sum(v[0] for v in KINOVA_LINKS.values()),), lambda p: np.array([p.total_mass()])),
    Documented("arm_mass_kg", "arm mass (Kinova Gen3)", "kg", (8.19,), lambda p: np.array([p.arm_mass()])),
    Documented("cable_mass_kg", "cable mass", "kg", (0.3,), lambda p: p.model.body_mass[[_body(p, "cable")]]),
    Documented("cable_length_m", "cable length (suspension point to platform)", "m", (1.0,),
               lambda p: np.array([np.linalg.norm(p.model.body_pos[_body(p, "platform")])])),
    Documented("platform_mass_kg", "platform mass", "kg", (4.0,),
               lambda p: p.model.body_mass[[_body(p, "platform")]]),
    Documented("platform_inertia_kgm2", "platform principal inertia", "kg m^2", (0.0646, 0.0646, 0.0682),
               lambda p: p.model.body_inertia[_body(p, "platform")].copy()),
    Documented("link_masses_kg", "Kinova link masses (base_link .. bracelet_link)", "kg",
               tuple(v[0] for v in KINOVA_LINKS.values()), lambda p: _links(p, "mass")),
    Documented("link_inertias_kgm2", "Kinova link principal inertias (3 per link)", "kg m^2",
               tuple(x for v in KINOVA_LINKS.values() for x in v[1]), lambda p: _links(p, "inertia")),
    Documented("link_offsets_m", "Kinova link offsets in their parent (3 per joint q4..q10)", "m",
               tuple(x for v in KINOVA_LINKS.values() if v[2] is not None for x in v[2]), lambda p: _links(p, "pos")),
    Documented("ee_offset_m", "end-effector site offset on bracelet_link", "m", (0.061525,),
               lambda p: np.array([np.linalg.norm(p.model.site_pos[p.ee_site])])),
    Documented("joint_ranges_rad", "Kinova joint ranges q5, q7, q9 (lower, upper)", "rad",
               tuple(x for r in KINOVA_JOINT_RANGES.values() for x in (-r, r)), _joint_ranges),
    Documented("arm_torque_limits_Nm", "Kinova torque limits q4..q10 (the arm motors' force ranges)", "N m",
               tuple(float(x) for x in KINOVA_TORQUE_LIMIT), _arm_force_limits),
    Documented("timestep_s", "timestep (1 kHz control)", "s", (0.001,), lambda p: np.array([p.dt])),
)


def compare_documented(plant: Plant, tolerance: float = DEFAULT_TOLERANCE) -> list[Comparison]:
    """Every documented value beside the model's (relative error per entry, against the vector's scale)."""
    out = []
    for d in DOCUMENTED:
        doc = np.asarray(d.value, dtype=float)
        model = np.asarray(d.measure(plant), dtype=float).reshape(-1)
        if model.shape != doc.shape:
            worst = np.inf
        else:
            scale = np.maximum(np.abs(doc), np.max(np.abs(doc)) * 1e-3)  # an entry of 0 is judged on the vector's scale
            with np.errstate(invalid="ignore"):
                err = np.abs(model - doc) / scale
            worst = float(np.max(np.where(np.isnan(err), np.inf, err)))
        out.append(Comparison(d.key, d.what, d.unit, tuple(float(x) for x in model), tuple(float(x) for x in doc),
                              tolerance, worst))
    return out


__all__ = ["DEFAULT_TOLERANCE", "KINOVA_LINKS", "KINOVA_JOINT_RANGES", "Documented", "Comparison", "DOCUMENTED",
           "compare_documented"]
