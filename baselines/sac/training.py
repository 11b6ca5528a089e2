"""Soft Actor-Critic (paper sections 4-5): training on ``workbench/SwingUp-v0`` and the SAC reference.

* :func:`train` trains stable-baselines3's SAC with a progress bar, periodic deterministic
  evaluation from several initial angles, periodic checkpoints with the replay buffer, and
  resume after an interruption (Ctrl-C or SIGTERM save a checkpoint first).
* The output folder (default ``runs/sac/policy``; the shipped ``models/sac`` only with
  ``replace_shipped``) holds one *policy set*: ``policy.zip`` (the policy, without optimiser
  state, loadable with ``SAC.load``), ``metadata.json`` (steps, episodes, wall time, machine,
  package versions, configuration, reward, the policy's SHA-256 and the evaluation that
  selected it), ``reward_curve.csv`` (``timesteps,episodes,wall_s,mean_episode_reward``, one
  row per episode, the mean over the last ``curve_window`` episodes) and ``eval.csv``, all
  describing the training up to that evaluation.  The set is replaced as a whole and
  atomically (:mod:`baselines.sac.policy_set`), and only by an evaluation that scores better
  than the set there records (when its evaluation is comparable: same angles, scenario and
  plant; a set that cannot be ranked is refused unless ``overwrite``).  An interrupted run
  that has not beaten it writes nothing there.
* The run folder (default ``runs/sac``) holds the checkpoint (``last.zip``,
  ``last_replay_buffer.pkl``, ``last_state.json``, renamed into place together; the state records
  the other two's size and SHA-256, checked on resume) and the whole run's progress:
  ``reward_curve.csv`` and ``eval.csv`` as training goes, ``metadata.json`` at its end.
* Both folders are locked for the run (:class:`workbench.lock.FolderLock`): a second run on
  either is refused before any work.  Ctrl-C and SIGTERM, also when they reach the environment
  processes (which ignore SIGINT) or kill them first, save the checkpoint; so does the death of an
  environment process.
  Training stops at ``total_timesteps`` or, if set, after ``max_wall_s`` seconds of wall time
  (summed over resumed sessions).
* :class:`SACReference` loads a saved policy and acts through the Reference protocol at the
  agent rate it was trained at.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import tempfile
import threading
import time
import uuid
import zipfile
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from baselines._archive import zip_defect
from baselines.sac.config import SACConfig
from baselines.sac.policy_set import (
    SET_FILES,
    incomparable,
    install_set,
    load_policy,
    read_metadata,
    recorded_score,
    recover,
    sha256,
    signals_held,
)
from workbench.analysis.provenance import provenance
from workbench.errors import ReferenceProtocolError, UsageError
from workbench.io import atomic_write_json, atomic_write_text, check_output_dir, dumps, usual_permissions, write_synced
from workbench.lock import FolderLock
from workbench.paths import PROJECT_ROOT, RUNS_DIR, SAC_DIR, SAC_DR_DIR, SAC_PAPER_DIR
from workbench.references.protocol import TRAINING_CURVE_COLUMNS
from workbench.sim.env import TASK1_GOALS, SwingUpEnv
from workbench.worker import exit_text, sigint_ignored, signal_name

#: the policy set shipped with the workbench: training replaces it only when asked (``replace_shipped``)
SHIPPED_DIR = SAC_DIR
#: every shipped set, by preset (baselines.sac.config.PRESETS)
SHIPPED_SETS = {"sac": SAC_DIR, "sac-paper": SAC_PAPER_DIR, "sac-dr": SAC_DR_DIR}
#: the paper's swing-up angle (section 5): sample efficiency counts the episodes until an evaluation reaches it
PAPER_PEAK_RAD = 0.32
#: the paper's training budget [episodes] (section 5: "around 1300 episodes", about 100 min, 30 environments)
PAPER_EPISODES = 1300
DEFAULT_RUN_DIR = RUNS_DIR / "sac"
#: where a training writes its policy set unless told otherwise: beside its checkpoints, not the shipped one
DEFAULT_OUT = DEFAULT_RUN_DIR / "policy"
DEFAULT_POLICY = SHIPPED_DIR / "policy.zip"
CURVE_COLUMNS = TRAINING_CURVE_COLUMNS
EVAL_COLUMNS = ("timesteps", "episodes", "wall_s", "q2_0", "episode_reward", "peak_q2_rad", "status",
                "y_e_max_mm", "orientation_max_mrad", "yaw_max_mrad")


# ---------------------------------------------------------------------- evaluation
def rollout(env: SwingUpEnv, act: Callable[[np.ndarray], np.ndarray], q2_0: float) -> dict[str, Any]:
    """One deterministic episode from ``q2_0``: return, peak |q2|, status, task-1 error maxima."""
    obs, _ = env.reset(seed=0, options={"q2_0": q2_0})
    total, info = 0.0, {}
    e1 = {"y_e_max_mm": 0.0, "orientation_max_mrad": 0.0, "yaw_max_mrad": 0.0}
    while True:
        obs, r, terminated, truncated, info = env.step(act(obs))
        total += r
        for key in e1:
            e1[key] = max(e1[key], info[key])
        if terminated or truncated:
            break
    return {"q2_0": q2_0, "episode_reward": total, "peak_q2_rad": info["peak_q2"], "status": info["status"], **e1}


def deployed_actor(model: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic action of an SB3 SAC ``model`` as its saved policy will run in an episode.

    The model goes through the policy archive and :func:`~baselines.sac.actor.numpy_actor`, the
    code path :class:`~baselines.sac.reference.SACReference` loads it by, so an evaluation does
    exactly what the reference will; a policy that path cannot represent runs by ``predict``.
    Anything else with SB3's ``predict`` runs by it.
    """
    from baselines.sac.actor import numpy_actor

    try:
        with zipfile.ZipFile(io.BytesIO(policy_bytes(model))) as zf:
            actor = numpy_actor(zf)
    except AttributeError:  # not an SB3 SAC model (a test double with predict)
        actor = None
    return actor if actor is not None else (lambda obs: model.predict(obs, deterministic=True)[0])


