"""Lab 1, the plant: the swing period from ``workbench validate``, the linearisation, the pendulum, the pose.

The checks compare the student's numbers with the workbench's own measurements, made here in
the checker's process: the simulated small-oscillation period (``simulated_period``), the
linearised swing mode (``linearise``), and, at the pose the student chose, both again
(:class:`~workbench.labs.tools.PosedEpisode`).  Exercise 1.4 is a prediction: its check shows the
simulated period only once the prediction is within the bar, and so does 1.5's (the same number).
"""

from __future__ import annotations

import math
from typing import Any

from workbench.labs.types import Context, Exercise, Lab, Open, Outcome, Wrong

#: bars (relative): numbers the workbench reports, the pendulum estimate, the prediction at the new pose
BAR_READ = 1e-4
BAR_LINEAR = 1e-3
BAR_POINT = 5e-3
BAR_PREDICTION = 0.01
BAR_SIMULATED = 1e-3
#: the chosen pose must move the period by at least this (else "the same as at home" would pass)
MIN_PERIOD_CHANGE = 0.02
#: the checker's period runs [s]
PERIOD_RUN_S = 12.0


def _rel(a: float, b: float) -> float:
    return abs(a / b - 1.0)


def _home(ctx: Context) -> dict[str, float]:
    def measure() -> dict[str, float]:
        from workbench.analysis.linearise import linearise, simulated_period
        from workbench.plant.model import Q2
        from workbench.scenario import Scenario
        from workbench.sim.runner import Episode

        ep = Episode(Scenario())
        plant = ep.plant
        swing = linearise(ep).swing_mode()
        k, m22 = _stiffness_inertia(ep)
        d = float(((plant.com(ep.q_eq) - plant.pivot()) ** 2).sum() ** 0.5)
        return {"period_sim_s": simulated_period(duration_s=PERIOD_RUN_S), "period_linear_s": swing["period_s"],
                "damping_ratio": swing["damping_ratio"], "total_mass_kg": plant.total_mass(), "com_distance_m": d,
                "point_period_s": 2 * math.pi * math.sqrt(d / -plant.model.opt.gravity[2]), "q2_eq": float(ep.q_eq[Q2]),
                "compound_period_s": 2 * math.pi * math.sqrt(m22 / k)}

    return ctx.memo("home", measure)


def _stiffness_inertia(ep: Any, h: float = 1e-5) -> tuple[float, float]:
    """``dg2/dq2`` along task-consistent states and ``M22`` at the equilibrium (the compound pendulum)."""
    from workbench.plant.equilibrium import consistent_configuration
    from workbench.plant.model import Q2

    plant, task1, q2 = ep.plant, ep.controller.task1, float(ep.q_eq[Q2])

    def g2(x: float) -> float:
        return float(plant.gravity(consistent_configuration(plant, task1, x))[Q2])

    return (g2(q2 + h) - g2(q2 - h)) / (2 * h), float(plant.mass_matrix_at(ep.q_eq)[Q2, Q2])


def _pose(ctx: Context) -> tuple[float, float]:
    value = ctx.value("POSE")
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise Wrong(f"POSE = {value!r}: expected two numbers (q5, q7) [rad]")
    q5, q7 = (float(v) for v in value)
    if not (abs(q5) <= 1.0 and abs(q7) <= 1.0):
        raise Wrong(f"POSE = {value!r}: each elbow within the reference bounds [-1, 1] rad")
    return q5, q7


def _posed(ctx: Context, q5: float, q7: float) -> dict[str, float]:
    def measure() -> dict[str, float]:
        from workbench.analysis.linearise import linearise, measured_period
        from workbench.labs.tools import PosedEpisode
        from workbench.plant.model import Q2
        from workbench.references.builtins import Hold
        from workbench.scenario import Scenario

        ep = PosedEpisode(Scenario(duration_s=PERIOD_RUN_S), q5, q7)
        tr = ep.run(Hold(q5, q7), "hold")
        if tr.status != "ok":
            raise Wrong(f"the pose ({q5:g}, {q7:g}) does not hold: the episode ended {tr.status} ({tr.reason})")
        return {"period_sim_s": measured_period(tr.t, tr.q[:, Q2] - ep.q_eq[Q2]),
                "period_linear_s": linearise(ep).swing_mode()["period_s"]}

    return ctx.memo(("pose", q5, q7), measure)


# --------------------------------------------------------------------------- the checks
def check_validate(ctx: Context) -> Outcome:
    ctx.need("T_validate_s", "total_mass_kg")
    T, m = ctx.number("T_validate_s"), ctx.number("total_mass_kg")
    home = _home(ctx)
    ok = _rel(T, home["period_sim_s"]) <= BAR_READ and _rel(m, home["total_mass_kg"]) <= BAR_READ
    return Outcome.judge(ok, f"period {T:.5f} s, mass {m:.4f} kg; the workbench's {home['period_sim_s']:.5f} s, "
                         f"{home['total_mass_kg']:.4f} kg (bar: within {100 * BAR_READ:g} %)")


