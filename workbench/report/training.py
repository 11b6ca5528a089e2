"""A training-curve page for each reference that declares one (the paper's SAC training figure).

The comparison read the curve and its ``metadata.json`` (:class:`~workbench.results.compare.TrainingCurve`);
this page only draws them.
"""

from __future__ import annotations

import textwrap
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from workbench.report.format import MONO, PALETTE, new_page

if TYPE_CHECKING:
    from workbench.results.compare import ReferenceInfo, TrainingCurve

METADATA_LINES = 18
#: characters of a line of the side text (it ends inside the page)
SIDE_WIDTH = 44


def page_title(ref: ReferenceInfo) -> str:
    return f"{ref.name}: mean episodic reward during training"


#: the metadata entries the page shows, in order, with their labels (the rest is in the file itself)
METADATA_SHOWN = (("algorithm", "algorithm"), ("reward_description", "reward"), ("steps", "agent steps"),
                  ("gradient_steps", "gradient steps"), ("finished", "finished"), ("project_version", "workbench"),
                  ("command", "command"))


def metadata_lines(curve: TrainingCurve) -> list[str]:
    """What the metadata says of the run, ``label: value`` each: the entries of :data:`METADATA_SHOWN`, the
    sessions it took, the commit (with a word where the tree had uncommitted changes)."""
    if curve.metadata_error:
        return [curve.metadata_error]
    meta = curve.metadata or {}
    lines = []
    for key, label in METADATA_SHOWN:
        v = meta.get(key)
        if isinstance(v, (str, int, float)) and not isinstance(v, bool) and str(v):
            lines.append(f"{label}: {v}")
    sessions = meta.get("sessions")
    if isinstance(sessions, list) and sessions:
        lines.append(f"sessions: {len(sessions)}" + (" (resumed)" if len(sessions) > 1 else ""))
    commit = meta.get("git_commit")
    if isinstance(commit, str) and commit:
        dirty = meta.get("git_dirty") is True
        lines.append(f"commit: {commit[:10]}" + (" with uncommitted changes" if dirty else ""))
    return lines[:METADATA_LINES]


def _fmt(value: object, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def efficiency_lines(curve: TrainingCurve) -> list[str]:
    """Sample efficiency (episodes and wall time until an evaluation first reached the paper's
    0.32 rad, from each initial angle), throughput and the setting, where the metadata records them."""
    meta = curve.metadata or {}
    lines: list[str] = []
    eff = meta.get("sample_efficiency")
    if isinstance(eff, dict) and isinstance(eff.get("first_reached"), list):
        lines.append(f"first evaluation >= {eff.get('threshold_rad', 0.32):g} rad")
        lines.append(f"  (the paper: ~{eff.get('paper_episodes', 1300)} episodes of training)")
        lines.append("  q2_0    episodes  wall [min]")
        for row in eff["first_reached"]:
            if not isinstance(row, dict):
                continue
            wall = row.get("wall_s")
            never = row.get("episodes") is None
            lines.append(f"  {row.get('q2_0', 0.0):+5.2f}   {'never' if never else _fmt(row.get('episodes'), '>5d'):>8}"
                         f"  {'' if never else _fmt(None if wall is None else wall / 60.0, '>9.1f')}")
    thr = meta.get("throughput")
    if isinstance(thr, dict):
        lines.append(f"throughput {_fmt(thr.get('agent_steps_per_s'), '.0f')} agent steps/s, "
                     f"{_fmt(thr.get('gradient_steps_per_s'), '.0f')} gradient steps/s")
        lines.append(f"  ({thr.get('n_envs')} environment process(es), {thr.get('torch_threads')} torch thread(s))")
    return lines


def training_page(ref: ReferenceInfo) -> Figure:
    curve = ref.training_curve
    assert curve is not None
    fig = new_page(page_title(ref), f"The reference's training (the paper's figure of the agent's training), "
                   f"from {curve.source}.")
    if curve.missing:
        fig.text(0.5, 0.5, f"No training curve: {curve.source} does not exist\n"
                 "(the policy was not trained here, or its curve was not shipped).",
                 ha="center", va="center", fontsize=12, color="0.3")
        return fig
    if curve.columns is None:
        fig.text(0.5, 0.5, f"The training curve could not be read: {curve.error}", ha="center", va="center",
                 fontsize=12, color="0.3")
        return fig
    c = curve.columns
    ax = fig.add_axes((0.08, 0.1, 0.6, 0.74))
    ax.plot(c["timesteps"], c["mean_episode_reward"], color=PALETTE[0], lw=1.4, marker=".", ms=3)
    ax.set_xlabel("timesteps", fontsize=9)
    ax.set_ylabel("mean episodic reward", fontsize=9)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=8)
    top = ax.secondary_xaxis("top", functions=(
        lambda x: np.interp(x, c["timesteps"], c["episodes"]),
        lambda e: np.interp(e, c["episodes"], c["timesteps"])))
    top.set_xlabel("episodes", fontsize=9)
    top.tick_params(labelsize=8)
    info = [f"points         {len(c['timesteps'])}",
            f"timesteps      {c['timesteps'][-1]:.0f}",
            f"episodes       {c['episodes'][-1]:.0f}",
            f"wall time      {c['wall_s'][-1] / 60:.1f} min",
            f"final reward   {c['mean_episode_reward'][-1]:.4g}",
            f"best reward    {np.max(c['mean_episode_reward']):.4g}", ""]
    eff = efficiency_lines(curve)
    if eff:
        info += [*eff, ""]
    meta = metadata_lines(curve)
    if meta:
        info += ["the run (metadata.json)", *meta]
    lines = [w for line in info for w in (textwrap.wrap(line, SIDE_WIDTH, subsequent_indent="  ",
                                                         break_on_hyphens=False) or [""])]
    fig.text(0.71, 0.84, "\n".join(lines), family=MONO, fontsize=7.5, va="top", linespacing=1.4)
    return fig