def evaluate(model: Any, env: SwingUpEnv, q2_0s: Sequence[float]) -> list[dict[str, Any]]:
    """Deterministic episodes of ``model`` (an SB3 SAC model, or anything with its ``predict``) from each
    initial angle, acting as :func:`deployed_actor` does."""
    act = deployed_actor(model)
    return [rollout(env, act, float(q)) for q in q2_0s]


def meets_task1_goals(result: dict[str, Any]) -> bool:
    """Whether an evaluation episode kept task 1 within the goals (0.5 mm, 2 mrad, 2 mrad)."""
    return all(result[k] <= g for k, g in zip(("y_e_max_mm", "orientation_max_mrad", "yaw_max_mrad"),
                                               TASK1_GOALS, strict=True))


def eval_score(results: list[dict[str, Any]]) -> float:
    """The worst peak |q2| over the evaluation angles, minus 1 if any episode misses the task-1 goals.

    A diverged or singular episode scores 0 (then -1); so a policy that keeps task 1 always
    ranks above one that does not.
    """
    worst = min((r["peak_q2_rad"] if r["status"] == "ok" else 0.0) for r in results)
    return worst if all(meets_task1_goals(r) for r in results) else worst - 1.0


def sample_efficiency(evals: Sequence[dict[str, Any]], q2_0s: Sequence[float],
                      threshold: float = PAPER_PEAK_RAD) -> list[dict[str, Any]]:
    """For each evaluation angle: the first evaluation whose peak |q2| reached ``threshold`` (task 1 kept).

    Each entry: ``q2_0``, then ``episodes``, ``timesteps``, ``wall_s`` of that evaluation, or
    ``None`` for the three where no evaluation reached it.
    """
    out = []
    for q in q2_0s:
        hit = next((e for e in evals if abs(float(e["q2_0"]) - float(q)) < 1e-12 and e["status"] == "ok"
                    and e["peak_q2_rad"] >= threshold and meets_task1_goals(e)), None)
        out.append({"q2_0": float(q), **{k: (hit[k] if hit else None) for k in ("episodes", "timesteps", "wall_s")}})
    return out


def resolve_init_policy(path: str | None) -> Path | None:
    """``config.init_policy`` as a path (relative paths are the project's, so a preset is portable)."""
    if path is None:
        return None
    p = Path(path)
    return p if p.is_absolute() else PROJECT_ROOT / p


def _training_env(config: dict[str, Any]) -> SwingUpEnv:
    """One training environment (a top-level function: environment processes build theirs with it)."""
    return SACConfig.from_dict(config).make_env(randomise=True)


# ---------------------------------------------------------------------- saving
def policy_bytes(model: Any) -> bytes:
    """``model`` saved as an SB3 zip without optimiser state (what inference needs; a third of the size)."""
    swapped = []
    for owner in (model.actor, model.critic):
        opt = owner.optimizer
        swapped.append((owner, opt))
        owner.optimizer = type(opt)(owner.parameters(), **opt.defaults)  # fresh: empty state
    try:
        buf = io.BytesIO()
        model.save(buf)
        return buf.getvalue()
    finally:
        for owner, opt in swapped:
            owner.optimizer = opt


def csv_text(columns: Sequence[str], rows: list[dict[str, Any]]) -> str:
    """``rows`` as CSV text (floats to 6 significant digits)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue()


def write_csv(path: Path, columns: Sequence[str], rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` as CSV atomically."""
    atomic_write_text(path, csv_text(columns, rows))


# ---------------------------------------------------------------------- training
@dataclass
class TrainResult:
    """What :func:`train` did.

    ``metadata``: the whole run's (also in ``run_dir/metadata.json``); ``written``: the policy
    set this session wrote to ``out_dir`` last (``dir``, ``files``, ``step``, ``score``), ``None``
    if it wrote none; ``baseline_score``: the score recorded by the set it found there (``None``:
    none, or ``overwrite``); ``signal``: what interrupted it (SIGINT for Ctrl-C, SIGTERM);
    ``session_scores``: the scores of this session's evaluations.
    """

    out_dir: Path
    timesteps: int
    episodes: int
    wall_s: float
    interrupted: bool
    best_score: float
    metadata: dict[str, Any]
    run_dir: Path = field(default_factory=Path)
    written: dict[str, Any] | None = None
    baseline_score: float | None = None
    signal: int | None = None
    session_scores: list[float] = field(default_factory=list)
    #: why the run stopped early other than by a signal (an environment process died), its checkpoint saved
    failure: str | None = None

    @property
    def exit_code(self) -> int:
        """0; 128 + the signal that interrupted the run (130 for Ctrl-C, 143 for SIGTERM); 1 after a failure."""
        if self.interrupted:
            return 128 + int(self.signal or signal.SIGINT)
        return 1 if self.failure is not None else 0


