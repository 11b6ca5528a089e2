"""``workbench validate``: documented values, masses, swing period (simulated, linearised), invariants, decoupling."""

from __future__ import annotations

import argparse

from workbench.cli.common import add_controller_arg, finite_float, path_arg, seed_int


class _Tolerance(argparse.Action):
    """``--tolerance``: its help names the documented default, imported only when the help is shown.

    (:mod:`workbench.plant.documented` loads the model's module and MuJoCo; ``--help`` should not.)
    The default ``None`` is :func:`~workbench.analysis.validation.validate`'s: the documented tolerance.
    """

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: object,
                 option_string: str | None = None) -> None:
        setattr(namespace, self.dest, values)

    @property
    def help(self) -> str:
        from workbench.plant.documented import DEFAULT_TOLERANCE

        return f"relative tolerance on the documented values (default {DEFAULT_TOLERANCE:g}, " \
               f"i.e. {100 * DEFAULT_TOLERANCE:g} %%)"

    @help.setter
    def help(self, value: object) -> None:  # argparse assigns it; the property is the help
        pass


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="check the plant and controller against physics and the paper",
                       description="The model's physical values against the documented ones (masses, lengths, "
                       "inertias, Kinova's limits), the small-oscillation period (simulation vs python-control "
                       "linearisation), the controller's invariants, and the decoupling sweep. Exit code 1 when a "
                       "physical value is not the documented one.")
    p.add_argument("--json", type=path_arg("file path"), metavar="FILE",
                   help="write the results JSON here (atomically)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the random state for the invariants (default 0)")
    p.add_argument("--tolerance", type=finite_float(1e-9, 1.0, "(relative)"), default=None, action=_Tolerance,
                   metavar="REL")
    add_controller_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from workbench.analysis.validation import validate
    from workbench.io import atomic_write_json, check_output_file, dumps

    check_output_file(args.json, "--json")  # before anything runs (one line, exit 2)
    result = validate(seed=args.seed, tolerance=args.tolerance, controller=args.controller or "nominal")
    dec, doc = result["decoupling"], result["documented"]
    n = len(doc["values"])
    if doc["ok"]:
        print(f"documented values: all {n} agree with the model (masses, lengths, inertias, Kinova's limits; "
              f"tolerance {100 * doc['tolerance_rel']:g} %)")
    else:
        print(f"documented values: {len(doc['mismatches'])} of {n} disagree with the model "
              f"(tolerance {100 * doc['tolerance_rel']:g} %):")
        for line in doc["mismatches"]:
            print(f"  MISMATCH {line}")
    print(f"mass: total {result['total_mass_kg']:.4f} kg, arm {result['arm_mass_kg']:.4f} kg; "
          f"pivot-to-CoM {result['com_distance_m']:.4f} m")
    print(f"swing period: simulated {result['period_sim_s']:.5f} s, linearised {result['period_linear_s']:.5f} s "
          f"({100 * abs(result['period_sim_s'] / result['period_linear_s'] - 1):.3f} % apart)")
    print(f"invariants: Lambda off-diagonal {result['lambda_offdiag_rel']:.1e}, "
          f"skew {result['skew_residual']:.1e}, "
          f"mu antisymmetry {result['mu_antisym_residual']:.1e}, qdot.tau_u {result['tau_u_power_residual']:.1e}")
    print(f"decoupling ({result['controller']} controller): "
          f"with projection {dec['with_projection_y_e_max_mm']:.3g} mm / "
          f"{dec['with_projection_orientation_max_mrad']:.3g} mrad; "
          f"without {dec['without_projection_y_e_max_mm']:.3g} mm"
          f" / {dec['without_projection_orientation_max_mrad']:.3g} mrad; ratio {dec['ratio']:.0f}")
    obs = result.get("observer")
    if obs is not None:
        for label, text in (("constant_force", "a constant generalized force"), ("payload", "a 0.2 kg payload")):
            c = obs[label]
            print(f"observer ({result['controller']}): {text} estimated within {100 * c['relative_error']:.3g} % "
                  f"after {obs['duration_s']:g} s ({'ok' if c['ok'] else 'NOT within 5 %'})")
    if args.json:
        atomic_write_json(args.json, result)
    else:
        print(dumps(result), end="")
    if not doc["ok"]:
        print(f"validate: the model's physical values are not the documented ones ({len(doc['mismatches'])} "
              "mismatches, above); exit code 1")
        return 1
    if obs is not None and not obs["ok"]:
        print("validate: the disturbance observer's estimate is not within 5 % of the injected disturbance; "
              "exit code 1")
        return 1
    return 0
