"""The filmstrip: MuJoCo frames of every reference at the paper's instants (its snapshot figure).

The frames were rendered by the comparison; this page only lays them out.
"""

from __future__ import annotations

import textwrap
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from workbench.report.format import MAX_COLUMNS, chunks, fmt_q2, new_page, no_data, no_trace_text, panel_title, qcol
from workbench.report.format import colours as ref_colours

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult


def filmstrip_pages(result: CompareResult) -> list[Figure]:
    times = list(result.config.filmstrip_times)
    q0 = fmt_q2(result.config.q2_0[0])
    subtitle = (f"MuJoCo frames rendered offscreen at the paper's instants (section 5), q2(0) = {q0} rad; "
                "one row per reference, seen along the swing axis.")
    rend = result.render
    if not rend.requested or rend.unavailable:
        fig = new_page("Filmstrip", subtitle)
        if not rend.requested:
            msg = "Frames were not rendered: rendering was skipped (--no-render)."
        else:
            msg = "Frames could not be rendered: no offscreen OpenGL backend worked.\n\n" + "\n".join(
                textwrap.wrap(rend.unavailable or "", 110)) + (
                "\n\nOn Linux without a display MuJoCo renders with MUJOCO_GL=egl (Mesa's libEGL) or "
                "MUJOCO_GL=osmesa (Debian package libosmesa6).")
        fig.text(0.5, 0.55, msg, ha="center", va="center", fontsize=11, color="0.25", wrap=True)
        return [fig]
    pages = []
    film = result.filmstrip_episodes()
    for chunk in chunks(film, MAX_COLUMNS):
        fig = new_page("Filmstrip", subtitle + (f"  Backend: MUJOCO_GL={rend.backend}." if rend.backend else ""))
        n = len(chunk)
        grid = fig.add_gridspec(n, len(times), left=0.1, right=0.99, top=0.86, bottom=0.05,
                                hspace=0.28, wspace=0.03)
        for i, e in enumerate(chunk):
            fr = e.frames
            if fr is None:
                ax = fig.add_subplot(grid[i, :])
                why = f"render failed: {e.render_error}" if e.render_error else no_trace_text(e)
                no_data(ax, why, width=150)
                ax.set_facecolor("#f4f4f4")
                for side in ax.spines.values():
                    side.set_visible(False)
                ax.set_ylabel(e.reference.name, fontsize=10, weight="bold", color=ref_colours(result)[e.reference.name])
                if i == 0:
                    for j, t in enumerate(times):
                        fig.text(0.1 + (0.89 * (j + 0.5) / len(times)), 0.865, f"t = {t:g} s", ha="center",
                                 fontsize=9)
                continue
            for j, t in enumerate(times):
                ax = fig.add_subplot(grid[i, j])
                ax.set_xticks([])
                ax.set_yticks([])
                for side in ax.spines.values():
                    side.set_color("0.8")
                if i == 0:
                    panel_title(ax, f"t = {t:g} s", loc="center", fontsize=9)
                if j == 0:
                    ax.set_ylabel(e.reference.name, fontsize=10, weight="bold",
                                  color=ref_colours(result)[e.reference.name])
                if fr is not None and j < len(fr["present"]) and fr["present"][j]:
                    ax.imshow(fr["frames"][j], interpolation="antialiased")
                    q2 = fr["q"][j][qcol(2)]
                    ax.text(0.03, 0.04, f"q2 = {q2:+.2f} rad", transform=ax.transAxes, fontsize=7,
                            color="white", bbox={"facecolor": "black", "alpha": 0.5, "pad": 1.5, "lw": 0})
                else:
                    shape = fr["frames"].shape[1:] if fr is not None and len(fr["frames"]) else (360, 480, 3)
                    ax.imshow(np.full(shape, 244, np.uint8))
                    if fr is not None:
                        why = "the episode ended before this time"
                    elif e.render_error:
                        why = f"render failed: {e.render_error}"
                    else:
                        why = no_trace_text(e)
                    ax.text(0.5, 0.5, "\n".join(textwrap.wrap(why, 24)[:5]), transform=ax.transAxes,
                            ha="center", va="center", fontsize=6.5, color="0.4")
                    ax.set_facecolor("#f4f4f4")
        pages.append(fig)
    return pages
