"""``workbench compare``: references x initial angles -> report.pdf, metrics.json/.csv, traces."""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.cli.common import (
    add_scenario_args,
    finite_float,
    int_range,
    path_arg,
    reference_file,
    refuse_shared_paths,
    scenario_from_args,
)
from workbench.paper import INITIAL_ANGLES, PAPER_AMPLITUDE

if TYPE_CHECKING:
    from workbench.compare import CompareResult


#: argparse type of ``--jobs``: an integer from 1 to 64
positive_jobs = int_range(1, 64, "processes")


def add_parser(sub: argparse._SubParsersAction) -> None:
    from workbench.results.compare import DEFAULT_REFERENCES, default_jobs
    from workbench.timeouts import TIMEOUT_PER_SIM_S, TIMEOUT_STARTUP_S

    p = sub.add_parser(
        "compare", help="run references x initial angles and write the PDF report (the main job)",
        description="Run every reference on every initial angle (each episode in its own process), "
        "then write report.pdf, metrics.json, metrics.csv and the traces under --out (locked for the run). A "
        "reference that fails or diverges is marked in the report and the others complete; outputs are written "
        "atomically, and not at all where every episode failed. A --reference that does not resolve is refused "
        f"before any work. Defaults: references {', '.join(DEFAULT_REFERENCES)}; q2(0) = "
        f"{', '.join(f'{q:g}' for q in INITIAL_ANGLES)} rad; 15 s; passive swing axis; paper limits.")
    p.add_argument("--reference", action="append", metavar="NAME",
                   help="a registered name, module:Class or path/to/file.py:Class (repeatable; "
                   f"default {' '.join(DEFAULT_REFERENCES)})")
    add_scenario_args(p, multi_q2=True)
    p.add_argument("--out", type=path_arg("folder path"), default=Path("reports"), metavar="DIR",
                   help="output folder (default reports/)")
    p.add_argument("--json", type=path_arg("file path"), metavar="FILE",
                   help="also write the metrics list here (atomically)")
    p.add_argument("--sweep", type=path_arg("file path"), default=None, metavar="SWEEP.json",
                   help="the robustness sweep whose scores join the comparison table; refused unless it ran the "
                   "same horizon, shaping, limits, mode and model (default: $WORKBENCH_SWEEP, else "
                   "DIR/sweep/sweep.json, where `workbench sweep` writes: used where it applies, else skipped with "
                   "a warning)")
    p.add_argument("--no-render", action="store_true", help="skip the MuJoCo filmstrip (and videos)")
    p.add_argument("--video", action="store_true", help="also write an MP4 per episode under DIR/videos/")
    p.add_argument("--full-traces", action="store_true",
                   help="write the traces in float64 (about 6 MB an episode) instead of the compact float32 layout "
                   "(under 1 MB; all columns, what the report shows)")
    p.add_argument("--jobs", type=positive_jobs, default=None, metavar="N",
                   help=f"episodes run at once, each in its own process (default {default_jobs()}, the usable CPUs)")
    p.add_argument("--episode-timeout", type=finite_float(0.1, 1e6, "s", allow_inf=True), metavar="S",
                   help="wall-clock limit of one episode; past it the episode is stopped and marked timeout "
                   f"(default {TIMEOUT_STARTUP_S:g} s + {TIMEOUT_PER_SIM_S:g} x the duration; inf: none)")
    p.set_defaults(func=run)


def _config_sets_q2(path: Path | None) -> bool:
    if path is None:
        return False
    data = tomllib.loads(path.read_text())  # already validated by Scenario.from_toml
    table = data["scenario"] if isinstance(data.get("scenario"), dict) else data
    return "q2_0" in table


def run(args: argparse.Namespace) -> int:
    from workbench.compare import DEFAULT_REFERENCES, CompareConfig, EpisodeInterrupted, compare, default_jobs

    base = scenario_from_args(args)  # validates --config and the options (ScenarioError: exit 2)
    refuse_shared_paths({"--json": args.json}, {"--config": args.config, "--sweep": args.sweep,
                                                **{f"--reference {spec}": reference_file(spec)
                                                   for spec in args.reference or ()}})
    if args.q2_0:
        q2s = tuple(args.q2_0)
    elif _config_sets_q2(args.config):
        q2s = (base.q2_0,)
    else:
        q2s = INITIAL_ANGLES
    config = CompareConfig(references=tuple(args.reference or DEFAULT_REFERENCES), q2_0=q2s, base=base,
                           jobs=args.jobs or default_jobs(), render=not args.no_render,
                           video=args.video and not args.no_render, episode_timeout_s=args.episode_timeout,
                           full_traces=args.full_traces, references_given=args.reference is not None)
    try:
        result = compare(config, args.out, args.json, sweep=args.sweep)
    except EpisodeInterrupted as exc:
        sys.stderr.write(f"workbench compare: interrupted: {exc}; the previous outputs were left as they were\n")
        return 130
    _summary(result, args.out, args.json)
    return 0 if result.ok else 1


def _summary(result: CompareResult, out: Path, json_path: Path | None = None) -> None:
    """The comparison on the terminal: one line per episode, the reasons, where the outputs went (or that
    nothing was written)."""
    from workbench.report import fmt

    print(f"{'reference':<16} {'q2(0)':>6} {'status':<9} {'peak|q2|':>9} {f't({PAPER_AMPLITUDE:g})':>8} "
          f"{'gap':>6} {'y_e max':>8} {'impulse':>8}")
    for e in result.episodes:
        m = e.metrics
        t_reach = m.time_to_reach.t_s if m.time_to_reach is not None else None
        print(f"{e.reference.name:<16} {e.scenario.q2_0:>6g} {e.status:<9} {fmt(m.peak_q2_rad):>9} "
              f"{fmt(t_reach):>8} {fmt(m.optimality_gap):>6} "
              f"{fmt(m.task1.y_e_max_mm):>8} {fmt(m.thrust.impulse_Ns):>8}")
    reasons = {}
    for e in result.episodes:
        if e.status != "ok":
            reasons.setdefault(f"{e.reference.name}: {e.status}: {e.metrics.reason}", None)
    for r in reasons:
        print(f"  not ok: {r}")
    rend = result.render
    errors = sorted({e.render_error for e in result.episodes if e.render_error})
    if not rend.requested:
        frames = "skipped"
    elif rend.unavailable:
        frames = f"not rendered ({rend.unavailable})"
    else:
        frames = f"MUJOCO_GL={rend.backend}" if rend.backend else "none (no trace to show)"
    if errors:
        frames += f"; render errors: {'; '.join(errors)}"
    if not result.written:
        print(f"wrote nothing: no episode gave a result (each failed, crashed or timed out: the reasons above); "
              f"the previous outputs under {out}{' and --json' if json_path else ''} were left as they were")
        return
    print(f"wrote {out / 'report.pdf'}, metrics.json, metrics.csv, traces/"
          f"{', videos/' if result.config.video else ''} (episodes {result.wall_s:.1f} s wall, "
          f"report {result.report_s:.1f} s; frames: {frames})")
