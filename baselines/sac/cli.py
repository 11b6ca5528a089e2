"""``workbench train sac``: train the SAC reference on ``workbench/SwingUp-v0``.

The algorithm lives in :mod:`baselines.sac.training`, loaded when the command runs; the
argparse defaults are :class:`~baselines.sac.config.SACConfig`'s (``--help`` imports no simulator).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from workbench.cli.common import finite_float, int_range
from workbench.scenario import MODES

ALGORITHMS = ("sac",)


def _layers(text: str) -> list[int]:
    try:
        widths = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated layer widths, e.g. 256,256") from None
    if not widths or len(widths) > 8 or any(not 1 <= w <= 4096 for w in widths):
        raise argparse.ArgumentTypeError(f"{text!r}: expected 1 to 8 layer widths in [1, 4096]")
    return widths


def _angle_range(text: str) -> list[float] | None:
    if text.lower() == "none":
        return None
    parts = text.split(",")
    try:
        lo, hi = (float(x) for x in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LO,HI in radians (or none)") from None
    if not -1.5 <= lo <= hi <= 1.5:
        raise argparse.ArgumentTypeError(f"{text!r}: need -1.5 <= LO <= HI <= 1.5 rad")
    return [lo, hi]


def _angles(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated angles in radians") from None
    if not values or any(not -1.5 <= v <= 1.5 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: angles must lie in [-1.5, 1.5] rad")
    return values


#: option dest -> SACConfig field (each option's default is None: the preset's, or --config's, value stands)
OPTION_FIELDS = {
    "reward": "reward", "energy_weight": "energy_weight", "task1_weight": "task1_weight", "steps": "total_timesteps",
    "agent_rate": "agent_rate_hz", "net": "net_arch", "gamma": "gamma", "learning_rate": "learning_rate",
    "batch_size": "batch_size", "buffer_size": "buffer_size", "learning_starts": "learning_starts",
    "train_freq": "train_freq", "gradient_steps": "gradient_steps", "q2_0": "q2_0", "q2_0_range": "q2_0_range",
    "duration": "duration_s", "mode": "mode", "eval_q2_0": "eval_q2_0", "eval_every": "eval_every",
    "checkpoint_every": "checkpoint_every", "max_wall": "max_wall_s", "rand_mass": "randomise_mass",
    "rand_cable": "randomise_cable", "noise_q": "noise_q", "noise_qdot": "noise_qdot",
    "rand_delay": "randomise_delay_ms", "seed": "seed", "threads": "threads", "n_envs": "n_envs",
    "init_policy": "init_policy", "rand_mismatch": "randomise_mismatch", "rand_payload": "randomise_payload_kg",
    "rand_friction": "randomise_friction_Nm", "rand_damping": "randomise_damping_Nms",
    "rand_torque_noise": "randomise_torque_noise_Nm", "controller": "controller",
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    from baselines.sac.config import PRESETS, SACConfig
    from workbench.scenario import CONTROLLERS
    from workbench.sim.env_config import REWARDS

    D = SACConfig()  # the defaults (one home: the dataclass) = the shipped ``sac`` policy's configuration

    def listed(values: list) -> str:
        return ",".join(f"{v:g}" for v in values)

    p = sub.add_parser("train", help="train a learned reference (SAC)",
                       description="Train stable-baselines3's SAC on workbench/SwingUp-v0 with a progress bar, "
                       "periodic evaluation, checkpoints and resume. Ctrl-C or SIGTERM (also to the whole process "
                       "group) save a checkpoint (model and replay buffer) to --run-dir, print the command that "
                       "resumes it and exit 130 or 143; an environment process that dies saves it too (exit 1). "
                       "Writes the policy set (policy.zip, metadata.json, reward_curve.csv, eval.csv) to --out, "
                       "the four files together and only when an evaluation beats the score the set there "
                       "records: a set already in --out is never replaced by a worse policy, --overwrite or not "
                       "(--overwrite only lets a run replace a set it cannot rank against). The last line says what "
                       "was written. --out and --run-dir are locked while a run uses them: a second run on either is "
                       "refused (exit 2) naming the first. Bad input (a truncated --init-policy or checkpoint, a "
                       "--config value of the wrong type) is refused before training, exit 2. The defaults train "
                       "the shipped sac policy; --preset sac-paper (the paper's setting) and --preset sac-dr (domain "
                       "randomisation) the other shipped ones; options given beside a preset or --config override "
                       "its values.")
    p.add_argument("algorithm", choices=ALGORITHMS, help="the algorithm (sac)")
    p.add_argument("--preset", choices=tuple(PRESETS), default=None,
                   help="start from a shipped policy's configuration (default sac: the defaults shown here)")
    p.add_argument("--config", type=Path, default=None, metavar="METADATA.json",
                   help="start from the configuration a policy set's metadata.json records (e.g. "
                   "models/sac-paper/metadata.json: what trained it)")
    p.add_argument("--reward", choices=REWARDS, default=None,
                   help="paper: exp(-5|q2-1|); energy: that plus the rise of the swing's equivalent amplitude, "
                   f"minus a task-1 error penalty (default {D.reward})")
    p.add_argument("--energy-weight", type=finite_float(0.0, 1000.0, "1/rad"), default=None,
                   help=f"weight of the amplitude rise in the energy reward (default {D.energy_weight:g})")
    p.add_argument("--task1-weight", type=finite_float(0.0, 1000.0, ""), default=None,
                   help="weight of the task-1 error (over its goal) in the energy reward "
                   f"(default {D.task1_weight:g}; 0: none)")
    p.add_argument("--steps", type=int_range(1, 10_000_000, "agent steps"), default=None,
                   help=f"total agent steps (default {D.total_timesteps}; "
                   "with --resume: the checkpoint's total unless given)")
    p.add_argument("--agent-rate", type=finite_float(0.5, 1000.0, "Hz"), default=None,
                   help=f"agent rate [Hz] (default {D.agent_rate_hz:g}); the controller runs at 1 kHz")
    p.add_argument("--net", type=_layers, default=None, metavar="W,W,...",
                   help=f"hidden layers of actor and critics (default {listed(D.net_arch)})")
    p.add_argument("--gamma", type=finite_float(0.5, 0.9999, ""), default=None,
                   help=f"discount (default {D.gamma:g})")
    p.add_argument("--learning-rate", type=finite_float(1e-6, 1e-1, ""), default=None,
                   help=f"(default {D.learning_rate:g})")
    p.add_argument("--batch-size", type=int_range(1, 65536, ""), default=None,
                   help=f"(default {D.batch_size})")
    p.add_argument("--buffer-size", type=int_range(1, 10_000_000, "transitions"), default=None,
                   help=f"replay buffer (default {D.buffer_size})")
    p.add_argument("--learning-starts", type=int_range(0, 10_000_000, "steps"), default=None,
                   help=f"random-action steps before learning (default {D.learning_starts})")
    p.add_argument("--train-freq", type=int_range(1, 10_000, "steps"), default=None,
                   help=f"environment steps (of all environments at once) between updates (default {D.train_freq})")
    p.add_argument("--gradient-steps", type=int_range(1, 10_000, ""), default=None,
                   help=f"gradient steps per update (default {D.gradient_steps})")
    p.add_argument("--q2-0", type=finite_float(-1.5, 1.5, "rad"), default=None, metavar="RAD",
                   help=f"initial swing angle when --q2-0-range is none (default {D.q2_0:g})")
    p.add_argument("--q2-0-range", type=_angle_range, default=None, metavar="LO,HI",
                   help="draw each episode's initial angle uniformly from [LO, HI] "
                   f"(default {listed(D.q2_0_range) if D.q2_0_range else 'none'}; none: --q2-0)")
    p.add_argument("--duration", type=finite_float(0.01, 600, "s"), default=None, metavar="S",
                   help=f"episode length [s] (default {D.duration_s:g})")
    p.add_argument("--mode", choices=MODES, default=None, help=f"swing axis (default {D.mode})")
    p.add_argument("--eval-q2-0", type=_angles, default=None, metavar="A,B,...",
                   help=f"initial angles of the periodic deterministic evaluation (default {listed(D.eval_q2_0)})")
    p.add_argument("--eval-every", type=int_range(1, 10_000_000, "steps"), default=None,
                   help=f"evaluate every N agent steps; the best policy is kept (default {D.eval_every})")
    p.add_argument("--checkpoint-every", type=int_range(1, 10_000_000, "steps"), default=None,
                   help=f"checkpoint every N agent steps (default {D.checkpoint_every})")
    p.add_argument("--max-wall", type=finite_float(1.0, 1e7, "s"), default=None, metavar="S",
                   help="stop after S seconds of wall time (summed over resumed sessions), then evaluate and save "
                   f"(default {D.max_wall_s:g})")
    p.add_argument("--rand-mass", type=finite_float(0.0, 0.49, ""), default=None, metavar="FRAC",
                   help="domain randomisation: scale each body's mass and inertia by U(1-FRAC, 1+FRAC)")
    p.add_argument("--rand-cable", type=finite_float(0.0, 0.49, ""), default=None, metavar="FRAC",
                   help="domain randomisation: scale the cable length by U(1-FRAC, 1+FRAC)")
    p.add_argument("--noise-q", type=finite_float(0.0, 1.0, "rad"), default=None, metavar="STD",
                   help="sensor noise on the observed q [rad]")
    p.add_argument("--noise-qdot", type=finite_float(0.0, 1.0, "rad/s"), default=None, metavar="STD",
                   help="sensor noise on the observed qdot [rad/s]")
    p.add_argument("--rand-delay", type=finite_float(0.0, 200.0, "ms"), default=None, metavar="MS",
                   help="domain randomisation: actuation delay drawn per episode from [0, MS] ms")
    p.add_argument("--rand-mismatch", action="store_const", const=True, default=None,
                   help="randomise the simulated plant only, the controller keeping the nominal model (the sweep's "
                   "perturbations: --rand-mass scales all masses by one draw, --rand-cable the cable, --noise-q/"
                   "--noise-qdot bound U(0, STD) sensor noise the controller sees too, --rand-delay the actuation's)")
    p.add_argument("--rand-payload", type=finite_float(0.0, 5.0, "kg"), default=None, metavar="KG",
                   help="with --rand-mismatch: a payload at the flange drawn from U(0, KG)")
    p.add_argument("--rand-friction", type=finite_float(0.0, 10.0, "N m"), default=None, metavar="NM",
                   help="with --rand-mismatch: dry friction in each arm joint drawn from U(0, NM)")
    p.add_argument("--rand-damping", type=finite_float(0.0, 10.0, "N m s/rad"), default=None, metavar="NMS",
                   help="with --rand-mismatch: viscous damping in each arm joint drawn from U(0, NMS)")
    p.add_argument("--rand-torque-noise", type=finite_float(0.0, 10.0, "N m"), default=None, metavar="NM",
                   help="with --rand-mismatch: Gaussian torque noise of a std drawn from U(0, NM)")
    p.add_argument("--controller", choices=CONTROLLERS, default=None, metavar="NAME",
                   help=f"whole-body controller trained and evaluated on: {', '.join(CONTROLLERS)} "
                   f"(default {D.controller})")
    p.add_argument("--init-policy", default=None, metavar="POLICY.zip",
                   help="start from this policy's weights (relative paths: the project's); a missing, truncated or "
                   "foreign archive is refused before training")
    p.add_argument("--seed", type=int_range(0, 2**31 - 1, ""), default=None, help=f"(default {D.seed})")
    p.add_argument("--threads", type=int_range(1, 256, ""), default=None,
                   help=f"torch threads of the gradient steps (default {D.threads})")
    p.add_argument("--n-envs", type=int_range(1, 64, "environments"), default=None,
                   help=f"environments stepped in parallel, each in its own process when more than one "
                   f"(default {D.n_envs})")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="the policy set: policy.zip, metadata.json, reward_curve.csv, eval.csv, replaced together "
                   "and only by a better evaluation than the one the set there records (default runs/sac/policy; "
                   "locked while the run lasts)")
    p.add_argument("--replace-shipped", action="store_true",
                   help="allow --out to be a shipped policy set (models/sac, models/sac-paper, models/sac-dr; still "
                   "only replaced by a better policy)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a set in --out whose score cannot be compared with this run's evaluation "
                   "(other evaluation angles, scenario or plant; no recorded score) at the first evaluation; a set "
                   "that can be compared is still replaced only by a better policy")
    p.add_argument("--run-dir", type=Path, default=None, metavar="DIR",
                   help="checkpoints, replay buffer and the run's progress (default runs/sac; locked while the run "
                   "lasts)")
    p.add_argument("--resume", action="store_true",
                   help="continue from --run-dir's last checkpoint with its settings (--steps may raise the total, "
                   "not lower it; --max-wall replaces the wall-time limit; other settings are refused); a missing, "
                   "truncated or mismatched last.zip or last_replay_buffer.pkl is refused before training")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def config_from_args(args: argparse.Namespace) -> dict:
    """The run's configuration as SACConfig fields: the preset's (or --config's), then the options given.

    A ``--config`` file that is not a metadata, or whose configuration holds an unknown key or a bad
    value, is refused in one line naming the file, the key and what is allowed.
    """
    from baselines.sac.config import PRESETS, SACConfig
    from baselines.sac.policy_set import read_metadata
    from workbench.errors import UsageError

    if args.preset is not None and args.config is not None:
        raise UsageError("--preset and --config both given: choose one starting configuration")
    if args.config is not None:
        where = f"--config {str(args.config)!r}"
        try:
            meta = read_metadata(args.config)
        except UsageError as exc:
            raise UsageError(f"--config {exc}; expected a policy set's metadata.json") from None
        if not isinstance(meta.get("config"), dict):
            raise UsageError(f"{where}: its metadata records no 'config' object")
        try:
            base = SACConfig.from_dict(meta["config"]).to_dict()
        except UsageError as exc:
            raise UsageError(f"{where}: {exc}") from None
    else:
        base = SACConfig(**PRESETS[args.preset or "sac"]).to_dict()
    given = {field: getattr(args, dest) for dest, field in OPTION_FIELDS.items() if getattr(args, dest) is not None}
    return {**base, **given}


#: what ``--resume`` takes beside the checkpoint's own settings (any other setting given is refused, not dropped)
RESUME_OPTIONS = ("steps", "max_wall")


def _refuse_resume_changes(args: argparse.Namespace) -> None:
    """With ``--resume``, refuse the options it would otherwise ignore (the checkpoint's settings stand)."""
    from workbench.errors import UsageError

    given = [f"--{dest.replace('_', '-')}" for dest in OPTION_FIELDS
             if dest not in RESUME_OPTIONS and getattr(args, dest) is not None]
    given += [opt for opt, value in (("--preset", args.preset), ("--config", args.config)) if value is not None]
    if given:
        raise UsageError(f"--resume continues with the checkpoint's settings: {', '.join(given)} cannot change them "
                         "(only --steps, to raise the total, and --max-wall); start a new run with another "
                         "--run-dir instead")


def resume_command(args: argparse.Namespace, out: Path, run_dir: Path) -> str:
    """The command that continues this run from its checkpoint (shell-quoted)."""
    import shlex

    words = ["workbench", "train", "sac", "--resume", "--run-dir", str(run_dir), "--out", str(out)]
    words += [flag for flag, on in (("--replace-shipped", args.replace_shipped), ("--overwrite", args.overwrite)) if on]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    """``workbench train sac``: 0, 128 + the signal that interrupted it (130, 143), 1 if an environment
    process died; bad input is refused (UsageError, exit 2) before any training."""
    import math
    import signal
    import sys

    from baselines.sac.config import SACConfig
    from baselines.sac.training import DEFAULT_OUT, DEFAULT_RUN_DIR, SET_FILES, checkpoint_total, train
    from workbench.errors import UsageError
    from workbench.worker import signal_name

    out = args.out or DEFAULT_OUT
    run_dir = args.run_dir or DEFAULT_RUN_DIR
    if args.resume:
        _refuse_resume_changes(args)
    fields = config_from_args(args)
    if args.resume and args.steps is None:  # with --resume and no --steps: the checkpoint's own total
        fields["total_timesteps"] = checkpoint_total(run_dir) or 1  # (a missing checkpoint is refused by train)
    if args.resume and args.max_wall is None:
        fields["max_wall_s"] = None  # the checkpoint's limit stands
    # SACConfig and the scenario refuse bad values with a UsageError (one line, exit 2)
    config = SACConfig(**fields)
    try:
        result = train(config, out, run_dir, resume=args.resume, progress=not args.no_progress,
                       overwrite=args.overwrite, replace_shipped=args.replace_shipped)
    except FileNotFoundError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt as exc:  # before training began (once it has, train saves and returns)
        signum = int(getattr(exc, "signum", signal.SIGINT))
        kept = f"; the checkpoint in {run_dir} is as it was" if args.resume else ""
        print(f"workbench train: interrupted by {signal_name(signum)} before training began: nothing "
              f"written to {out}{kept}", file=sys.stderr)
        return 128 + signum
    best = (f"best evaluation score {result.best_score:.3f} (worst peak |q2| [rad], minus 1 if task 1 missed its "
            "goals)" if result.best_score > -math.inf else "no evaluation yet")
    print(f"SAC ({result.metadata['reward']} reward): {result.timesteps} steps, {result.episodes} episodes, "
          f"{result.wall_s:.0f} s wall; {best}")
    if result.interrupted or result.failure is not None:
        why = (f"interrupted by {signal_name(result.signal or signal.SIGINT)}" if result.interrupted
               else f"stopped: {result.failure}")
        print(f"{why} at step {result.timesteps}: the checkpoint (last.zip, last_replay_buffer.pkl, "
              f"last_state.json) is in {run_dir}; resume with `{resume_command(args, out, run_dir)}`", flush=True)
    # the last line: exactly what this command wrote
    w = result.written
    if w is not None:
        replaced = (f"; it replaced a set that scored {w['replaced_score']:.3f}" if w["replaced_score"] is not None
                    else "")
        print(f"wrote {', '.join(SET_FILES)} to {out} (the policy of step {w['step']}, score {w['score']:.3f}"
              f"{replaced}) and the checkpoint to {run_dir}")
    else:
        recorded = f"the {result.baseline_score:.3f} its set records" if result.baseline_score is not None else ""
        if not result.session_scores:
            why = "no evaluation this session" + (f"; it keeps {recorded}" if recorded else "")
        else:
            why = (f"no evaluation this session beat {recorded}; this session's best {max(result.session_scores):.3f}"
                   if recorded else "no evaluation this session")
        print(f"nothing written to {out} ({why}); the checkpoint written to {run_dir}")
    return result.exit_code
