"""Lab 2, the hierarchy: the null-space projection and the cross-coupling compensation, switched.

The workbench's own measurements: the projection ratio is
:func:`workbench.analysis.validation.decoupling`'s (the sweep ``workbench validate`` runs);
the compensation ratio and the task-1 leakage are measured here the same way
(:func:`sweep_errors`, :func:`leakage`).
"""

from __future__ import annotations

import math
from typing import Any

from workbench.labs.types import Context, Exercise, Lab, Outcome, Wrong

#: the sweep of ``workbench validate`` (``decoupling``'s defaults); a student may shorten it
DEFAULT_SWEEP = {"duration_s": 10.0, "frequency_hz": 2.0, "amplitude": 0.3}
#: the measured ratios: the student's within this (relative) of the workbench's
BAR_RATIO = 0.05
#: the leakage: the student's within this of the workbench's
BAR_LEAK = 0.01
#: the swing angle at which the leakage is evaluated [rad]
LEAK_Q2 = 0.3


def sweep(ctx: Context) -> dict[str, float]:
    """The notebook's ``SWEEP`` (validated), else the default."""
    value = ctx.answers.get("SWEEP") or DEFAULT_SWEEP
    if not isinstance(value, dict) or set(value) != set(DEFAULT_SWEEP):
        raise Wrong(f"SWEEP = {value!r}: expected a dict with the keys {', '.join(DEFAULT_SWEEP)}")
    out = {k: float(v) for k, v in value.items()}
    if not (0.5 <= out["duration_s"] <= 30 and 0.1 <= out["frequency_hz"] <= 5 and 0.01 <= out["amplitude"] <= 0.6):
        raise Wrong(f"SWEEP = {value!r}: allowed 0.5-30 s, 0.1-5 Hz, 0.01-0.6 rad")
    return out


def ratio(without: tuple[float, float], with_: tuple[float, float]) -> float:
    """The smaller of the y_e and orientation ratios (``decoupling``'s ``ratio``)."""
    return min(without[0] / with_[0], without[1] / with_[1])


def sweep_errors(projection: bool, compensation: str, duration_s: float, frequency_hz: float,
                 amplitude: float) -> tuple[float, float]:
    """Max task-1 error (y_e [mm], orientation [mrad]) under ``decoupling``'s elbow sweep."""
    from workbench.analysis.metrics import task1_metrics
    from workbench.references.builtins import Sine
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    # decoupling()'s scenario: the platform's limits lifted, the references unshaped (a test keeps them equal)
    sc = Scenario(q2_0=0.1, duration_s=duration_s, rate_limit=math.inf, accel_limit=math.inf,
                  platform_force_N=1000.0, platform_torque_Nm=100.0)
    ep = Episode(sc)
    ep.controller.projection = projection
    ep.controller.compensation = compensation
    tr = ep.run(Sine(frequency_hz, amplitude, math.pi / 2, ramp_s=0.5), "sweep")
    t1 = task1_metrics(tr)
    return t1.y_e_max_mm, t1.orientation_max_mrad


def leakage(projection: bool, q2: float = LEAK_Q2) -> float:
    """``||J1 M^-1 J_bar2^T||_F``: task-1 acceleration per unit task-2 force (zero when dynamically consistent)."""
    import numpy as np

    from workbench.control.factory import make_controller
    from workbench.plant.equilibrium import consistent_configuration
    from workbench.plant.model import NV, Plant
    from workbench.plant.tasks import M1

    plant = Plant.load()
    ctrl = make_controller(plant)
    ctrl.projection = projection
    d = plant.set_state(consistent_configuration(plant, ctrl.task1, q2), np.zeros(NV))
    dec = ctrl.decompose(d)
    return float(np.linalg.norm(dec.J1 @ dec.Minv @ dec.J_bar[M1:].T))


def _decoupling(ctx: Context) -> dict[str, Any]:
    from workbench.analysis.validation import decoupling

    sw = sweep(ctx)
    return ctx.memo(("decoupling", tuple(sw.values())), lambda: decoupling(**sw))


def _compensation(ctx: Context) -> float:
    sw = sweep(ctx)
    return ctx.memo(("compensation", tuple(sw.values())),
                    lambda: ratio(sweep_errors(True, "none", **sw), sweep_errors(True, "tau_u", **sw)))


# --------------------------------------------------------------------------- the checks
def check_projection(ctx: Context) -> Outcome:
    ctx.need("ratio_projection")
    r = ctx.number("ratio_projection")
    ref = float(_decoupling(ctx)["ratio"])
    ok = abs(r / ref - 1.0) <= BAR_RATIO and r > 10.0
    return Outcome.judge(ok, f"your ratio {r:.4g}; the workbench's (decoupling) {ref:.4g} (bar: within "
                         f"{100 * BAR_RATIO:g} %, and above 10: the projection decouples)")


def check_compensation(ctx: Context) -> Outcome:
    ctx.need("ratio_compensation")
    r = ctx.number("ratio_compensation")
    ref = _compensation(ctx)
    ok = abs(r / ref - 1.0) <= BAR_RATIO and r > 1.0
    return Outcome.judge(ok, f"your ratio {r:.4g}; the workbench's {ref:.4g} (bar: within {100 * BAR_RATIO:g} %, "
                         "and above 1: without tau_u the error grows)")


def check_leakage(ctx: Context) -> Outcome:
    ctx.need("leak_with", "leak_without")
    lw, lo = ctx.number("leak_with"), ctx.number("leak_without")
    ref_w, ref_o = ctx.memo("leak", lambda: (leakage(True), leakage(False)))
    ok = abs(lo / ref_o - 1.0) <= BAR_LEAK and abs(lw) <= 1e-9 * ref_o
    return Outcome.judge(ok, f"with the projection {lw:.2g}, without {lo:.4g}; the workbench's {ref_w:.2g} and "
                         f"{ref_o:.4g} at q2 = {LEAK_Q2} rad (bar: without within {100 * BAR_LEAK:g} %, with "
                         "below 1e-9 of it: rounding)")


def grade_settings(quick: bool) -> dict[str, Any]:
    """What ``lab grade`` fixes whatever the notebook says: the handout's sweep for the mode."""
    return {"SWEEP": {**DEFAULT_SWEEP, "duration_s": 3.0 if quick else DEFAULT_SWEEP["duration_s"]}}


LAB = Lab(
    number=2, slug="2_hierarchy", title="The hierarchy",
    summary="null-space projection and cross-coupling compensation off and on; task-1 error under an elbow sweep "
    "(paper eqs. 5-10)",
    settings=("QUICK", "SWEEP"),
    exercises=(
        Exercise("2.1", "what the projection buys", ("ratio_projection",), check_projection),
        Exercise("2.2", "what the compensation buys", ("ratio_compensation",), check_compensation),
        Exercise("2.3", "why: the leakage J1 M^-1 J_bar2^T", ("leak_with", "leak_without"), check_leakage),
    ),
)
