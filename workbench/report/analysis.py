"""The linearised analysis: the hanging equilibrium's modes beside the simulated swing period."""

from __future__ import annotations

import math
import textwrap
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from workbench.report.format import MONO, OK_COLOUR, PAGE, PALETTE, fmt, new_page
from workbench.report.tables import draw_table

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult


def analysis_page(result: CompareResult) -> Figure:
    fig = new_page("Linearised analysis",
                   "The closed loop linearised about the hanging equilibrium (state space x = (q, qdot), inputs "
                   "q5_ref, q7_ref; modes as python-control's damp gives them): its modes, and the swing period "
                   "it predicts beside the simulated one.")
    a = result.analysis
    if not a or "error" in a:
        why = (a or {}).get("error", "no episode ran, so the analysis was not run" if result.config.analysis
                            else "the analysis was switched off (CompareConfig.analysis = False)")
        fig.text(0.5, 0.5, "The linearised analysis is not available:\n" + "\n".join(textwrap.wrap(why, 100)),
                 ha="center", va="center", fontsize=11, color="0.3")
        return fig
    modes = a["modes"]
    header = ["mode", "poles", "main\ncoordinates", "natural freq.\n[rad/s]", "damping\nratio",
              "frequency\n[Hz]", "period\n[s]"]
    rows, colours = [], []
    gains = result.settings.gains
    bands = {"task 1 (w1)": gains.omega1, "task 2 (w2)": gains.omega2} if gains is not None else {}
    for m in modes:
        label = "swing" if m.get("swing") else ("oscillatory" if m["frequency_hz"] else "non-oscillatory")
        for what, w in bands.items():
            if not m.get("swing") and w and abs(m["natural_frequency_rad_s"] / w - 1) < 1e-3:
                label = what
        rows.append([label, str(m["poles"]), m["coordinates"], fmt(m["natural_frequency_rad_s"]),
                     fmt(m["damping_ratio"]), fmt(m["frequency_hz"]) if m["frequency_hz"] else "-",
                     fmt(m["period_s"]) if m["frequency_hz"] else "-"])
        colours.append(OK_COLOUR if m.get("swing") else "white")
    h = (len(rows) + 3.5) * 0.24 / PAGE[1]
    ax = fig.add_axes((0.03, 0.86 - h, 0.5, h))
    draw_table(ax, f"Modes of the closed loop ({a['mode']} swing axis), repeated poles grouped",
               header, rows, colours, [1.1, 0.55, 1.3, 0.9, 0.8, 0.8, 0.7], None, status_col=0, fontsize=7.5)
    swing = a["swing_mode"]
    sim, lin = a["period_sim_s"], a["period_linear_s"]
    diff = 100 * abs(sim / lin - 1) if isinstance(sim, float) and math.isfinite(sim) and lin else float("nan")
    text = [
        "SWING PERIOD",
        f"linearised        {fmt(lin)} s  ({fmt(swing['frequency_hz'])} Hz, damping {fmt(swing['damping_ratio'])})",
        f"simulated         {fmt(sim)} s  (small q2 oscillation over {a['period_run_s']:g} s, tasks held)",
        f"difference        {fmt(diff)} %",
        "",
        f"q2 at equilibrium {fmt(a['q2_eq_rad'])} rad;  |f(x_eq)| = {fmt(a['equilibrium_residual'])}",
        f"q2 share of the swing mode's eigenvector {fmt(swing.get('q2_share'))}",
        "",
        "The swing mode is the only lightly damped one: the controller places every",
        "other pair at its task bandwidths (critically damped), so the swing is what",
        "a reference has to excite through q5 and q7.",
    ]
    fig.text(0.03, 0.86 - h - 0.05, "\n".join(text), family=MONO, fontsize=7.8, va="top", linespacing=1.45)
    ax2 = fig.add_axes((0.62, 0.13, 0.35, 0.7))
    re_, im = np.array(a["poles_real"]), np.array(a["poles_imag"])
    ax2.scatter(re_, im, marker="x", color=PALETTE[0], s=30, label="closed-loop poles")
    sw = [m for m in modes if m.get("swing")]
    if sw:
        ax2.scatter([m["real"] for m in sw] * 2, [m["imag"] for m in sw] + [-m["imag"] for m in sw],
                    s=120, facecolors="none", edgecolors=PALETTE[1], label="swing mode")
    ax2.axvline(0, color="0.5", lw=0.7)
    ax2.axhline(0, color="0.5", lw=0.7)
    ax2.set_xscale("symlog", linthresh=1.0)
    ax2.set_xlabel("Re [1/s]  (symmetric log)", fontsize=8.5)
    ax2.set_ylabel("Im [rad/s]", fontsize=8.5)
    ax2.set_title("pole map", fontsize=9.5, loc="left")
    ax2.tick_params(labelsize=7.5)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7.5, loc="upper left")
    return fig
