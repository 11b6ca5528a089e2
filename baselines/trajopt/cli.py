"""``workbench optimize``: (re)compute the cached trajectory-optimisation solutions (``trajopt``).

Without ``--q2-0``/``--limits`` it computes the shipped default set: ``q2_0`` in the paper's
initial angles (:data:`workbench.paper.INITIAL_ANGLES`) times the ``paper`` and ``hardware``
limit profiles.  A solution already in the cache (same
plant, scenario, limits and settings) is kept unless ``--force`` is given.

Speed: the two signs of the final swing are solved at once in two processes (the wall time of
the slower instead of the sum), and each starts from the nearest cached solution that ends with
its sign (:func:`~baselines.trajopt.ocp.nearest_cached`: the problem itself under ``--force``,
else the closest initial angle of the same horizon) instead of the pumping-law guess, which
takes IPOPT a fraction of the iterations; ``--cold`` starts every solve from the pumping-law
guess (reproducible whatever the cache holds: how the shipped set was made).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from workbench.cli.common import add_scenario_args, scenario_from_args
from workbench.paper import INITIAL_ANGLES
from workbench.scenario import LIMIT_PROFILES, Scenario

DEFAULT_Q2_0 = INITIAL_ANGLES
DEFAULT_LIMITS = LIMIT_PROFILES
#: the scenario fields `workbench optimize` takes as flags (the others need --config)
FLAGS = {"q2_0": "--q2-0", "duration_s": "--duration", "limits": "--limits", "rate_limit": "--rate-limit",
         "accel_limit": "--accel-limit"}
#: flags always given: without them optimize solves every default angle and profile, not just this problem
SELECTING = ("q2_0", "limits")


def _value(x: object) -> str:
    """A value as typed on the command line or in TOML: floats exactly (they enter the cache key), no ``.0``."""
    if isinstance(x, float):
        text = repr(x)
        return text[:-2] if text.endswith(".0") else text
    return str(x)


def optimize_command(scenario: Scenario, cache_dir: str | os.PathLike | None = None,
                     rate_margin: float | None = None) -> tuple[str, list[str]]:
    """The `workbench optimize` command line that computes ``scenario``'s solution, and the TOML lines
    (``key = value``) of the values it has no flag for (then the command names ``--config FILE.toml``).

    Only non-default values are given, except ``--q2-0`` and ``--limits``, which select the one
    problem.  ``seed`` and ``mode`` do not enter the problem (trajopt plans the passive axis).
    """
    from baselines.trajopt.ocp import SCENARIO_KEYS

    default = Scenario()
    parts = ["workbench", "optimize"]
    toml: list[str] = []
    for key in [*FLAGS, *(k for k in SCENARIO_KEYS if k not in FLAGS)]:
        value = getattr(scenario, key)
        if key == "mode" or (key not in SELECTING and value == getattr(default, key)):
            continue
        if key in FLAGS:
            parts += [FLAGS[key], _value(value)]
        else:
            toml.append(f"{key} = {_value(value)}")
    if toml:
        parts += ["--config", "FILE.toml"]
    from baselines.trajopt.ocp import OCPSettings

    if rate_margin is not None and rate_margin != OCPSettings.rate_margin:
        parts += ["--rate-margin", _value(float(rate_margin))]
    if cache_dir is not None:
        parts += ["--cache-dir", str(cache_dir)]
    return " ".join(shlex.quote(p) for p in parts), toml


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("optimize", help="compute the trajopt reference's cached optimal trajectories",
                       description="Solve the swing-up optimal-control problem (CasADi + IPOPT, multiple "
                       "shooting) for each scenario and cache the solution under models/trajopt/, where "
                       "`--reference trajopt` finds it.  Default: q2_0 = "
                       f"{', '.join(f'{q:g}' for q in DEFAULT_Q2_0)} rad, both limit profiles.")
    add_scenario_args(p, multi_q2=True)
    p.add_argument("--force", action="store_true", help="re-solve even where a cached solution exists")
    p.add_argument("--cache-dir", type=Path, metavar="DIR",
                   help="where solutions are written (default models/trajopt, or $WORKBENCH_TRAJOPT_DIR)")
    p.add_argument("--cold", action="store_true",
                   help="start every solve from the pumping-law guess, not from the nearest cached solution")
    p.add_argument("--rate-margin", type=float, metavar="F", default=None,
                   help="the fraction of the rate limit the plan may use, in (0, 1] (default 0.999; a plan with "
                   "room for trajopt-lqr to add energy: e.g. 0.9, then --ref-opt rate_margin=0.9)")
    p.add_argument("--verbose", action="store_true", help="show IPOPT's iteration log")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from workbench.errors import UsageError

    try:
        from baselines.trajopt import ocp as ocp_module
        from baselines.trajopt.ocp import OCPSettings, Solution, TrajOptCacheCorrupt, cache_path, nearest_cached
    except ImportError as exc:  # pragma: no cover - baselines is part of this package
        raise UsageError(f"the trajopt baseline cannot be imported: {exc}") from None

    if args.rate_margin is not None and not 0.0 < args.rate_margin <= 1.0:
        raise UsageError(f"--rate-margin {args.rate_margin:g}: allowed range is (0, 1]")
    q2_list = args.q2_0 if args.q2_0 else (list(DEFAULT_Q2_0) if args.config is None else [None])
    base = scenario_from_args(args)
    limits_list = [args.limits] if args.limits else ([base.limits] if args.config else list(DEFAULT_LIMITS))
    if base.mode != "passive":
        raise UsageError(f"--mode {base.mode}: trajopt plans for the passive swing axis only (mode passive)")
    jobs = [base.replace(**({"q2_0": q2} if q2 is not None else {}), limits=lim)
            for q2 in q2_list for lim in limits_list]
    failures = 0
    for i, sc in enumerate(jobs, 1):
        settings = OCPSettings.for_scenario(sc, args.rate_margin)
        path = cache_path(sc, settings, args.cache_dir)
        head = (f"[{i}/{len(jobs)}] q2_0 = {sc.q2_0:+.3f} rad, limits {sc.limits}, {sc.duration_s:g} s, "
                f"refs [{sc.ref_min:g}, {sc.ref_max:g}] rad, rate {sc.rate_limit:g} rad/s"
                + (f" x {settings.rate_margin:g}" if args.rate_margin is not None else ""))
        if path.is_file() and not args.force:
            try:
                sol = Solution.load(path)
            except TrajOptCacheCorrupt as exc:  # replaced by a fresh solution (atomically, if it succeeds)
                print(f"{head}: cached file {path.name} is unreadable ({exc}); re-solving")
            else:
                print(f"{head}: cached ({path.name}): {sol.meta['status']}, predicted peak "
                      f"{sol.predicted_peak:.4f} rad (--force to re-solve)")
                continue
        print(f"{head}: solving ...", flush=True)
        try:
            ocp = ocp_module.SwingUpOCP(sc, settings)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        warm = {}
        if not args.cold:
            for sign in (1.0, -1.0):
                found = nearest_cached(sc, settings, sign, args.cache_dir)
                if found is not None:
                    warm[sign] = found
        sol = ocp.solve_best(verbose=args.verbose, log=lambda s: print(s, flush=True), warm=warm)
        m = sol.meta
        if not m["success"]:
            failures += 1
            sys.stderr.write(f"workbench optimize: {head}: IPOPT returned {m['status']}; not cached\n")
            continue
        sol.save(path)
        print(f"  kept sign {m['sign']:+.0f}: {m['status']}, {m['iterations']} iterations, {m['solve_s']:.1f} s; "
              f"predicted peak |q2| {sol.predicted_peak:.4f} rad -> {path}", flush=True)
    return 1 if failures else 0
