"""``workbench sweep``: robustness sweeps (families x levels x seeds x references) on Dask -> sweep.json/.csv/.pdf."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.cli.common import add_controller_arg, finite_float, int_range, path_arg, scenario_from_args
from workbench.scenario import LIMIT_PROFILES, MODES

if TYPE_CHECKING:
    from workbench.results.sweep import SweepResult
    from workbench.worker import WorkerProcess


def add_parser(sub: argparse._SubParsersAction) -> None:
    from workbench.results.sweep import DEFAULT_SUCCESS_FRACTION
    from workbench.sweep.config import (
        DEFAULT_CONNECT_TIMEOUT_S,
        DEFAULT_OUT,
        DEFAULT_REFERENCES,
        DEFAULT_SEEDS,
        MAX_TARGET_RAD,
    )
    from workbench.sweep.families import FAMILIES

    p = sub.add_parser(
        "sweep", help="robustness sweeps: perturbation families x levels x seeds x references (Dask)",
        description="Run every reference under perturbations of the simulated plant (the controller and the "
        "references keep the nominal model), family by family and level by level, on a local Dask cluster or "
        "an existing one (--scheduler). Every episode is judged against one target shared by all references: "
        "--success-fraction of the optimum's nominal peak |q2| from the same initial angle, or --target-rad. An "
        "episode succeeds when it finishes ok, reaches the target and keeps task 1 within its goals; each part "
        "is also scored alone (swing, task 1, survival), and the earlier rule (against each reference's own "
        "nominal peak) is kept as a named column. A score is the mean over families of the mean success over "
        "levels (RealAIGym style). Writes sweep.json, sweep.csv and "
        "sweep.pdf under --out; every finished episode is cached, so an interrupted sweep resumes. "
        f"Families: {', '.join(FAMILIES)} (--list for units and default levels).")
    p.add_argument("--list", action="store_true", help="list the families, their units and default levels, and exit")
    p.add_argument("--reference", action="append", metavar="NAME",
                   help="a registered name, module:Class or path/to/file.py:Class (repeatable; default "
                   f"{' '.join(DEFAULT_REFERENCES)}: those that cannot be constructed are skipped with a warning)")
    add_controller_arg(p, repeatable=True)
    p.add_argument("--family", action="append", metavar="NAME", choices=list(FAMILIES),
                   help="a perturbation family (repeatable; default all)")
    p.add_argument("--levels", action="append", metavar="FAMILY=L1,L2,...",
                   help="levels of one family instead of its defaults (repeatable), e.g. payload_mass=0,0.5,1; "
                   "initial_state takes pairs Q2:Q2DOT, e.g. initial_state=0.1:0,0.1:1")
    p.add_argument("--seeds", default=None, metavar="N|S1,S2,...",
                   help=f"seeds of the random families: a count N (0..N-1) or a list (default {len(DEFAULT_SEEDS)}); "
                   "a deterministic family runs the first seed only")
    p.add_argument("--q2-0", type=finite_float(-1.5, 1.5, "rad"), dest="q2_0", metavar="RAD",
                   help="initial swing angle of every family but initial_state [rad] (default 0.1)")
    p.add_argument("--duration", type=finite_float(0.001, 600, "s"), metavar="S",
                   help="episode length [s] (default 15: trajopt's cached solutions are for 15 s)")
    p.add_argument("--mode", choices=MODES, help="swing axis: passive (default) or paper")
    p.add_argument("--limits", choices=LIMIT_PROFILES, help="paper (default) or hardware")
    p.add_argument("--config", type=path_arg("scenario file (FILE.toml)"), metavar="FILE.toml",
                   help="base scenario file (TOML, no perturbation keys); options override its values")
    p.add_argument("--success-fraction", type=finite_float(1e-6, 1.0, ""), default=DEFAULT_SUCCESS_FRACTION,
                   metavar="F", help="the target: this fraction of the optimum's nominal peak |q2| from the same "
                   f"initial angle, shared by every reference (default {DEFAULT_SUCCESS_FRACTION:g}; also the "
                   "fraction of the earlier relative rule)")
    p.add_argument("--target-rad", type=finite_float(1e-6, MAX_TARGET_RAD, "rad"), metavar="RAD",
                   help="a fixed target amplitude instead (e.g. the paper's 1 rad), shared by every reference")
    p.add_argument("--out", type=path_arg("folder path"), default=DEFAULT_OUT, metavar="DIR",
                   help="output folder (default reports/sweep/; its cache/ holds every finished episode)")
    p.add_argument("--json", type=path_arg("file path"), metavar="FILE", help="also write sweep.json here")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="send the episodes to this Dask scheduler, e.g. tcp://127.0.0.1:8786 (default: a local "
                   "cluster of --workers processes)")
    p.add_argument("--workers", type=int_range(1, 256, "processes"), metavar="N",
                   help="worker processes of the local cluster, one thread each (default: the usable CPUs)")
    p.add_argument("--connect-timeout", type=finite_float(0.1, 3600, "s"), default=DEFAULT_CONNECT_TIMEOUT_S,
                   metavar="S", help=f"how long to wait for --scheduler and its first worker (default "
                   f"{DEFAULT_CONNECT_TIMEOUT_S:g} s)")
    p.add_argument("--episode-timeout", type=finite_float(0.1, 1e6, "s", allow_inf=True), metavar="S",
                   help="wall-clock limit of one episode; past it its process is stopped and the episode marked "
                   "timeout (default, as workbench compare: 120 s + 10 x the duration; inf: none)")
    p.add_argument("--no-cache", action="store_true",
                   help="run every episode again (the results still go to the cache)")
    p.add_argument("--cache-dir", type=path_arg("folder path"), metavar="DIR",
                   help="the episode cache (default: cache/ under --out)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The command: check everything given, plan, lock the folders it writes, run, write; the exit code.

    0: every reference ran; 1: one failed (:meth:`~workbench.results.sweep.SweepResult.not_ok`: one
    line each on stderr; the outputs are still written); 2: bad input or a folder in use; 130: interrupted.
    """
    from workbench.sweep.families import family_table

    if args.list:
        print(family_table())
        return 0
    from workbench.sweep.server import host_process

    with host_process() as host:  # started first: it imports while this process checks and plans
        host.start()
        return _run(args, host)


