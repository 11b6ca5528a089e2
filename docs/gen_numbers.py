"""The numbers the README and the docs quote, from one generated source: ``docs/numbers.json``.

Sources:

* the shipped SAC sets (``models/<set>/metadata.json``): run budget, the selected policy's
  episodes and wall time, its evaluation peaks, sample efficiency;
* the shipped trajectory optimisations (``models/trajopt/*.npz``, their ``meta``): predicted peaks;
* the code's defaults that the derivation pages quote (``OBSERVER_GAIN``, ``StateEstimate``'s
  and ``EnergyPumping``'s keyword defaults), so that a changed default fails the check;
* one default ``workbench compare`` (its ``metrics.json``, given with ``--compare``): the results
  table.  A comparison is not shipped, so its rows are kept in ``numbers.json`` with the commit and
  date they were generated at, until the next ``--compare``.

A page quotes a number inside a block ``<!-- numbers:NAME -->...<!-- /numbers:NAME -->``
(inline or over lines); ``--write`` fills every block from ``numbers.json``, ``--check`` (what
``tests/docs/test_numbers.py`` runs) fails where a block differs from it or ``numbers.json``
differs from the shipped artefacts::

    python -m workbench compare --no-render --out /tmp/cmp
    python docs/gen_numbers.py --compare /tmp/cmp/metrics.json --write   # refresh everything
    python docs/gen_numbers.py --write                                   # artefacts only
    python docs/gen_numbers.py --check
"""

from __future__ import annotations

import argparse
import datetime
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
NUMBERS = ROOT / "docs" / "numbers.json"
SAC_SETS = ("sac", "sac-paper", "sac-dr")
#: the pages whose blocks are filled and checked
PAGES = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "benchmarks" / "README.md")
REFRESH = "run python docs/gen_numbers.py --write"
BLOCK = re.compile(r"<!-- numbers:(?P<name>[a-z0-9-]+) -->(?P<body>.*?)<!-- /numbers:(?P=name) -->", re.S)


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def sac_numbers() -> dict:
    out = {}
    for name in SAC_SETS:
        path = ROOT / "models" / name / "metadata.json"
        meta = json.loads(path.read_text())
        first = meta["sample_efficiency"]["first_reached"]
        out[name] = {
            "source": _rel(path),
            "run_budget_s": meta["config"]["max_wall_s"],
            "selected_episodes": meta["episodes"],
            "selected_wall_s": round(meta["wall_s"], 1),
            "eval_q2_0": [e["q2_0"] for e in meta["policy"]["best"]["eval"]],
            "eval_peak_rad": [round(e["peak_q2_rad"], 4) for e in meta["policy"]["best"]["eval"]],
            "first_past_0_32_episodes": [None if r is None else r["episodes"] for r in first],
        }
    return out


def trajopt_numbers() -> list[dict]:
    rows = []
    for path in sorted((ROOT / "models" / "trajopt").glob("*.npz")):
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
        rows.append({"source": _rel(path), "q2_0": meta["scenario"]["q2_0"], "limits": meta["scenario"]["limits"],
                     "rate_margin": meta["settings"]["rate_margin"],
                     "predicted_peak_rad": round(meta["predicted_peak_rad"], 4)})
    return sorted(rows, key=lambda r: (-r["rate_margin"], r["limits"] != "paper", -r["q2_0"]))


def compare_numbers(metrics: Path) -> dict:
    rows = []
    for e in json.loads(metrics.read_text()):
        rows.append({
            "reference": e["reference"], "q2_0": e["scenario"]["q2_0"], "status": e["status"],
            "peak_q2_rad": round(e["peak_q2_rad"], 4), "optimality_gap": round(e["optimality_gap"], 4),
            "y_e_max_mm": float(f"{e['task1']['y_e_max_mm']:.3g}"),
            "orientation_max_mrad": float(f"{e['task1']['orientation_max_mrad']:.3g}"),
            "impulse_Ns": round(e["thrust"]["impulse_Ns"], 3),
            "torque_peak_ratio": round(e["limits"]["torque_peak_ratio"], 3),
        })
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return {"command": "workbench compare --no-render (the shipped defaults)",
            "commit": commit.stdout.strip() or "unknown", "date": datetime.date.today().isoformat(), "rows": rows}


def _defaults(fn) -> dict:
    import inspect
    return {k: v.default for k, v in inspect.signature(fn).parameters.items()
            if isinstance(v.default, (int, float)) and not isinstance(v.default, bool)}


def code_numbers() -> dict:
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from baselines.energy import EnergyPumping
    from workbench.control.kernels.observer import LAG_MAX
    from workbench.control.robust import OBSERVER_GAIN, ObserverController, StateEstimate
    observer = _defaults(ObserverController.__init__)
    return {
        "source": "workbench/control/robust.py, workbench/control/kernels/observer.py, baselines/energy.py",
        "observer": {"observer_gain": OBSERVER_GAIN, "latency_s": observer["latency_s"], "lag_max_steps": LAG_MAX},
        "estimator": {k: v for k, v in _defaults(StateEstimate.__init__).items()
                      if k in ("noise_q", "noise_qdot", "accel_std")},
        "energy_law": {k: v for k, v in _defaults(EnergyPumping.__init__).items()
                       if k in ("phase_deg", "phase_slope_deg", "phase_saturation_rad", "final_lead",
                                "final_late", "rate_hz")},
    }