def check_linear(ctx: Context) -> Outcome:
    ctx.need("T_linear_s", "zeta_swing")
    T, z = ctx.number("T_linear_s"), ctx.number("zeta_swing")
    home = _home(ctx)
    ok = _rel(T, home["period_linear_s"]) <= BAR_LINEAR and abs(z) < 1e-3
    return Outcome.judge(ok, f"linearised period {T:.5f} s, damping ratio {z:.2g}; the workbench's "
                         f"{home['period_linear_s']:.5f} s, {home['damping_ratio']:.2g} (bar: within "
                         f"{100 * BAR_LINEAR:g} %; |zeta| < 0.001, the passive swing has no damper)")


def check_pendulum(ctx: Context) -> Outcome:
    ctx.need("T_point_s", "T_compound_s")
    Tp, Tc = ctx.number("T_point_s"), ctx.number("T_compound_s")
    home = _home(ctx)
    ok = _rel(Tp, home["point_period_s"]) <= BAR_POINT and _rel(Tc, home["period_sim_s"]) <= BAR_LINEAR
    return Outcome.judge(ok, f"point mass {Tp:.4f} s, compound {Tc:.4f} s; the workbench's point mass "
                         f"{home['point_period_s']:.4f} s (bar {100 * BAR_POINT:g} %), the simulated swing "
                         f"{home['period_sim_s']:.4f} s (bar {100 * BAR_LINEAR:g} %)")


def _prediction_error(ctx: Context, posed: dict[str, float]) -> float | None:
    """How far (relative) the prediction is from the workbench's simulation; ``None`` where it is not usable yet."""
    try:
        return _rel(ctx.number("T_predicted_s"), posed["period_sim_s"])
    except (Open, Wrong):
        return None


def check_prediction(ctx: Context) -> Outcome:
    """A prediction: the value predicted is shown only once the prediction is within the bar.

    A failing line gives neither the simulated period nor how far off, nor the direction (any of
    them would let a student home in on the answer by resubmitting); the change from home it
    must reach is a property of the pose, said as a bar only.
    """
    ctx.need("POSE", "T_predicted_s")
    q5, q7 = _pose(ctx)
    T = ctx.number("T_predicted_s")
    posed, home = _posed(ctx, q5, q7), _home(ctx)
    change = posed["period_sim_s"] / home["period_sim_s"] - 1.0
    if abs(change) < MIN_PERIOD_CHANGE:
        return Outcome("fail", f"at q5 = {q5:g}, q7 = {q7:g} the period moves by less than the "
                       f"{100 * MIN_PERIOD_CHANGE:g} % the exercise asks for: choose a pose further from home "
                       "(your prediction is not graded at this pose)")
    err = _rel(T, posed["period_sim_s"])
    if err > BAR_PREDICTION:
        return Outcome("fail", f"at q5 = {q5:g}, q7 = {q7:g} your prediction {T:.4f} s is off by more than the bar "
                       f"of {100 * BAR_PREDICTION:g} % (the workbench's value is shown once it is within the bar)")
    return Outcome("pass", f"at q5 = {q5:g}, q7 = {q7:g} you predicted {T:.4f} s, the workbench simulates "
                   f"{posed['period_sim_s']:.4f} s: {100 * err:.3g} % apart (bar {100 * BAR_PREDICTION:g} %); "
                   f"the pose moves the period by {100 * change:+.2f} % (bar: at least "
                   f"{100 * MIN_PERIOD_CHANGE:g} % either way)")


def check_simulated(ctx: Context) -> Outcome:
    """The simulation of 1.4's pose; the workbench's period is not shown while 1.4's prediction misses its bar."""
    ctx.need("POSE", "T_simulated_s", "period_change")
    q5, q7 = _pose(ctx)
    T = ctx.number("T_simulated_s")
    said = ctx.choice("period_change", ("shorter", "longer"))
    posed, home = _posed(ctx, q5, q7), _home(ctx)
    truth = "shorter" if posed["period_sim_s"] < home["period_sim_s"] else "longer"
    ok = _rel(T, posed["period_sim_s"]) <= BAR_SIMULATED and said == truth
    err = _prediction_error(ctx, posed)
    if ok or (err is not None and err <= BAR_PREDICTION):
        return Outcome.judge(ok, f"you simulated {T:.5f} s and call it {said}; the workbench simulates "
                             f"{posed['period_sim_s']:.5f} s, {truth} than at home ({home['period_sim_s']:.5f} s) "
                             f"(bar: within {100 * BAR_SIMULATED:g} %, the direction right)")
    return Outcome("fail", f"you simulated {T:.5f} s and call it {said}: not within {100 * BAR_SIMULATED:g} % of "
                   "the workbench's simulation with the direction right (its value is shown once your "
                   "prediction, 1.4, is within its bar)")


LAB = Lab(
    number=1, slug="1_plant", title="The plant",
    summary="swing period from validate, python-control linearisation, the pendulum, and how the arm's pose moves it",
    settings=("QUICK",),
    outputs=("validate.json",),
    exercises=(
        Exercise("1.1", "what validate says", ("T_validate_s", "total_mass_kg"), check_validate),
        Exercise("1.2", "the linearised swing mode", ("T_linear_s", "zeta_swing"), check_linear),
        Exercise("1.3", "the pendulum behind it", ("T_point_s", "T_compound_s"), check_pendulum),
        Exercise("1.4", "predict the period at another pose", ("POSE", "T_predicted_s"), check_prediction),
        Exercise("1.5", "simulate it", ("POSE", "T_simulated_s", "period_change"), check_simulated),
    ),
)
