"""Lab 5, robustness: the nominal hierarchy against the disturbance observer and the state estimate.

Two perturbations of the simulated plant the controller's model does not know (``docs/observer.md``):
a payload at the flange (a constant disturbance: a steady task-1 offset the nominal hierarchy keeps,
the observer cancels) and sensor noise (fed through the PD law into the platform's wrench: the
platform yaw wanders; the observer's residual amplifies it, the state estimate filters it).

The workbench's own measurement is made here, in the checker's process, with the notebook's
settings (``RUN``, ``PAYLOAD``, ``NOISE``): the energy swing-up under each of the four controllers
(:func:`task1_rms`, :func:`what_happens`).  Exercise 5.1 is a prediction: which task-1 component
grows under each perturbation, and which addition removes it.  While it is not right, no line of
the check shows a measured value (5.2's neither): a failing line says only that it is wrong and
what the bar is.
"""

from __future__ import annotations

import math
from typing import Any

from workbench.labs.types import Context, Exercise, Lab, Open, Outcome, Wrong

#: the reference every episode of the lab runs
REFERENCE = "energy"
#: the controllers compared (``Scenario(controller=...)``)
CONTROLLERS = ("nominal", "observer", "estimator", "robust")
#: the task-1 components, in the order of the rms triples: y_e [mm], orientation [mrad], platform yaw q1 [mrad]
COMPONENTS = ("y_e", "orientation", "yaw")
#: the two perturbations and what a prediction names for each
KINDS = ("offset", "noise")
FIXES = ("observer", "estimator")
#: the notebook's settings when it sets none (the duration: 3 s with QUICK, 8 s without)
DEFAULT_RUN = {"q2_0": 0.3, "duration_s": 8.0, "seed": 0}
QUICK_DURATION_S = 3.0
DEFAULT_PAYLOAD = {"payload_mass_kg": 0.2}
DEFAULT_NOISE = {"sensor_noise_q_rad": 5e-4, "sensor_noise_qdot_rad_s": 5e-3}
#: the allowed settings: a student may change them, within these ranges
RANGES = {"q2_0": (0.05, 1.0), "duration_s": (1.0, 20.0), "payload_mass_kg": (0.05, 1.0),
          "sensor_noise_q_rad": (1e-4, 2e-3), "sensor_noise_qdot_rad_s": (1e-3, 2e-2)}
#: 5.2: every measured number within this (relative) of the workbench's, or within ABS_FLOOR
BAR_MEASURED = 0.02
ABS_FLOOR = 1e-4
#: the prediction's answers, in order
PREDICTION = ("payload_component", "payload_kind", "payload_fix", "noise_component", "noise_fix")
MEASURED = ("payload_rms", "noise_rms", "payload_cut", "noise_cut", "noise_amplification")


# --------------------------------------------------------------------------- the settings
def _numbers(ctx: Context, name: str, default: dict[str, float]) -> dict[str, float]:
    value = ctx.answers.get(name)
    if value is None:
        return dict(default)
    if not isinstance(value, dict) or set(value) != set(default):
        raise Wrong(f"{name} = {value!r}: expected a dict with the keys {', '.join(default)}")
    out: dict[str, float] = {}
    for k, v in value.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise Wrong(f"{name}[{k!r}] = {v!r}: expected a finite number")
        out[k] = float(v)
        if k in RANGES and not RANGES[k][0] <= out[k] <= RANGES[k][1]:
            raise Wrong(f"{name}[{k!r}] = {v!r}: allowed {RANGES[k][0]:g} to {RANGES[k][1]:g}")
    return out


def settings(ctx: Context) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """The notebook's ``RUN``, ``PAYLOAD`` and ``NOISE`` (validated), else the defaults."""
    default_run = dict(DEFAULT_RUN, duration_s=QUICK_DURATION_S if ctx.quick else DEFAULT_RUN["duration_s"])
    run = _numbers(ctx, "RUN", default_run)
    if run["seed"] != int(run["seed"]) or run["seed"] < 0:
        raise Wrong(f"RUN['seed'] = {run['seed']!r}: expected a non-negative integer")
    run["seed"] = int(run["seed"])
    return run, _numbers(ctx, "PAYLOAD", DEFAULT_PAYLOAD), _numbers(ctx, "NOISE", DEFAULT_NOISE)


# --------------------------------------------------------------------------- the measurement
def episode(controller: str, run: dict[str, float], perturbation: dict[str, float]) -> Any:
    """The trace of one energy swing-up under ``controller`` with ``perturbation`` on the simulated plant."""
    from workbench.references import make
    from workbench.scenario import Scenario
    from workbench.sim.runner import Episode

    sc = Scenario(q2_0=run["q2_0"], duration_s=run["duration_s"], seed=int(run["seed"]), controller=controller,
                  **perturbation)
    return Episode(sc).run(make(REFERENCE), REFERENCE)


