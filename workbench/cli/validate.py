"""``workbench validate``: masses, swing period (simulated and linearised), invariants, decoupling."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="check the plant and controller against physics and the paper",
                       description="Masses, small-oscillation period (simulation vs python-control "
                       "linearisation), the controller's invariants, and the decoupling sweep.")
    p.add_argument("--json", type=Path, metavar="FILE", help="write the results JSON here (atomically)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random state for the invariants")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from workbench.analysis.validation import validate
    from workbench.io import atomic_write_json, dumps

    result = validate(seed=args.seed)
    dec = result["decoupling"]
    print(f"mass: total {result['total_mass_kg']:.4f} kg, arm {result['arm_mass_kg']:.4f} kg; "
          f"pivot-to-CoM {result['com_distance_m']:.4f} m")
    print(f"swing period: simulated {result['period_sim_s']:.5f} s, linearised {result['period_linear_s']:.5f} s "
          f"({100 * abs(result['period_sim_s'] / result['period_linear_s'] - 1):.3f} % apart)")
    print(f"invariants: Lambda off-diagonal {result['lambda_offdiag_rel']:.1e}, "
          f"skew {result['skew_residual']:.1e}, "
          f"mu antisymmetry {result['mu_antisym_residual']:.1e}, qdot.tau_u {result['tau_u_power_residual']:.1e}")
    print(f"decoupling: with projection {dec['with_projection_y_e_max_mm']:.3g} mm / "
          f"{dec['with_projection_orientation_max_mrad']:.3g} mrad; "
          f"without {dec['without_projection_y_e_max_mm']:.3g} mm"
          f" / {dec['without_projection_orientation_max_mrad']:.3g} mrad; ratio {dec['ratio']:.0f}")
    if args.json:
        atomic_write_json(args.json, result)
    else:
        print(dumps(result), end="")
    return 0