class _Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM while training: the run stops, saves its checkpoint and returns (``signum`` says which)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal_name(signum))
        self.signum = signum


class _Stop:
    """The SIGINT and SIGTERM handlers of a training (main thread only; a signal ignored at the start stays so).

    Armed, the first signal raises :class:`_Interrupted` where the run is; from then on, and while
    disarmed (the environment processes are starting; the run is stopping and saving), signals are
    only recorded, so a second Ctrl-C cannot cut the checkpoint short.  :meth:`arm` acts on one
    recorded meanwhile.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.armed = True
        self.previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is None:
            self.signum = signum
        if self.armed:
            self.armed = False
            raise _Interrupted(signum)

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for s in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(s) is not signal.SIG_IGN:
                self.previous[s] = signal.signal(s, self._handle)

    def disarm(self) -> None:
        self.armed = False

    def arm(self) -> None:
        """Act on signals again; one that came while disarmed is acted on now (raises :class:`_Interrupted`)."""
        if self.signum is not None:
            raise _Interrupted(self.signum)
        self.armed = True

    def restore(self) -> None:
        for s, handler in self.previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        self.previous.clear()


#: what the loss of an environment process looks like in the parent: its end of the pipe closed
_WORKER_LOST = (EOFError, ConnectionError)


def _worker_env(config: dict[str, Any]) -> SwingUpEnv:
    """An environment process's environment; the process ignores SIGINT (also where it inherited another
    disposition): Ctrl-C stops the parent, which then closes its environment processes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return _training_env(config)


def _start_env_processes(config: dict[str, Any], n_envs: int, stop: _Stop) -> Any:
    """``n_envs`` environment processes stepped in parallel (SB3's ``SubprocVecEnv``), ignoring SIGINT.

    With the forkserver start method (Linux, macOS) the server is started under an ignored SIGINT, so
    every process it forks ignores it from its first instruction; with ``spawn`` the processes are
    started under it.  A signal to this process while they start (a few seconds: each imports the
    simulator) waits until they have (``stop`` disarmed): then they are closed and it is acted on,
    rather than leaving processes half-started that complain of a broken pipe.
    """
    import functools
    import multiprocessing as mp

    from stable_baselines3.common.vec_env import SubprocVecEnv

    make = functools.partial(_worker_env, config)
    forkserver = "forkserver" in mp.get_all_start_methods()
    if forkserver:
        from multiprocessing import forkserver as server

        with sigint_ignored():
            server.ensure_running()
    env = SubprocVecEnv.__new__(SubprocVecEnv)  # held here from the start: closed whatever stops its start
    stop.disarm()
    try:
        try:
            if forkserver:
                env.__init__([make] * n_envs, start_method="forkserver")
            else:
                with sigint_ignored():
                    env.__init__([make] * n_envs, start_method="spawn")
        except _WORKER_LOST:
            _await_signal(stop)  # killed by a signal to the whole process group: that signal stops the run
            if stop.signum is None:
                raise
        stop.arm()
    except BaseException:
        _close_env(env)
        raise
    return env


def _await_signal(stop: _Stop, wait: float = 1.0) -> None:
    """Give a signal to the whole process group (``kill -TERM -- -PGID``), which may end an environment
    process a moment before this process runs its handler, ``wait`` seconds to be recorded in ``stop``."""
    deadline = time.monotonic() + wait
    while stop.signum is None and time.monotonic() < deadline:
        time.sleep(0.05)


def _dead_workers(env: Any) -> list[str]:
    """The environment processes of ``env`` that have ended, each as ``"pid P, how it ended"``."""
    dead = []
    for proc in getattr(env, "processes", []):
        if proc.is_alive():
            continue
        code = proc.exitcode
        dead.append(f"pid {proc.pid}, {exit_text(code)}")
    return dead


def _close_env(env: Any, timeout: float = 10.0) -> None:
    """Close the training environments; environment processes quietly, whatever state they are in.

    SB3's ``SubprocVecEnv.close`` raises ``BrokenPipeError`` or ``EOFError`` where a process has died
    (killed by the same signal that stopped the run, say) and waits forever for one that hangs: here
    each pipe is drained of what it holds and told to close as far as it still can be (a process
    still computing a step sends its result into the pipe, then reads the close), each process is
    given ``timeout`` seconds to end and terminated after that.
    """
    if not hasattr(env, "step_async"):  # one environment in this process, not a vectorised one
        env.close()
        return
    if getattr(env, "closed", False):
        return
    # (a SubprocVecEnv whose start was cut short has the pipes and processes it had made so far)
    remotes, processes = getattr(env, "remotes", ()), getattr(env, "processes", [])
    for remote in remotes:
        try:
            while remote.poll(0):  # a step's result the run stopped before reading (a later one is left unread)
                remote.recv()
            remote.send(("close", None))
        except (EOFError, OSError, ValueError):  # its process is gone (OSError includes BrokenPipeError)
            pass
    for proc in processes:
        proc.join(timeout)
        if proc.is_alive():
            proc.terminate()
            proc.join(timeout)
    for remote in remotes:
        remote.close()
    env.waiting, env.closed = False, True


