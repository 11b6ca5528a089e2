"""Trace -> metrics: swing amplitude, task-1 error, platform thrust, limit use, energy.

The metrics are typed (frozen dataclasses); :meth:`EpisodeMetrics.to_dict` is one element of
``metrics.json`` (its keys pinned by ``tests/results/test_compare.py``) and :meth:`EpisodeMetrics.flat` one row of
``metrics.csv`` (dotted keys, ``task1.y_e_max_mm``).  A comparison adds ``time_to_reach``,
``optimality_gap``, ``reference_spec`` and ``trace``; ``workbench simulate`` writes the core keys.

The plant's constants are imported where the numbers are computed (and the trace's type only
for annotations), so these types load without MuJoCo: the report reads them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from workbench.scenario import Scenario
    from workbench.sim.trace import Trace

NAN = float("nan")


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else NAN


def _peak(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else NAN


def _number(value: Any) -> float:
    """A float from JSON (``null`` is how the outputs write NaN)."""
    return NAN if value is None else float(value)


class _Group:
    """A flat group of float metrics: ``to_dict``/``from_dict`` by field name, all-NaN ``blank``."""

    def to_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
        if set(data) != set(names):
            raise ValueError(f"{cls.__name__}: keys {sorted(data)} are not {names}")
        return cls(**{k: _number(data[k]) for k in names})

    @classmethod
    def blank(cls) -> Any:
        return cls(**{f.name: NAN for f in fields(cls)})  # type: ignore[arg-type]


@dataclass(frozen=True)
class Task1Metrics(_Group):
    """Max/RMS of the task-1 error: y_e [mm], orientation angle |rotvec| [mrad], yaw q1 [mrad]."""

    y_e_max_mm: float
    y_e_rms_mm: float
    orientation_max_mrad: float
    orientation_rms_mrad: float
    yaw_max_mrad: float
    yaw_rms_mrad: float


@dataclass(frozen=True)
class ThrustMetrics(_Group):
    """Delivered platform wrench: RMS/peak of F_x, F_y, tau_z and the impulse of |F| [N s]."""

    Fx_rms_N: float
    Fx_peak_N: float
    Fy_rms_N: float
    Fy_peak_N: float
    tau_z_rms_Nm: float
    tau_z_peak_Nm: float
    impulse_Ns: float


@dataclass(frozen=True)
class LimitMetrics(_Group):
    """Limit use: peak demanded torque and peak speed per arm joint over Kinova's limits (max over joints);
    the fraction of steps with a command clipped: ``saturated_fraction`` an arm torque (at Kinova's
    limits), ``wrench_saturated_fraction`` a platform wrench component (F_x, F_y at the scenario's
    ``platform_force_N``, tau_z at its ``platform_torque_Nm``), ``any_saturated_fraction`` either."""

    torque_peak_ratio: float
    speed_peak_ratio: float
    saturated_fraction: float
    wrench_saturated_fraction: float
    any_saturated_fraction: float


@dataclass(frozen=True)
class TimeToReach(_Group):
    """First time |q2| reached ``amplitude_rad`` (NaN if never)."""

    amplitude_rad: float
    t_s: float


#: the keys a comparison adds to an episode's metrics (present together or not at all)
COMPARISON_KEYS = ("time_to_reach", "optimality_gap", "reference_spec", "trace")
_GROUPS = {"task1": Task1Metrics, "thrust": ThrustMetrics, "limits": LimitMetrics, "time_to_reach": TimeToReach}


@dataclass(frozen=True)
class EpisodeMetrics:
    """The metrics of one episode.

    The last four fields are what a comparison adds (:data:`COMPARISON_KEYS`): ``to_dict``
    writes them, all four, once any of them is set, and leaves them out otherwise.
    """

    reference: str
    scenario: dict[str, Any]  # Scenario.summary(): every scenario key
    status: str
    reason: str
    peak_q2_rad: float
    q2_at_end_rad: float
    energy_gain_J: float
    task1: Task1Metrics
    thrust: ThrustMetrics
    limits: LimitMetrics
    wall_s: float
    real_time_factor: float
    controller: str = "nominal"  # the whole-body controller's variant (workbench.control.factory)
    #: what the reference reported of its episode (its optional ``episode_stats()``: e.g. an MPC's solves,
    #: their time and failures); ``None`` for a reference that reports nothing
    reference_stats: dict[str, Any] | None = None
    time_to_reach: TimeToReach | None = None
    optimality_gap: float | None = None  # peak |q2| / the optimum's on the same scenario
    reference_spec: str | None = None  # what the user passed
    trace: str | None = None  # the trace file, relative to the comparison's folder

    @classmethod
    def failed(cls, reference: str, scenario: Scenario, status: str, reason: str,
               amplitude: float | None = None) -> EpisodeMetrics:
        """The metrics of an episode that produced no trace: every number NaN."""
        return cls(reference=reference, scenario=scenario.summary(), status=status, reason=reason,
                   peak_q2_rad=NAN, q2_at_end_rad=NAN, energy_gain_J=NAN, task1=Task1Metrics.blank(),
                   thrust=ThrustMetrics.blank(), limits=LimitMetrics.blank(), wall_s=0.0, real_time_factor=NAN,
                   controller=scenario.controller,
                   time_to_reach=None if amplitude is None else TimeToReach(amplitude, NAN))

    @property
    def compared(self) -> bool:
        """Whether a comparison set its keys (then :meth:`to_dict` writes them)."""
        return any(getattr(self, k) is not None for k in COMPARISON_KEYS)

    def with_comparison(self, **values: Any) -> EpisodeMetrics:
        """A copy with some of :data:`COMPARISON_KEYS` set."""
        unknown = set(values) - set(COMPARISON_KEYS)
        if unknown:
            raise TypeError(f"not a comparison key: {', '.join(sorted(unknown))}")
        return replace(self, **values)

    def to_dict(self) -> dict[str, Any]:
        """The metrics JSON object (nested: ``task1``, ``thrust``, ``limits``, ``time_to_reach``)."""
        out: dict[str, Any] = {}
        compared = self.compared
        for f in fields(self):
            if f.name in COMPARISON_KEYS and not compared:
                continue
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if isinstance(value, _Group) else (
                dict(value) if isinstance(value, dict) else value)
        return out

    def flat(self) -> dict[str, Any]:
        """The CSV row: :meth:`to_dict` with nested keys joined by dots (``task1.y_e_max_mm``); of
        ``reference_stats`` only the numbers (its records, such as predicted swings, stay in the JSON)."""
        out = self.to_dict()
        stats = out.pop("reference_stats", None)
        row = flatten(out)
        for key, value in (stats or {}).items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                row[f"reference_stats.{key}"] = value
        return row

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EpisodeMetrics:
        """The inverse of :meth:`to_dict` (``null`` numbers read as NaN); unknown keys are refused."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ValueError(f"EpisodeMetrics: unknown keys {unknown}")
        kw: dict[str, Any] = {}
        for name in names:
            if name not in data:
                continue
            value = data[name]
            if name in _GROUPS:
                kw[name] = None if value is None else _GROUPS[name].from_dict(value)
            elif name in ("peak_q2_rad", "q2_at_end_rad", "energy_gain_J", "wall_s", "real_time_factor"):
                kw[name] = _number(value)
            else:
                kw[name] = value
        return cls(**kw)