def compute(compare: dict) -> dict:
    return {"generated_by": "docs/gen_numbers.py", "sac": sac_numbers(), "trajopt": trajopt_numbers(),
            "defaults": code_numbers(), "compare": compare}


# --- rendering: one function per block name -------------------------------------------------------

def _angles(v: float) -> str:
    return f"{v:g}"


def _span(values, fmt) -> str:
    lo, hi = fmt(min(values)), fmt(max(values))
    return lo if lo == hi else f"{lo}-{hi}"


def _by_reference(n: dict) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in n["compare"]["rows"]:
        out.setdefault(r["reference"], []).append(r)
    return out


def render_compare_table(n: dict) -> str:
    groups = _by_reference(n)
    angles = " / ".join(_angles(r["q2_0"]) for r in next(iter(groups.values())))
    lines = [f"| reference | peak abs(q2) [rad] from q2_0 = {angles} rad | of the optimum "
             "| task-1 error max: y_e [mm], orientation [mrad] | thrust impulse [N s] |",
             "| --- | --- | --- | --- | --- |"]
    for ref, rows in groups.items():
        peaks = " / ".join(f"{r['peak_q2_rad']:.2f}" for r in rows)
        gap = _span([r["optimality_gap"] for r in rows], lambda g: f"{100 * g:.0f}") + " %"
        y_e = max(r["y_e_max_mm"] for r in rows)
        ori = max(r["orientation_max_mrad"] for r in rows)
        imp = _span([r["impulse_Ns"] for r in rows], lambda x: f"{x:.1f}")
        lines.append(f"| `{ref}` | {peaks} | {gap} | {y_e:.2g}, {ori:.2g} | {imp} |")
    return "\n\n" + "\n".join(lines) + "\n\n"


def render_compare_provenance(n: dict) -> str:
    c = n["compare"]
    return f"`{c['command']}` at commit `{c['commit']}`, {c['date']}"


def render_impulse_range(n: dict) -> str:
    return _span([r["impulse_Ns"] for r in n["compare"]["rows"]], lambda x: f"{x:.1f}")


def render_energy_gap(n: dict) -> str:
    return _span([r["optimality_gap"] for r in _by_reference(n)["energy"]], lambda g: f"{100 * g:.0f}") + " %"


def render_sac_table(n: dict) -> str:
    lines = ["| set | run budget [min] | selected policy: episodes, wall time [min] "
             "| its evaluation peaks [rad] | first evaluation past 0.32 rad [episodes] |",
             "| --- | --- | --- | --- | --- |"]
    for name, s in n["sac"].items():
        peaks = " / ".join(f"{p:.3f}" for p in s["eval_peak_rad"])
        first = " / ".join("never" if e is None else str(e) for e in s["first_past_0_32_episodes"])
        lines.append(f"| `{name}` | {s['run_budget_s'] / 60:.1f} | {s['selected_episodes']}, "
                     f"{s['selected_wall_s'] / 60:.1f} | {peaks} | {first} |")
    return "\n\n" + "\n".join(lines) + "\n\n"


def render_sac_paper_peak(n: dict) -> str:
    return f"{n['sac']['sac-paper']['eval_peak_rad'][0]:.2f}"


def render_sac_paper_episodes(n: dict) -> str:
    return str(n["sac"]["sac-paper"]["selected_episodes"])


def render_trajopt_table(n: dict) -> str:
    lines = ["| q2_0 [rad] | limits | rate margin | predicted peak abs(q2) [rad] |", "| --- | --- | --- | --- |"]
    lines += [f"| {_angles(r['q2_0'])} | {r['limits']} | {r['rate_margin']:g} | {r['predicted_peak_rad']:.4f} |"
              for r in n["trajopt"]]
    return "\n\n" + "\n".join(lines) + "\n\n"


def render_observer_options(n: dict) -> str:
    o, e = n["defaults"]["observer"], n["defaults"]["estimator"]
    lines = ["| option | default | meaning |", "| --- | --- | --- |",
             f"| `observer_gain` | {o['observer_gain']:g} rad/s (`OBSERVER_GAIN`) "
             "| `K_O`; 0 keeps the bookkeeping (the predicted acceleration) without estimating |",
             "| `arm_observer_gain` | `observer_gain` | the arm joints' own `K_O` |",
             f"| `latency_s` | {o['latency_s']:g} | the actuation latency the residual assumes "
             f"(whole steps, up to `LAG_MAX` = {o['lag_max_steps']} steps) |",
             f"| `noise_q`, `noise_qdot` | {1e3 * e['noise_q']:g} mrad, {1e3 * e['noise_qdot']:g} mrad/s "
             "| the sensor noise the filter is designed for |",
             f"| `accel_std` | {e['accel_std']:g} rad/s^2 | the acceleration the model may miss "
             "(the filter's process noise) |"]
    return "\n\n" + "\n".join(lines) + "\n\n"