def _run(args: argparse.Namespace, host: WorkerProcess) -> int:
    from workbench.lock import FolderLock
    from workbench.sweep.config import DEFAULT_SEEDS, SweepConfig, default_workers, parse_seeds
    from workbench.sweep.families import FAMILIES, parse_levels_option
    from workbench.sweep.outputs import check_outputs, write_outputs
    from workbench.sweep.run import SweepInterrupted, check_address, default_cache_dir, probe_scheduler, sweep

    out, json_path = check_outputs(args.out, args.json, args.cache_dir)
    if args.scheduler is not None:  # it must answer as a Dask scheduler within --connect-timeout, before any work
        probe_scheduler(check_address(args.scheduler), args.connect_timeout)
    levels = parse_levels_option(args.levels)
    families = tuple(args.family) if args.family else tuple(FAMILIES)
    base = scenario_from_args(args)
    controllers = tuple(args.controller) if args.controller else (base.controller,)
    base = base.replace(controller="nominal")  # each episode gets its controller from the plan
    config = SweepConfig(references=tuple(args.reference) if args.reference else None, controllers=controllers,
                         families=families,
                         levels=levels, seeds=parse_seeds(args.seeds) if args.seeds is not None else DEFAULT_SEEDS,
                         base=base, success_fraction=args.success_fraction, target_rad=args.target_rad,
                         scheduler=args.scheduler,
                         workers=args.workers or default_workers(), cache=not args.no_cache,
                         connect_timeout_s=args.connect_timeout, episode_timeout_s=args.episode_timeout)
    cache_dir = Path(args.cache_dir) if args.cache_dir else default_cache_dir(out)
    # the folders the run writes, each locked for the whole run (a second run on one is refused, exit 2):
    # one that exists now at once, the others (made by the lock) once the references and keys are known,
    # so that bad input leaves no folder behind.  The cache is locked in its own right even inside --out:
    # another run may name it as its --cache-dir beside another --out
    locks = [(out, "--out"), (cache_dir, "--cache-dir")]
    with contextlib.ExitStack() as held:
        taken: set[str] = set()

        def take(existing_only: bool) -> None:
            for folder, option in locks:
                if option not in taken and (not existing_only or Path(folder).is_dir()):
                    held.enter_context(FolderLock(folder, option))
                    taken.add(option)

        take(existing_only=True)
        try:
            result = sweep(config, cache_dir, out=out, on_planned=lambda: take(existing_only=False), host=host)
        except SweepInterrupted as exc:
            sys.stderr.write(f"workbench sweep: interrupted: {exc}\n")
            return 130
        written = write_outputs(result, Path(out), json_path)
    _summary(result)
    print(f"wrote {', '.join(str(p) for p in written)} ({result.computed} episodes run, {result.cached} cached, "
          f"{result.wall_s:.1f} s)")
    failed = result.not_ok()
    for name, why in failed.items():
        sys.stderr.write(f"workbench sweep: not ok: {name}: {why}\n")
    return 1 if failed else 0


def _summary(result: SweepResult) -> None:
    """The scores on the terminal: one line per reference, best first (by the combined rule)."""
    from workbench.report import fmt
    from workbench.report.sweep_scores import target_text
    from workbench.results.sweep import RULES

    by_rule = result.rule_scores()
    total = by_rule["combined"]
    head = {"combined": "score", "swing": "swing", "task1": "task1", "survival": "alive", "relative": "rel",
            "relative_swing": "relsw"}
    width = max([len("reference"), *map(len, result.references)]) + 1
    print(f"{'reference':<{width}} " + " ".join(f"{head[r]:>6}" for r in RULES))
    for ref in sorted(result.references, key=lambda r: -total.get(r, -1.0)):
        print(f"{ref:<{width}} " + " ".join(f"{fmt(by_rule[r].get(ref)):>6}" for r in RULES))
    print(f"(target: {target_text(result.target())}; score: survived, reached the target and kept task 1; "
          "swing, task1, alive: each part alone; rel, relsw: the earlier rule, against each reference's own nominal "
          "peak)")