def task1_rms(trace: Any) -> list[float]:
    """The trace's task-1 rms errors: [y_e [mm], orientation [mrad], yaw [mrad]] (``task1_metrics``)."""
    from workbench.analysis.metrics import task1_metrics

    t1 = task1_metrics(trace)
    return [t1.y_e_rms_mm, t1.orientation_rms_mrad, t1.yaw_rms_mrad]


def offset_and_spread(trace: Any, component: str) -> tuple[float, float]:
    """Over the episode's second half: the norm of the mean of ``component`` and its spread (rms about it)."""
    import numpy as np

    cols = {"y_e": slice(0, 1), "orientation": slice(1, 4), "yaw": slice(4, 5)}[component]
    x = trace.e1[len(trace.e1) // 2:, cols] * 1e3
    return float(np.linalg.norm(x.mean(axis=0))), float(np.sqrt(x.var(axis=0).sum()))


def what_happens(run: dict[str, float], payload: dict[str, float], noise: dict[str, float]) -> dict[str, Any]:
    """The workbench's measurement: per perturbation the rms triples of each controller, and the truth to predict.

    ``component``: the nominal hierarchy's largest rms error (mm and mrad: at the arm's reach of about
    a metre, 1 mm and 1 mrad are alike); ``kind``: ``offset`` where its mean over the second half is
    larger than its spread about the mean, else ``noise``; ``fix``: which of the observer and the
    estimator holds that component better.
    """
    out: dict[str, Any] = {}
    for name, perturbation in (("payload", payload), ("noise", noise)):
        traces = {c: episode(c, run, perturbation) for c in CONTROLLERS}
        bad = [f"{c} ({tr.status}: {tr.reason})" for c, tr in traces.items() if tr.status != "ok"]
        if bad:
            raise Wrong(f"under the {name} the episode does not finish: {', '.join(bad)}; choose milder settings")
        rms = {c: task1_rms(tr) for c, tr in traces.items()}
        i = max(range(len(COMPONENTS)), key=lambda k: rms["nominal"][k])
        component = COMPONENTS[i]
        mean, spread = offset_and_spread(traces["nominal"], component)
        out[name] = {"rms": rms, "component": component, "kind": "offset" if mean > spread else "noise",
                     "fix": min(FIXES, key=lambda c: rms[c][i]), "mean": mean, "spread": spread}
    return out


def _measured(ctx: Context) -> dict[str, Any]:
    run, payload, noise = settings(ctx)
    key = ("lab5", tuple(sorted(run.items())), tuple(sorted(payload.items())), tuple(sorted(noise.items())))
    return ctx.memo(key, lambda: what_happens(run, payload, noise))


def _prediction_right(ctx: Context) -> bool:
    """Whether 5.1's prediction is given and right (``False`` where it is not usable yet)."""
    try:
        said = _said(ctx)
    except (Open, Wrong):
        return False
    return said == _truth(_measured(ctx))


def _said(ctx: Context) -> tuple[str, ...]:
    ctx.need(*PREDICTION)
    return (ctx.choice("payload_component", COMPONENTS), ctx.choice("payload_kind", KINDS),
            ctx.choice("payload_fix", FIXES), ctx.choice("noise_component", COMPONENTS),
            ctx.choice("noise_fix", FIXES))


def _truth(m: dict[str, Any]) -> tuple[str, ...]:
    p, n = m["payload"], m["noise"]
    return (p["component"], p["kind"], p["fix"], n["component"], n["fix"])


# --------------------------------------------------------------------------- the checks
def check_prediction(ctx: Context) -> Outcome:
    """The prediction: all five parts right.  A failing line says neither which part is wrong nor any measured value."""
    said = _said(ctx)
    _, payload, _ = settings(ctx)
    m = _measured(ctx)
    echo = f"payload: {said[0]}, {said[1]}, {said[2]}; noise: {said[3]}, {said[4]}"
    if said != _truth(m):
        return Outcome("fail", f"your prediction ({echo}) is not what the simulation shows (bar: all five parts "
                       "right; which part is wrong, and the measured errors, are shown once it is right)")
    p, n = m["payload"], m["noise"]
    unit = {"y_e": "mm", "orientation": "mrad", "yaw": "mrad"}
    i, j = COMPONENTS.index(p["component"]), COMPONENTS.index(n["component"])
    pm, pf = p["rms"]["nominal"][i], p["rms"][p["fix"]][i]
    nm, nf = n["rms"]["nominal"][j], n["rms"][n["fix"]][j]
    return Outcome("pass", f"right ({echo}): under the {payload['payload_mass_kg']:g} kg payload the nominal "
                   f"{p['component']} error is rms {pm:.3g} {unit[p['component']]}, over the second half a mean of "
                   f"{p['mean']:.3g} against a spread of {p['spread']:.3g} about it; the {p['fix']} brings it to "
                   f"{pf:.3g}. Under the sensor noise the nominal {n['component']} error is rms {nm:.3g} "
                   f"{unit[n['component']]}; the {n['fix']} brings it to {nf:.3g} (bar: all five parts right)")


def _triples(ctx: Context, name: str) -> dict[str, list[float]]:
    value = ctx.value(name)
    if not isinstance(value, dict) or set(value) != set(CONTROLLERS):
        raise Wrong(f"{name}: expected a dict with the keys {', '.join(CONTROLLERS)}")
    out = {}
    for c, v in value.items():
        if (not isinstance(v, (list, tuple)) or len(v) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
            raise Wrong(f"{name}[{c!r}]: expected three finite numbers (y_e [mm], orientation [mrad], yaw [mrad])")
        out[c] = [float(x) for x in v]
    return out


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= max(BAR_MEASURED * abs(b), ABS_FLOOR)


def check_measured(ctx: Context) -> Outcome:
    """The rms triples and the three ratios against the checker's; its values shown only once 5.1 is right."""
    ctx.need(*MEASURED)
    mine = {"payload": _triples(ctx, "payload_rms"), "noise": _triples(ctx, "noise_rms")}
    cuts = {n: ctx.number(n) for n in ("payload_cut", "noise_cut", "noise_amplification")}
    m = _measured(ctx)
    ref = {k: m[k]["rms"] for k in ("payload", "noise")}
    ref_cuts = {"payload_cut": ref["payload"]["nominal"][1] / ref["payload"]["observer"][1],
                "noise_cut": ref["noise"]["nominal"][2] / ref["noise"]["robust"][2],
                "noise_amplification": ref["noise"]["observer"][2] / ref["noise"]["nominal"][2]}
    wrong = [f"{k}_rms[{c!r}][{i}]" for k in ref for c in CONTROLLERS for i in range(3)
             if not _close(mine[k][c][i], ref[k][c][i])]
    wrong += [n for n in cuts if not _close(cuts[n], ref_cuts[n])]
    bar = f"bar: each within {100 * BAR_MEASURED:g} % of the workbench's (or {ABS_FLOOR:g})"
    if not _prediction_right(ctx):
        if wrong:
            return Outcome("fail", f"{len(wrong)} of your 27 numbers are off ({bar}; which, and the workbench's "
                           "values, are shown once your prediction, 5.1, is right)")
        return Outcome("pass", f"all 27 numbers agree with the workbench's ({bar}; its values are shown once your "
                       "prediction, 5.1, is right)")
    p, n = ref["payload"], ref["noise"]
    summary = (f"orientation under the payload: nominal {p['nominal'][1]:.3g}, observer {p['observer'][1]:.3g}, "
               f"estimator {p['estimator'][1]:.3g}, robust {p['robust'][1]:.3g} mrad rms (cut x"
               f"{ref_cuts['payload_cut']:.3g}); yaw under the noise: nominal {n['nominal'][2]:.3g}, observer "
               f"{n['observer'][2]:.3g}, estimator {n['estimator'][2]:.3g}, robust {n['robust'][2]:.3g} mrad rms "
               f"(robust cuts x{ref_cuts['noise_cut']:.3g}, the observer multiplies by "
               f"{ref_cuts['noise_amplification']:.3g})")
    if wrong:
        first = wrong[0]
        return Outcome("fail", f"off: {', '.join(wrong[:4])}{' ...' if len(wrong) > 4 else ''} (first: "
                       f"yours {_lookup(mine, cuts, first):.4g}, the workbench's {_lookup(ref, ref_cuts, first):.4g});"
                       f" the workbench's {summary} ({bar})")
    return Outcome("pass", f"the workbench's {summary} ({bar})")


def _lookup(rms: dict[str, dict[str, list[float]]], cuts: dict[str, float], name: str) -> float:
    if name in cuts:
        return cuts[name]
    k, rest = name.split("_rms[", 1)
    c, i = rest.rstrip("]").split("][")
    return rms[k][c.strip("'")][int(i)]


LAB = Lab(
    number=5, slug="5_robustness", title="Robustness",
    summary="the nominal hierarchy against the disturbance observer and the state estimate under a payload and "
    "sensor noise; predict which task-1 error grows and what removes it",
    settings=("QUICK", "RUN", "PAYLOAD", "NOISE"),
    exercises=(
        Exercise("5.1", "predict the task-1 error and its cure", PREDICTION, check_prediction),
        Exercise("5.2", "measure it: nominal, observer, estimator, robust", MEASURED, check_measured),
    ),
)