class _Monitor:
    """Training bookkeeping shared by the SB3 callback, the checkpoint and the metadata."""

    def __init__(self, state: dict[str, Any] | None = None, run_id: str | None = None) -> None:
        s = state or {}
        self.run_id: str = run_id or s.get("run_id") or uuid.uuid4().hex
        self.episodes: int = s.get("episodes", 0)
        self.returns: list[float] = s.get("returns", [])
        self.peaks: list[float] = s.get("peaks", [])
        self.curve: list[dict[str, Any]] = s.get("curve", [])
        self.evals: list[dict[str, Any]] = s.get("evals", [])
        self.best_score: float = s.get("best_score", -math.inf)
        self.best: dict[str, Any] | None = s.get("best")
        self.wall_before: float = s.get("wall_s", 0.0)
        self.sessions: list[dict[str, Any]] = s.get("sessions", [])
        self.last_eval: int = s.get("last_eval", 0)
        self.last_checkpoint: int = s.get("last_checkpoint", 0)
        self.t0 = time.perf_counter()

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self.t0

    def state(self, timesteps: int) -> dict[str, Any]:
        return {"run_id": self.run_id, "timesteps": timesteps, "episodes": self.episodes, "returns": self.returns,
                "peaks": self.peaks, "curve": self.curve, "evals": self.evals, "best_score": self.best_score,
                "best": self.best, "wall_s": self.wall(), "sessions": self.sessions, "last_eval": self.last_eval,
                "last_checkpoint": self.last_checkpoint}


#: the checkpoint's files, in the order they are renamed into place (the state, which describes the others, last)
CHECKPOINT_FILES = ("last.zip", "last_replay_buffer.pkl", "last_state.json")


def _write_temp(folder: Path, name: str, data: bytes) -> Path:
    """``data`` in full, synced, under a temporary name beside ``folder/name`` (the caller renames it)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
    try:
        write_synced(fd, data)
    finally:
        os.close(fd)
    usual_permissions(tmp)
    return Path(tmp)


def _checkpoint(model: Any, run_dir: Path, mon: _Monitor, config: SACConfig) -> None:
    """The model with its optimiser state, its replay buffer and the bookkeeping, as one checkpoint.

    The three files are written in full under temporary names, then renamed into place one after
    the other with the signals held (a Ctrl-C waits for all three); ``last_state.json`` comes last and
    records the size and SHA-256 of the other two, which ``--resume`` checks before it loads them.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    buf = io.BytesIO()
    model.save(buf)
    policy = buf.getvalue()
    buf = io.BytesIO()
    model.save_replay_buffer(buf)
    replay = buf.getvalue()
    del buf
    records = {name: {"bytes": len(data), "sha256": sha256(data)}
               for name, data in (("last.zip", policy), ("last_replay_buffer.pkl", replay))}
    state = {"config": config.to_dict(), **mon.state(steps), "last_checkpoint": steps, "files": records}
    temps: dict[str, Path] = {}
    try:
        for name, data in zip(CHECKPOINT_FILES, (policy, replay, dumps(state).encode()), strict=True):
            temps[name] = _write_temp(run_dir, name, data)
        with signals_held():
            for name in CHECKPOINT_FILES:
                os.replace(temps.pop(name), run_dir / name)
    finally:
        for tmp in temps.values():
            tmp.unlink(missing_ok=True)
    mon.last_checkpoint = steps


def _metadata(model: Any, mon: _Monitor, config: SACConfig, env: dict[str, Any]) -> dict[str, Any]:
    """What describes the training up to now (a set's metadata, or the run's at its end)."""
    n_updates = int(getattr(model, "_n_updates", 0))
    steps = int(model.num_timesteps)
    wall = mon.wall()
    sessions = [*mon.sessions[:-1], {**mon.sessions[-1], "to_step": steps,
                                     "wall_s": mon.wall() - mon.wall_before}] if mon.sessions else []
    return {
        "algorithm": "SAC (stable-baselines3)",
        "reward": config.reward,
        "reward_description": ("exp(-5|q2-1|) (paper section 4)" if config.reward == "paper" else
                               f"exp(-5|q2-1|) + {config.energy_weight:g} x rise of the swing's equivalent "
                               f"amplitude per agent step - {config.task1_weight:g} x normalised task-1 error"),
        "run_id": mon.run_id,
        "steps": steps,
        "episodes": mon.episodes,
        "gradient_steps": n_updates,
        "wall_s": wall,
        "finished": datetime.now(UTC).isoformat(timespec="seconds"),
        "sessions": sessions,
        "policy": {"file": "policy.zip", "selected_by": "best evaluation score (worst peak |q2| over eval_q2_0, "
                   "minus 1 if task 1 missed its goals)",
                   "best": mon.best},
        "throughput": {"agent_steps_per_s": steps / max(wall, 1e-9),
                       "gradient_steps_per_s": n_updates / max(wall, 1e-9),
                       "n_envs": config.n_envs, "torch_threads": config.threads},
        "sample_efficiency": {"threshold_rad": PAPER_PEAK_RAD, "paper_episodes": PAPER_EPISODES,
                              "first_reached": sample_efficiency(mon.evals, config.eval_q2_0)},
        "last_eval": mon.evals[-len(config.eval_q2_0):] if mon.evals else [],
        **provenance(),  # project, commit, packages, machine, date: one home with the comparison's
        "config": config.to_dict(),
        "env": env,
    }


