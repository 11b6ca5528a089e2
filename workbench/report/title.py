"""The title page: what ran; the plant, controller and limit settings it ran with; provenance."""

from __future__ import annotations

import math
import textwrap
from typing import TYPE_CHECKING

from matplotlib.figure import Figure

from workbench.paper import EPISODE_S, PAPER_AMPLITUDE
from workbench.report.format import MONO, fmt, fmt_q2, new_page, thrust_basis

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult, RunSettings
    from workbench.scenario import Scenario


def _setup_lines(s: RunSettings, base: Scenario) -> list[str]:
    """The captured plant, controller and limit settings."""
    if s.error and not math.isfinite(s.timestep_s):
        return [f"model          {s.model_path}: not loaded", *textwrap.wrap(s.error, 64, subsequent_indent=" " * 15)]
    lines = [
        f"model          {s.model_path}, timestep {s.timestep_s * 1e3:g} ms",
        f"mass           {s.total_mass_kg:.3f} kg total, arm {s.arm_mass_kg:.3f} kg",
        f"platform       |F_x|,|F_y| <= {s.platform_force_N:g} N, |tau_z| <= {s.platform_torque_Nm:g} N m",
        f"controller     {s.controller}, mode {base.mode}",
    ]
    if s.error:
        lines += textwrap.wrap(f"               {s.error}", 64, subsequent_indent=" " * 15)
    if s.gains is not None:
        lines.append(f"gains          w1 {s.gains.omega1:g} rad/s (task 1), w2 {s.gains.omega2:g} rad/s "
                     f"(task 2), zeta {s.gains.zeta:g}")
    if s.cond_limit:
        lines.append(f"singular stop  cond(J_bar) > {s.cond_limit:g}")
    lines += [
        f"references     q5_ref, q7_ref in [{base.ref_min:g}, {base.ref_max:g}] rad, "
        f"rate <= {base.rate_limit:g} rad/s",
        f"Kinova torque  {', '.join(f'{v:g}' for v in s.torque_limit)} N m (q4..q10, saturated)",
        f"Kinova speed   {', '.join(f'{v:g}' for v in s.speed_limit)} rad/s "
        + ("(reported)" if base.limits == "paper" else "(enforced where planned)"),
    ]
    return lines


def title_page(result: CompareResult) -> Figure:
    cfg, p = result.config, result.provenance
    base = cfg.base
    fig = new_page("Swing-up comparison",
                   "References x initial angles on one plant: a cable-suspended aerial platform with a "
                   "Kinova Gen3, under the hierarchical whole-body controller (Das, Vu & Ott).")
    n_ok = sum(e.status == "ok" for e in result.episodes)
    ran = [
        "WHAT RAN",
        f"references     {', '.join(r.name for r in result.references)}",
        f"q2(0) [rad]    {', '.join(fmt_q2(q) for q in cfg.q2_0)}",
        f"episodes       {len(result.episodes)} ({n_ok} ok, {len(result.episodes) - n_ok} not ok)",
        f"duration       {base.duration_s:g} s at 1 kHz",
        f"swing axis     {base.mode}"
        + ("  (tau[q2] = 0 exactly)" if base.mode == "passive" else "  (F2[q2] = -(g2 + tau_u,2))"),
        f"limit profile  {base.limits}",
        f"seed           {base.seed}",
        f"jobs           {cfg.jobs} processes",
        f"wall time      {result.wall_s:.1f} s (episodes, analysis, frames)",
        "",
    ]
    for r in result.references:  # name and class; its description and rate indented below, as one entry
        ran.append(f"{r.name:<14} {r.target or r.spec}")
        about = " ".join(part for part in (r.label, f"(rate {fmt(r.rate_hz)} Hz)" if r.rate_hz else "",
                                           f"NOT LOADED: {r.error}" if r.error else "") if part)
        if about:
            ran += textwrap.wrap(about, 62, initial_indent=" " * 17, subsequent_indent=" " * 17,
                                 break_on_hyphens=False)
    if any(not r.rate_hz for r in result.references):
        ran += textwrap.wrap("(a reference without a stated rate is called at the rate it sets when constructed)",
                             77)
    setup = ["PLANT, CONTROLLER, LIMITS", *_setup_lines(result.settings, base)]
    setup += textwrap.wrap(f"thrust         {thrust_basis(result)}", 80, subsequent_indent=" " * 15)
    setup += [
        f"paper's target {PAPER_AMPLITUDE:g} rad in {EPISODE_S:g} s (time-to-reach column)",
        "",
        "RENDERING",
    ]
    rend = result.render
    if not rend.requested:
        setup.append("skipped (--no-render)")
    elif rend.unavailable:
        setup += textwrap.wrap(f"no frames: {rend.unavailable}", 64)
    else:
        setup.append(f"MUJOCO_GL={rend.backend}: {rend.backend_description or rend.backend or ''}")
        if rend.failures:
            setup += textwrap.wrap("tried first: " + "; ".join(f"{b}: {w}" for b, w in rend.failures.items()), 64)
    prov = ["PROVENANCE",
            f"project        swing-up-workbench {p.get('project_version')}",
            f"commit         {p.get('git_commit')}" + (" (uncommitted changes)" if p.get("git_dirty") else ""),
            f"date           {p.get('date_utc')}",
            f"host           {p['machine']['host']}",
            f"platform       {p['machine']['platform']}"]
    prov += textwrap.wrap(f"cpu            {p['machine']['cpu']} ({p['machine']['cpus']} usable)", 64,
                          subsequent_indent=" " * 15)
    if p.get("command"):
        prov += textwrap.wrap(f"command        {p['command']}", 64, subsequent_indent=" " * 15)
    prov.append("")
    prov.append("PACKAGES")
    prov += [f"{k:<18} {v}" for k, v in p["packages"].items()]
    line = 7.6 * 1.45 / 72.0 / fig.get_figheight()  # one text line, as a fraction of the page's height
    left, right = ran, prov
    if 0.87 - line * (len(ran) + 1) < 0.06 + line * len(setup):  # many references: setup under the provenance
        right = [*prov, "", *setup]
    else:
        left = [*ran, *setup]
    fig.text(0.03, 0.87, "\n".join(left), family=MONO, fontsize=7.6, va="top", linespacing=1.45)
    fig.text(0.56, 0.87, "\n".join(right), family=MONO, fontsize=7.6, va="top", linespacing=1.45)
    return fig
