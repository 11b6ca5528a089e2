"""Arguments and helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from workbench.scenario import CONTROLLERS, LIMIT_PROFILES, MODES, Scenario


def finite_float(lo: float, hi: float, unit: str, allow_inf: bool = False):
    """argparse type: a float in ``[lo, hi]``; the error names the value and the range."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: {lo} to {hi} {unit})") from None
        if allow_inf and value == math.inf:
            return value
        if not math.isfinite(value) or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text!r} is outside the allowed range [{lo}, {hi}] {unit}")
        return value

    return parse


def int_range(lo: int, hi: int, unit: str):
    """argparse type: an integer in ``[lo, hi]``; the error names the value and the range."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer (allowed: {lo} to {hi} {unit})") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text!r} is outside the allowed range [{lo}, {hi}] {unit}")
        return value

    return parse


def path_arg(what: str = "path"):
    """argparse type: a non-empty path (``Path("")`` would silently be the current folder)."""

    def parse(text: str) -> Path:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"{text!r}: expected a {what}")
        return Path(text)

    return parse


def seed_int(text: str) -> int:
    """argparse type of ``--seed``: a non-negative integer."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (allowed: 0 or more)") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative (allowed: an integer, 0 or more)")
    return value


def add_controller_arg(p: argparse.ArgumentParser, repeatable: bool = False) -> None:
    """``--controller NAME``: the whole-body controller's variant (``docs/observer.md``)."""
    text = ("whole-body controller: nominal (the paper's hierarchy, default), observer (with a disturbance "
            "observer), estimator (on a Kalman-filtered state), robust (both)")
    if repeatable:
        p.add_argument("--controller", choices=CONTROLLERS, action="append", dest="controller", metavar="NAME",
                       help=text + "; repeatable: each is a dimension of the sweep, like --reference")
    else:
        p.add_argument("--controller", choices=CONTROLLERS, metavar="NAME", help=text)


def add_scenario_args(p: argparse.ArgumentParser, multi_q2: bool = False) -> None:
    """``--q2-0 --duration --mode --limits --config --rate-limit --accel-limit --seed --controller``."""
    p.add_argument("--config", type=path_arg("scenario file (FILE.toml)"), metavar="FILE.toml",
                   help="scenario file (TOML); command-line options override its values")
    q2_help = "initial swing angle q2(0) [rad], in [-1.5, 1.5]"
    if multi_q2:
        p.add_argument("--q2-0", type=finite_float(-1.5, 1.5, "rad"), action="append", dest="q2_0",
                       metavar="RAD", help=q2_help + " (repeatable)")
    else:
        p.add_argument("--q2-0", type=finite_float(-1.5, 1.5, "rad"), dest="q2_0", metavar="RAD",
                       help=q2_help + " (default 0.1)")
    p.add_argument("--duration", type=finite_float(0.001, 600, "s"), metavar="S",
                   help="episode length [s] (default 15)")
    p.add_argument("--mode", choices=MODES, help="swing axis: passive (tau[q2] = 0, default) or paper")
    p.add_argument("--limits", choices=LIMIT_PROFILES,
                   help="paper: torque saturation, speeds reported (default); hardware: speeds enforced too")
    p.add_argument("--rate-limit", type=finite_float(1e-6, 1e6, "rad/s", allow_inf=True), metavar="RAD_S",
                   help="reference rate limit [rad/s] (default 1.2)")
    p.add_argument("--accel-limit", type=finite_float(1e-3, 1e6, "rad/s^2", allow_inf=True), metavar="RAD_S2",
                   help="reference acceleration bound of the shaping [rad/s^2] (default 10; inf: bounds and rate only)")
    p.add_argument("--seed", type=seed_int,
                   help="seed of what is random in a run, passed to the reference in the scenario (default 0; "
                   "the nominal plant is deterministic)")
    add_controller_arg(p)


def scenario_from_args(args: argparse.Namespace, q2_0: float | None = None) -> Scenario:
    """The scenario: defaults, then ``--config``, then explicit options."""
    base = Scenario.from_toml(args.config) if getattr(args, "config", None) else Scenario()
    changes: dict[str, Any] = {}
    q2 = q2_0 if q2_0 is not None else (args.q2_0 if not isinstance(args.q2_0, list) else None)
    if q2 is not None:
        changes["q2_0"] = q2
    for arg, key in (("duration", "duration_s"), ("mode", "mode"), ("limits", "limits"),
                     ("rate_limit", "rate_limit"), ("accel_limit", "accel_limit"), ("seed", "seed"),
                     ("controller", "controller")):
        value = getattr(args, arg, None)
        if isinstance(value, list):  # a repeatable option (the sweep's --controller): its caller reads it
            continue
        if value is not None:
            changes[key] = value
    return base.replace(**changes) if changes else base


def parse_options(items: list[str] | None) -> dict[str, Any]:
    """``KEY=VALUE`` reference options; values parsed as numbers where they are numbers.

    The reference's constructor validates them (:func:`workbench.references.make`).
    """
    from workbench.errors import UsageError

    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key or not key.isidentifier():
            raise UsageError(f"--ref-opt {item!r}: expected KEY=VALUE with KEY an option name, e.g. frequency_hz=0.4")
        try:
            out[key] = int(value)
        except ValueError:
            try:
                out[key] = float(value)
            except ValueError:
                out[key] = value
    return out


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file: the same resolved path, or (both existing) the same inode."""
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:  # unresolvable (a loop of links): the output check refuses it on its own
        return False


def reference_file(spec: str | None) -> Path | None:
    """The source file a ``path/to/file.py:Class`` reference spec reads (``None`` for a name or ``module:Class``)."""
    if not spec or ":" not in spec:
        return None
    path = spec.rpartition(":")[0]
    return Path(path) if path.endswith(".py") or "/" in path or "\\" in path else None


def refuse_shared_paths(outputs: Mapping[str, Path | None], inputs: Mapping[str, Path | None] | None = None) -> None:
    """Refuse, before any work, two outputs of one run on one path, or an output on one of its inputs.

    ``outputs``, ``inputs``: ``{option: path}`` (``None``: not given).  One of them would replace
    the other (an atomic write swaps the file), so the run would leave one output, or destroy
    what it read: a one-line :class:`~workbench.errors.UsageError` naming both options (exit 2).
    """
    from workbench.errors import UsageError

    given = [(opt, Path(p)) for opt, p in outputs.items() if p is not None]
    for i, (opt_a, a) in enumerate(given):
        for opt_b, b in given[i + 1:]:
            if _same_file(a, b):
                raise UsageError(f"{opt_a} {str(a)!r} and {opt_b} {str(b)!r} are the same file: one output "
                                 "would replace the other; give each its own path")
    for opt_in, src in (inputs or {}).items():
        if src is None:
            continue
        for opt_out, out in given:
            if _same_file(out, Path(src)):
                raise UsageError(f"{opt_out} {str(out)!r} is the file {opt_in} reads: writing it would destroy "
                                 "that input; give another path")
