"""Typed comparison results built here (no simulation), for the report's tests."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from workbench.analysis.metrics import EpisodeMetrics
from workbench.compare import CompareConfig, EpisodeOutcome, ReferenceInfo
from workbench.results.compare import CompareResult, RenderSummary, RunSettings
from workbench.scenario import Scenario
from workbench.sim.trace import COLUMNS, Trace

DT = 0.001


OMEGA = 2.5  # the synthetic swing's frequency [rad/s]


PROVENANCE = {"project_version": "0", "git_commit": "0" * 40, "date_utc": "today", "command": "test",
              "machine": {"host": "h", "platform": "p", "cpu": "c", "cpus": 1}, "packages": {}}


def swinging_trace(duration: float, amplitude: float, lead: float) -> Trace:
    """q2 = amplitude cos(OMEGA t) and both elbows a sinusoid ``lead`` rad ahead of the swing's velocity."""
    t = np.arange(round(duration / DT)) * DT
    arrays = {name: np.zeros((len(t),) if w is None else (len(t), w)) for name, w in COLUMNS.items()}
    arrays["t"] = t
    arrays["q"][:, 1] = amplitude * np.cos(OMEGA * t)
    arrays["qdot"][:, 1] = -amplitude * OMEGA * np.sin(OMEGA * t)
    arrays["ref"][:] = 0.7 * np.sin(OMEGA * t + lead)[:, None]
    arrays["ref_raw"][:] = arrays["ref"]
    return Trace(**arrays)


def outcome(tmp: Path, ref: ReferenceInfo, sc: Scenario, index: int, trace: Trace | None,
            status: str = "ok") -> EpisodeOutcome:
    stem = f"{ref.name}_{index}"
    metrics = EpisodeMetrics.failed(ref.name, sc, status, "" if status == "ok" else "it broke")
    path = None
    if trace is not None:
        path = tmp / f"{stem}.npz"
        trace.save(path)
        metrics = replace(metrics, peak_q2_rad=float(np.max(np.abs(trace.q[:, 1]))))
    return EpisodeOutcome(ref, sc, index, stem, metrics, trace_path=path)


def make_result(tmp: Path, refs: list[ReferenceInfo], traces: dict[tuple[str, int], Trace | None],
                q2_0: tuple[float, ...] = (0.1, 0.0), duration: float = 6.0,
                analysis: dict | None = None, status: dict[tuple[str, int], str] | None = None) -> CompareResult:
    config = CompareConfig(references=tuple(r.name for r in refs), q2_0=q2_0, base=Scenario(duration_s=duration),
                           jobs=1, render=False, progress=False, analysis=analysis is not None)
    episodes = [outcome(tmp, r, sc, i, traces.get((r.name, i)), (status or {}).get((r.name, i), "ok"))
                for r in refs for i, sc in enumerate(config.scenarios())]
    return CompareResult(config=config, references=refs, episodes=episodes, analysis=analysis,
                         render=RenderSummary(requested=False), provenance=PROVENANCE,
                         settings=RunSettings(model_path="models/sam.xml", rest_wrench=(0.0, 7e-8, 0.0)), wall_s=0.0)


def page_texts(fig) -> list[str]:
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [t.get_text() for t in ax.texts] + [ax.get_title(loc="left")]
    return out