def flatten(obj: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out: dict[str, Any] = {}
    for k, v in obj.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


# ------------------------------------------------------------------ from a trace
def task1_metrics(trace: Trace) -> Task1Metrics:
    """Max/RMS of the task-1 error: y_e [mm], orientation angle |rotvec| [mrad], yaw q1 [mrad]."""
    y = trace.e1[:, 0] * 1e3
    o = np.linalg.norm(trace.e1[:, 1:4], axis=1) * 1e3
    yaw = trace.e1[:, 4] * 1e3
    return Task1Metrics(y_e_max_mm=_peak(y), y_e_rms_mm=_rms(y), orientation_max_mrad=_peak(o),
                        orientation_rms_mrad=_rms(o), yaw_max_mrad=_peak(yaw), yaw_rms_mrad=_rms(yaw))


def thrust_metrics(trace: Trace, dt: float) -> ThrustMetrics:
    """Delivered platform wrench: RMS/peak of F_x, F_y, tau_z and the impulse of |F| [N s]."""
    u = trace.u_p_applied
    return ThrustMetrics(Fx_rms_N=_rms(u[:, 0]), Fx_peak_N=_peak(u[:, 0]), Fy_rms_N=_rms(u[:, 1]),
                         Fy_peak_N=_peak(u[:, 1]), tau_z_rms_Nm=_rms(u[:, 2]), tau_z_peak_Nm=_peak(u[:, 2]),
                         impulse_Ns=float(np.sum(np.hypot(u[:, 0], u[:, 1])) * dt))


def limit_metrics(trace: Trace, scenario: Scenario | None = None) -> LimitMetrics:
    """Limit use (:class:`LimitMetrics`); the platform wrench against ``scenario``'s limits (default: the defaults)."""
    from workbench.plant.model import ARM, KINOVA_SPEED_LIMIT, KINOVA_TORQUE_LIMIT
    from workbench.scenario import Scenario

    sc = scenario or Scenario()
    tau = np.abs(trace.tau[:, ARM])
    spd = np.abs(trace.qdot[:, ARM])
    if not tau.size:
        return LimitMetrics.blank()
    sat = np.any(tau > KINOVA_TORQUE_LIMIT * (1 + 1e-9), axis=1)
    wrench_limit = np.array([sc.platform_force_N, sc.platform_force_N, sc.platform_torque_Nm])
    wrench = np.any(np.abs(trace.u_p) > wrench_limit * (1 + 1e-9), axis=1)
    return LimitMetrics(torque_peak_ratio=float(np.max(tau.max(axis=0) / KINOVA_TORQUE_LIMIT)),
                        speed_peak_ratio=float(np.max(spd.max(axis=0) / KINOVA_SPEED_LIMIT)),
                        saturated_fraction=float(np.mean(sat)), wrench_saturated_fraction=float(np.mean(wrench)),
                        any_saturated_fraction=float(np.mean(sat | wrench)))


def time_to_reach(trace: Trace, amplitude: float) -> float:
    """First time |q2| reaches ``amplitude`` (NaN if never)."""
    from workbench.plant.model import Q2

    idx = np.nonzero(np.abs(trace.q[:, Q2]) >= amplitude)[0]
    return float(trace.t[idx[0]]) if idx.size else NAN


def episode_metrics(trace: Trace, scenario: Scenario, reference: str, dt: float = 1e-3,
                    amplitude: float | None = None) -> EpisodeMetrics:
    """The metrics of one episode; with ``amplitude``, also the time |q2| first reached it."""
    from workbench.plant.model import Q2

    q2 = trace.q[:, Q2]
    sim_s = len(trace.t) * dt
    return EpisodeMetrics(
        reference=reference,
        scenario=scenario.summary(),
        status=trace.status,
        reason=trace.reason,
        peak_q2_rad=_peak(q2),
        q2_at_end_rad=float(q2[-1]) if q2.size else NAN,
        energy_gain_J=float(trace.energy[-1] - trace.energy[0]) if q2.size else NAN,
        task1=task1_metrics(trace),
        thrust=thrust_metrics(trace, dt),
        limits=limit_metrics(trace, scenario),
        wall_s=trace.wall_s,
        real_time_factor=sim_s / trace.wall_s if trace.wall_s > 0 else NAN,
        controller=scenario.controller,
        time_to_reach=None if amplitude is None else TimeToReach(amplitude, time_to_reach(trace, amplitude)),
    )


def finite(value: float | None) -> bool:
    """A number that can be shown or compared (not ``None``, NaN or infinite)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
