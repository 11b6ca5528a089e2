"""``workbench simulate``: one closed-loop episode of one reference; metrics to the terminal and JSON."""

from __future__ import annotations

import argparse

from workbench.cli.common import (
    add_scenario_args,
    parse_options,
    path_arg,
    reference_file,
    refuse_shared_paths,
    scenario_from_args,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run one reference on one scenario",
                       description="Run one closed-loop episode (reference -> hierarchical controller -> "
                       "MuJoCo at 1 kHz) and report its metrics.")
    p.add_argument("--reference", default="hold", metavar="NAME",
                   help="a registered name (see --list), module:Class or path/to/file.py:Class (default hold)")
    p.add_argument("--ref-opt", action="append", metavar="KEY=VALUE",
                   help="option passed to the reference's constructor (repeatable), e.g. frequency_hz=0.4")
    add_scenario_args(p)
    p.add_argument("--json", type=path_arg("file path"), metavar="FILE",
                   help="write the metrics JSON here (atomically)")
    p.add_argument("--trace", type=path_arg("file path"), metavar="FILE.npz",
                   help="write the full trace here (atomically)")
    p.add_argument("--list", action="store_true", help="list the registered references and exit")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from workbench import references as refmod
    from workbench.analysis.metrics import episode_metrics
    from workbench.errors import UsageError
    from workbench.io import atomic_write_json, check_output_file, dumps
    from workbench.references.registry import instantiate
    from workbench.sim.runner import Episode, reference_failure
    from workbench.sim.trace import Trace

    if args.list:
        print("\n".join(refmod.available()))
        return 0
    # every input and output is checked before anything runs (a bad one: one line, exit 2)
    check_output_file(args.json, "--json")
    check_output_file(args.trace, "--trace")
    refuse_shared_paths({"--json": args.json, "--trace": args.trace},
                        {"--config": args.config, "--reference": reference_file(args.reference)})
    scenario = scenario_from_args(args)
    options = parse_options(args.ref_opt)
    cls = refmod.resolve(args.reference)  # a name, module or file that does not resolve: one line, exit 2
    name = refmod.reference_name(args.reference)
    ref, failure = None, ""
    try:
        ref = instantiate(args.reference, cls, options)
    except UsageError:  # an option it refuses, a missing policy: bad input
        raise
    except Exception as exc:  # its constructor raised: the episode failed, as in compare
        failure = reference_failure(exc, cls, name, "its constructor")
    episode = Episode(scenario)  # the model is checked here (its structure, its home pose)
    if ref is None:
        trace = Trace.empty("failed", failure, {"reference": name, "scenario": scenario.to_dict()})
    else:
        trace = episode.run(ref, name)  # a reference that raises ends the episode: status failed, reason
    m = episode_metrics(trace, scenario, name, episode.plant.dt)
    t1, lim = m.task1, m.limits
    under = "" if m.controller == "nominal" else f" (controller {m.controller})"
    print(f"{name}{under}: status {m.status}{' (' + m.reason + ')' if m.reason else ''}")
    print(f"  peak |q2| {m.peak_q2_rad:.3f} rad, q2(end) {m.q2_at_end_rad:.3f} rad, "
          f"energy gain {m.energy_gain_J:.2f} J")
    print(f"  task 1: y_e max {t1.y_e_max_mm:.3g} mm, orientation max {t1.orientation_max_mrad:.3g} mrad, "
          f"yaw max {t1.yaw_max_mrad:.3g} mrad")
    print(f"  limits: torque {lim.torque_peak_ratio:.2f}, speed {lim.speed_peak_ratio:.2f} of Kinova's; "
          f"saturated {100 * lim.any_saturated_fraction:.1f} % of steps (arm torques "
          f"{100 * lim.saturated_fraction:.1f} %, platform wrench {100 * lim.wrench_saturated_fraction:.1f} %)")
    print(f"  {m.wall_s:.2f} s wall, {m.real_time_factor:.1f}x real time")
    if args.json:
        atomic_write_json(args.json, m.to_dict())
    if args.trace:
        trace.save(args.trace)
    if not args.json:
        print(dumps(m.to_dict()), end="")
    return 0 if m.status == "ok" else 1