def checkpoint_total(run_dir: str | Path) -> int | None:
    """The total steps the checkpoint in ``run_dir`` aims at (``None``: no readable checkpoint)."""
    try:
        return int(json.loads((Path(run_dir) / "last_state.json").read_text())["config"]["total_timesteps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _check_folders(out_dir: Path, run_dir: Path, replace_shipped: bool) -> None:
    """Refuse, before any work, output folders the run must not or cannot write (one line each)."""
    check_output_dir(out_dir, "--out")
    check_output_dir(run_dir, "--run-dir")
    out, run = out_dir.resolve(), run_dir.resolve()
    if run == out or out in run.parents:
        raise UsageError(f"--run-dir {str(run_dir)!r} lies inside --out {str(out_dir)!r}: the policy set there is "
                         "replaced as a whole folder; give the checkpoints a folder of their own")
    here = Path.cwd().resolve()
    if out == here or out in here.parents:
        raise UsageError(f"--out {str(out_dir)!r} is the current folder or holds it: the policy set is swapped in "
                         "as a whole folder; give it a folder of its own (the default is "
                         f"{DEFAULT_OUT})")
    if out_dir.is_dir():
        sub = next((e.name for e in sorted(out_dir.iterdir()) if e.is_dir() and not e.is_symlink()), None)
        if sub is not None:
            raise UsageError(f"--out {str(out_dir)!r} holds a folder ({sub!r}), so it is no policy set's folder: "
                             "the set is swapped in as a whole folder, with a copy of everything else there; "
                             f"give it a folder of its own (the default is {DEFAULT_OUT})")
    if (run_dir / "policy.zip").exists():
        raise UsageError(f"--run-dir {str(run_dir)!r} holds a policy set (policy.zip): the run's metadata.json, "
                         "reward_curve.csv and eval.csv would replace the set's; give the checkpoints a folder of "
                         f"their own (the default is {DEFAULT_RUN_DIR})")
    if out in {Path(d).resolve() for d in (SHIPPED_DIR, *SHIPPED_SETS.values())} and not replace_shipped:
        raise UsageError(f"--out {str(out_dir)!r} is the shipped policy set: training replaces it only with "
                         f"--replace-shipped (and then only by a policy that evaluates better); the default --out "
                         f"is {DEFAULT_OUT}")


def _existing_score(out_dir: Path, config: SACConfig, env_config: dict[str, Any], run_id: str,
                    overwrite: bool, log: Callable[[str], None]) -> float | None:
    """The score a new policy must beat to replace the set in ``out_dir`` (``None``: nothing to beat).

    Refuses (one line) a set whose score cannot be ranked against this run's evaluation, unless
    ``overwrite``: then the first evaluation replaces it.
    """
    present = [name for name in SET_FILES if (out_dir / name).exists()]
    if not present:
        return None
    reason = None
    meta: dict[str, Any] = {}
    if "policy.zip" not in present or "metadata.json" not in present:
        reason = f"it has no {'policy.zip' if 'policy.zip' not in present else 'metadata.json'}"
    else:
        try:
            meta = read_metadata(out_dir / "metadata.json")
        except UsageError as exc:
            reason = str(exc)
    score = recorded_score(meta) if reason is None else None
    if reason is None and score is None:
        reason = "its metadata.json records no evaluation score (policy.best.score)"
    if reason is None and meta.get("run_id") != run_id:
        reason = incomparable(meta, config.eval_q2_0, env_config)
    if reason is None:
        return score
    if overwrite:
        log(f"--overwrite: the set in {out_dir} will be replaced at the first evaluation ({reason})")
        return None
    raise UsageError(f"--out {str(out_dir)!r} holds a policy set this run cannot rank its policies against: "
                     f"{reason}; choose another --out, or pass --overwrite to replace it at the first evaluation")


def _resume_state(run_dir: Path, config: SACConfig) -> tuple[dict[str, Any], SACConfig]:
    """The checkpoint state in ``run_dir`` and the configuration a resumed run continues with.

    That is the checkpoint's, except that ``config.total_timesteps`` may raise the total (a lower one
    is refused) and ``config.max_wall_s``, if set, replaces the wall-time limit.
    """
    state_path = run_dir / "last_state.json"
    if not (state_path.is_file() and (run_dir / "last.zip").is_file()):
        raise FileNotFoundError(f"no checkpoint to resume in {str(run_dir)!r} (expected last.zip, last_state.json)")
    try:
        state = json.loads(state_path.read_text())
        saved = SACConfig.from_dict(state["config"])
    except (OSError, ValueError, KeyError, TypeError) as exc:  # UsageError is a ValueError
        raise UsageError(f"checkpoint state {str(state_path)!r} is unreadable ({' '.join(str(exc).split())}); "
                         "start afresh without --resume, or give another --run-dir") from None
    if not isinstance(state, dict) or not isinstance(state.get("timesteps", 0), int):
        raise UsageError(f"checkpoint state {str(state_path)!r} is not a training state; start afresh without "
                         "--resume, or give another --run-dir")
    if config.total_timesteps < saved.total_timesteps:
        raise UsageError(f"--steps {config.total_timesteps}: below the total of {saved.total_timesteps} steps "
                         f"of the checkpoint in {str(run_dir)!r} ({state.get('timesteps', 0)} done); --resume "
                         f"can only raise it (give --steps >= {saved.total_timesteps}, or leave it out)")
    saved.total_timesteps = config.total_timesteps
    if config.max_wall_s is not None:
        saved.max_wall_s = config.max_wall_s
    return state, saved


def _check_checkpoint(run_dir: Path, state: dict[str, Any]) -> None:
    """Refuse (one line naming the file) a checkpoint whose model or replay buffer is missing or cut short.

    ``last_state.json`` records each file's size and SHA-256 (checkpoints of this version); a file
    that does not match is truncated or from another checkpoint.  Without a record, ``last.zip`` must
    be a complete zip archive and the buffer a complete pickle; loading them checks the rest.
    """
    records = state.get("files") if isinstance(state.get("files"), dict) else {}
    again = "start afresh without --resume, or give another --run-dir"
    for name in CHECKPOINT_FILES[:2]:
        path = run_dir / name
        where = f"checkpoint {str(path)!r}"
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise UsageError(f"{where} is missing: --resume needs the model and the replay buffer saved with it "
                             f"(last.zip, last_replay_buffer.pkl); {again}") from None
        except OSError as exc:
            raise UsageError(f"{where}: unreadable ({exc.strerror or exc}); {again}") from None
        record = records.get(name)
        if isinstance(record, dict):
            if len(data) != record.get("bytes") or sha256(data) != record.get("sha256"):
                raise UsageError(f"{where} is not the file last_state.json records ({len(data)} bytes, expected "
                                 f"{record.get('bytes')} with its SHA-256): truncated or from another checkpoint; "
                                 f"{again}")
            continue
        defect = zip_defect(data) if name == "last.zip" else (None if data.endswith(b".") else
                                                               "truncated: the pickle does not end")
        if defect is not None:
            raise UsageError(f"{where}: {defect}; {again}")


def _check_init_policy(name: str, path: Path) -> None:
    """Refuse (one line naming the file) an ``init_policy`` that is missing, truncated or not a SAC policy."""
    if not path.is_file():
        raise UsageError(f"init_policy {name!r}: no policy at {str(path)!r} (the preset starts from a trained "
                         "policy; train or restore that one first)")
    try:
        load_policy(path)
    except ReferenceProtocolError as exc:
        prefix = "init_policy" if name == str(path) else f"init_policy {name!r}"
        raise UsageError(f"{prefix}: {exc}; expected a SAC policy.zip as `workbench train sac` writes it") from None


def train(config: SACConfig, out_dir: str | Path | None = None, run_dir: str | Path | None = None,
          resume: bool = False, progress: bool = True, log: Callable[[str], None] = print,
          on_step: Callable[[int], None] | None = None, *, overwrite: bool = False,
          replace_shipped: bool = False) -> TrainResult:
    """Train SAC on ``workbench/SwingUp-v0`` (see the module docstring for what is written where).

    ``out_dir`` (default :data:`DEFAULT_OUT`) receives the policy set, all four files at once
    and only when an evaluation beats the set there (its recorded score, when its evaluation is
    comparable; a set that cannot be ranked is refused unless ``overwrite``); the shipped
    folder (:data:`SHIPPED_DIR`) only with ``replace_shipped``.  With ``resume``, training
    continues from ``run_dir``'s last checkpoint with its configuration, except that
    ``config.total_timesteps`` may raise the total (not lower it: refused) and
    ``config.max_wall_s``, if set, replaces the wall-time limit.

    Both folders are locked for the run (:class:`workbench.lock.FolderLock`): a second run on either
    is refused (:class:`~workbench.lock.FolderBusy`, a UsageError naming the holder) before any work.
    Bad input (a checkpoint or ``init_policy`` that is missing, truncated or corrupt) is refused with
    a one-line UsageError before training.  Ctrl-C or SIGTERM (also when the environment processes
    got it first) save a checkpoint, then return with ``interrupted = True`` and the ``signal``; an
    environment process that dies saves it too and returns with ``failure``.  ``on_step(timesteps)``
    is called after every agent step (monitoring; raising ``KeyboardInterrupt`` there interrupts).
    """
    out_dir = Path(out_dir) if out_dir is not None else Path(DEFAULT_OUT)
    run_dir = Path(run_dir) if run_dir is not None else Path(DEFAULT_RUN_DIR)
    _check_folders(out_dir, run_dir, replace_shipped)
    state: dict[str, Any] | None = None
    if resume:
        state, config = _resume_state(run_dir, config)
    init = resolve_init_policy(config.init_policy) if state is None else None
    if init is not None:
        _check_init_policy(str(config.init_policy), init)
    with ExitStack() as held:
        held.enter_context(FolderLock(run_dir, "--run-dir"))
        if state is not None:
            _check_checkpoint(run_dir, state)
        if recover(out_dir):
            log(f"restored the previous policy set in {out_dir} (a swap had been cut short)")
        held.enter_context(FolderLock(out_dir, "--out"))
        return _train(config, out_dir, run_dir, state, init, progress=progress, log=log, on_step=on_step,
                      overwrite=overwrite)


def _train(config: SACConfig, out_dir: Path, run_dir: Path, state: dict[str, Any] | None, init: Path | None, *,
           progress: bool, log: Callable[[str], None], on_step: Callable[[int], None] | None,
           overwrite: bool) -> TrainResult:
    """:func:`train` once its input is checked and its folders locked."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    torch.set_num_threads(config.threads)
    eval_env = config.make_env(randomise=False)
    # the training environments' settings: the evaluation one's, with the training randomisation
    env_config = {**eval_env.config(), "randomisation": config.randomisation().to_dict(), "n_envs": config.n_envs}
    run_id = (state or {}).get("run_id") or uuid.uuid4().hex  # kept across resumes: a set of this run is its own
    baseline = _existing_score(out_dir, config, env_config, run_id, overwrite, log)  # as the metadata records
    # one environment in this process, or n_envs processes stepped in parallel (the gradient steps use
    # config.threads torch threads in this one)
    stop = _Stop()  # from here to the end: Ctrl-C and SIGTERM stop the run (before training: and nothing else)
    stop.install()
    env = None
    try:
        env = (_training_env(config.to_dict()) if config.n_envs == 1 else
               _start_env_processes(config.to_dict(), config.n_envs, stop))
        model = _load_model(SAC, config, env, run_dir, state, init, log)
        return _learn(model, config, env, eval_env, env_config, out_dir, run_dir, state, run_id, baseline, stop,
                      progress=progress, on_step=on_step, BaseCallback=BaseCallback, tqdm=tqdm)
    finally:
        stop.disarm()
        if env is not None:
            _close_env(env)
        stop.restore()


def _load_model(SAC: Any, config: SACConfig, env: Any, run_dir: Path, state: dict[str, Any] | None,
                init: Path | None, log: Callable[[str], None]) -> Any:
    """The model to train: the checkpoint's (``state``), one from ``init``'s weights, or a new one."""
    again = "start afresh without --resume, or give another --run-dir"
    if state is not None:
        path = run_dir / "last.zip"
        try:
            model = SAC.load(path, env=env, device="cpu")
        except Exception as exc:  # SB3 and torch raise many kinds on a bad archive: one line names it
            raise UsageError(f"checkpoint {str(path)!r} cannot be loaded ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())}); {again}") from None
        path = run_dir / "last_replay_buffer.pkl"
        try:
            model.load_replay_buffer(path)
        except Exception as exc:
            raise UsageError(f"checkpoint {str(path)!r} cannot be loaded ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())}); {again}") from None
        log(f"resuming at step {model.num_timesteps} ({state.get('episodes', 0)} episodes) from {run_dir}")
        return model
    if init is not None:
        try:
            model = SAC.load(init, env=env, device="cpu", learning_starts=config.learning_starts,
                             buffer_size=config.buffer_size, seed=config.seed)
        except Exception as exc:
            raise UsageError(f"init_policy {str(init)!r} cannot be loaded to train on ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())})") from None
        arch = list(getattr(model.policy, "net_arch", None) or model.policy_kwargs.get("net_arch", []))
        if arch and arch != list(config.net_arch):
            raise UsageError(f"init_policy {config.init_policy!r} has hidden layers {arch}, the configuration "
                             f"{list(config.net_arch)}: give --net {','.join(map(str, arch))}")
        model.set_random_seed(config.seed)
        model.num_timesteps, model._n_updates = 0, 0  # a new run: its steps count from 0
        log(f"starting from the weights of {init}")
        return model
    return SAC("MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.buffer_size,
               learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
               gamma=config.gamma, train_freq=config.train_freq, gradient_steps=config.gradient_steps,
               ent_coef=config.ent_coef, policy_kwargs={"net_arch": list(config.net_arch)},
               seed=config.seed, device="cpu", verbose=0)


def _learn(model: Any, config: SACConfig, env: Any, eval_env: SwingUpEnv, env_config: dict[str, Any],
           out_dir: Path, run_dir: Path, state: dict[str, Any] | None, run_id: str, baseline: float | None,
           stop: _Stop, *, progress: bool, on_step: Callable[[int], None] | None, BaseCallback: type,
           tqdm: Any) -> TrainResult:
    """The training loop of :func:`train`: learn, evaluate, install better sets, checkpoint, and stop well."""
    mon = _Monitor(state, run_id)
    mon.sessions.append({"started": datetime.now(UTC).isoformat(timespec="seconds"),
                         "from_step": int(model.num_timesteps)})
    run_dir.mkdir(parents=True, exist_ok=True)
    target = baseline if baseline is not None else -math.inf  # what an evaluation must beat to be written
    written: dict[str, Any] | None = None
    scores: list[float] = []  # this session's evaluations

    def install(timesteps: int, score: float) -> None:
        """The policy, its metadata, curve and evaluations, as one set (see policy_set)."""
        nonlocal target, written
        policy = policy_bytes(model)
        meta = _metadata(model, mon, config, env_config)
        meta["policy"]["sha256"] = sha256(policy)
        files = {"policy.zip": policy, "metadata.json": dumps(meta).encode(),
                 "reward_curve.csv": csv_text(CURVE_COLUMNS, mon.curve).encode(),
                 "eval.csv": csv_text(EVAL_COLUMNS, mon.evals).encode()}
        with signals_held():  # the set and the record of having written it go together
            install_set(out_dir, files)
            written = {"dir": str(out_dir), "files": list(files), "step": timesteps, "score": score,
                       "replaced_score": baseline}  # what was there before this session
            target = score

    def run_eval(timesteps: int) -> None:
        results = evaluate(model, eval_env, config.eval_q2_0)
        wall = mon.wall()
        for r in results:
            mon.evals.append({"timesteps": timesteps, "episodes": mon.episodes, "wall_s": wall, **r})
        score = eval_score(results)
        scores.append(score)
        mon.last_eval = timesteps
        write_csv(run_dir / "eval.csv", EVAL_COLUMNS, mon.evals)
        peaks = ", ".join(f"{r['q2_0']:+.2f}: {r['peak_q2_rad']:.3f}" for r in results)
        if config.init_policy is not None and int(getattr(model, "_n_updates", 0)) == 0:
            # the policy this run started from, not yet trained here: recorded, never selected
            bar.write(f"eval at step {timesteps}, episode {mon.episodes}: peak |q2| from {peaks} (score {score:.3f}: "
                      "the initial policy, before this run's first gradient step: not a candidate)")
            return
        if score > mon.best_score:
            mon.best_score = score
            mon.best = {"timesteps": timesteps, "episodes": mon.episodes, "score": score, "eval": results}
        if score > target:
            install(timesteps, score)
            peaks += f" (score {score:.3f}, best so far: set written to {out_dir})"
        else:
            peaks += f" (score {score:.3f}; the set in {out_dir} scores {target:.3f}: kept)"
        bar.write(f"eval at step {timesteps}, episode {mon.episodes}: peak |q2| from {peaks}")

    class Callback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.ret = np.zeros(config.n_envs)  # each environment's return so far

        def _on_step(self) -> bool:
            rewards, dones = self.locals["rewards"], self.locals["dones"]
            bar.update(len(dones))
            for i, done in enumerate(dones):
                self.ret[i] += float(rewards[i])
                if not done:
                    continue
                info = self.locals["infos"][i]
                mon.episodes += 1
                mon.returns.append(float(self.ret[i]))
                mon.peaks.append(float(info.get("peak_q2", math.nan)))
                window = mon.returns[-config.curve_window:]
                mon.curve.append({"timesteps": self.num_timesteps, "episodes": mon.episodes, "wall_s": mon.wall(),
                                  "mean_episode_reward": float(np.mean(window))})
                write_csv(run_dir / "reward_curve.csv", CURVE_COLUMNS, mon.curve)  # progress, beside the checkpoint
                bar.set_postfix(episodes=mon.episodes, reward=f"{np.mean(window):.2f}",
                                peak=f"{mon.peaks[-1]:.3f}", refresh=False)
                self.ret[i] = 0.0
            if self.num_timesteps - mon.last_eval >= config.eval_every:
                run_eval(self.num_timesteps)
            if self.num_timesteps - mon.last_checkpoint >= config.checkpoint_every:
                _checkpoint(model, run_dir, mon, config)
            if on_step is not None:
                on_step(self.num_timesteps)
            if config.max_wall_s is not None and mon.wall() >= config.max_wall_s:
                stopped[0] = "max_wall_s"
                return False  # stops learning; the final evaluation and outputs follow
            return True

    bar = tqdm(total=config.total_timesteps, initial=int(model.num_timesteps), unit="step", disable=not progress,
               mininterval=5.0, dynamic_ncols=True, desc=f"SAC ({config.reward})")
    interrupted, signum, failure = False, None, None
    stopped = ["total_timesteps"]
    try:
        try:
            try:
                remaining = config.total_timesteps - int(model.num_timesteps)
                if remaining > 0:
                    model.learn(remaining, callback=Callback(), reset_num_timesteps=False)
                if mon.last_eval < model.num_timesteps:
                    run_eval(int(model.num_timesteps))
            except _WORKER_LOST as exc:
                stop.disarm()
                _await_signal(stop)
                dead = _dead_workers(env)
                if not dead and stop.signum is None:
                    raise  # not an environment process: a fault of its own
                if stop.signum is None:  # not the signal that also stopped this process: a failure
                    failure = (f"an environment process died ({'; '.join(dead)})" if dead else
                               f"an environment process was lost ({type(exc).__name__})")
        except KeyboardInterrupt:  # a signal (first or during the handling of a lost environment), or on_step
            interrupted = True
        stop.disarm()  # from here on a signal is recorded, not acted on: the checkpoint is written whole
        bar.close()
        if interrupted or stop.signum is not None:  # (a lost environment under the same signal included)
            interrupted, signum = True, stop.signum or signal.SIGINT
            stopped[0], failure = "interrupted", None
        elif failure is not None:
            stopped[0] = "environment process died"
        mon.sessions[-1].update({"to_step": int(model.num_timesteps), "wall_s": mon.wall() - mon.wall_before})
        _checkpoint(model, run_dir, mon, config)
        write_csv(run_dir / "reward_curve.csv", CURVE_COLUMNS, mon.curve)
        write_csv(run_dir / "eval.csv", EVAL_COLUMNS, mon.evals)
        meta = _metadata(model, mon, config, env_config)
        meta["policy"]["file"] = str(out_dir / "policy.zip") if written else None
        meta.update(interrupted=interrupted, stopped_by=stopped[0], failure=failure,
                    output={"out_dir": str(out_dir), "written": written, "baseline_score": baseline})
        atomic_write_json(run_dir / "metadata.json", meta)
        _close_env(env)  # after the checkpoint: a process that hangs cannot cost it
    finally:
        bar.close()
    return TrainResult(out_dir, int(model.num_timesteps), mon.episodes, mon.wall(), interrupted, mon.best_score, meta,
                       run_dir=run_dir, written=written, baseline_score=baseline, signal=signum,
                       session_scores=scores, failure=failure)


__all__ = ["SACConfig", "TrainResult", "train", "evaluate", "rollout", "eval_score", "meets_task1_goals",
           "policy_bytes", "checkpoint_total", "DEFAULT_POLICY", "DEFAULT_OUT", "SHIPPED_DIR",
           "DEFAULT_RUN_DIR", "CURVE_COLUMNS", "EVAL_COLUMNS", "SET_FILES", "SHIPPED_SETS", "sample_efficiency",
           "PAPER_PEAK_RAD", "PAPER_EPISODES", "resolve_init_policy"]