def render_observer_gain(n: dict) -> str:
    return f"{n['defaults']['observer']['observer_gain']:g} rad/s"


def render_estimator_noise(n: dict) -> str:
    e = n["defaults"]["estimator"]
    return (f"`noise_q = {1e3 * e['noise_q']:g} mrad`, `noise_qdot = {1e3 * e['noise_qdot']:g} mrad/s` "
            f"and an acceleration the model may miss of `accel_std = {e['accel_std']:g} rad/s^2`")


def render_energy_phase(n: dict) -> str:
    e = n["defaults"]["energy_law"]
    return (f"`psi_0 = {e['phase_deg']:g} deg`, `k_psi = {e['phase_slope_deg']:g} deg/rad`, "
            f"`rho_sat = {e['phase_saturation_rad']:g} rad`")


def render_energy_final(n: dict) -> str:
    e = n["defaults"]["energy_law"]
    return f"`f_late = {e['final_late']:g}`, `f_lead = {e['final_lead']:g}`"


def render_energy_rate(n: dict) -> str:
    return f"{n['defaults']['energy_law']['rate_hz']:g} Hz"


def render_trajopt_lqr_table(n: dict) -> str:
    groups = _by_reference(n)
    lqr = {r["q2_0"]: r for r in groups["trajopt-lqr"]}
    lines = ["| q2_0 [rad] | replay peak [rad] | LQR peak [rad] | difference | torque peak ratio replay / LQR "
             "| task 1 max (LQR): y_e [mm], orientation [mrad] |", "| --- | --- | --- | --- | --- | --- |"]
    for r in groups["trajopt"]:
        s = lqr[r["q2_0"]]
        lines.append(f"| {_angles(r['q2_0'])} | {r['peak_q2_rad']:.4f} | {s['peak_q2_rad']:.4f} "
                     f"| {100 * (s['peak_q2_rad'] / r['peak_q2_rad'] - 1):+.2f} % "
                     f"| {r['torque_peak_ratio']:.2f} / {s['torque_peak_ratio']:.2f} "
                     f"| {s['y_e_max_mm']:.2g}, {s['orientation_max_mrad']:.2g} |")
    return "\n\n" + "\n".join(lines) + "\n\n"


RENDER = {name[len("render_"):].replace("_", "-"): f for name, f in globals().copy().items()
          if name.startswith("render_")}


def fill(text: str, numbers: dict) -> str:
    def sub(m: re.Match) -> str:
        name = m["name"]
        if name not in RENDER:
            raise SystemExit(f"unknown numbers block {name!r} (known: {', '.join(sorted(RENDER))})")
        return f"<!-- numbers:{name} -->{RENDER[name](numbers)}<!-- /numbers:{name} -->"
    return BLOCK.sub(sub, text)


def problems(numbers: dict) -> list[str]:
    """What differs: ``numbers.json`` from the artefacts, a page's block from ``numbers.json``."""
    out = []
    fresh = compute(numbers["compare"])
    for key in ("sac", "trajopt", "defaults"):
        if fresh[key] != numbers[key]:
            out.append(f"docs/numbers.json [{key!r}] differs from the shipped artefacts: {REFRESH}")
    for page in PAGES:
        if page.exists():
            text = page.read_text()
            if fill(text, numbers) != text:
                out.append(f"{_rel(page)}: a numbers block differs from docs/numbers.json: {REFRESH}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--compare", type=Path, metavar="METRICS.json", help="a default comparison's metrics.json")
    ap.add_argument("--write", action="store_true", help="write docs/numbers.json and fill every page's blocks")
    ap.add_argument("--check", action="store_true", help="exit 1 where anything differs")
    args = ap.parse_args(argv)
    old = json.loads(NUMBERS.read_text()) if NUMBERS.exists() else None
    if args.compare:
        compare = compare_numbers(args.compare)
    elif old is not None:
        compare = old["compare"]
    else:
        raise SystemExit("no docs/numbers.json yet: give --compare METRICS.json")
    if args.check:
        found = problems(old) if old is not None else ["docs/numbers.json is missing"]
        print("\n".join(found) or "numbers: all blocks match docs/numbers.json and the artefacts")
        return 1 if found else 0
    numbers = compute(compare)
    if args.write:
        NUMBERS.write_text(json.dumps(numbers, indent=1) + "\n")
        for page in PAGES:
            if page.exists():
                text = page.read_text()
                new = fill(text, numbers)
                if new != text:
                    page.write_text(new)
                    print(f"filled {_rel(page)}")
    else:
        print(json.dumps(numbers, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
