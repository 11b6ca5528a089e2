"""Run a sweep: plan the episodes, look them up in the cache, run the rest on Dask, judge, write.

No line of a reference's code runs in the sweep's process nor in a Dask worker's: it runs in
children (:class:`~workbench.worker.WorkerProcess`, serving :mod:`workbench.sweep.server`), so a
reference that crashes the interpreter or blocks costs only its own job.

1. **References** (:func:`resolve_references`): each is constructed once in the sweep's *host*
   child (the registry: a name, ``module:Class`` or ``file.py:Class``), recording the data files
   it reads and the user's modules it imports.  A default one that cannot be constructed, or
   cannot start its nominal episode (a missing policy, no cached trajectory for the horizon), is
   skipped with a one-line warning; a named one is an error (one line, exit code 2).
2. **Plan** (:func:`plan`): per reference, the nominal episode of each initial angle, and every
   family x level x seed (a deterministic family: the first seed only).  Every scenario is
   built, so validated, before anything runs.
3. **Keys** (:mod:`workbench.sweep.cache`): each episode's reference is reset in the host on its
   scenario to record what else it reads; episodes with the same key run once.  A reset that
   kills the host or outlives the episode's time limit leaves that reference's keys without
   its reads: its episodes run, and are not cached.
4. **Run** (:func:`run_episodes`): what the cache lacks goes to Dask, on a ``LocalCluster`` of
   ``workers`` processes of one thread each, or on the scheduler at ``--scheduler ADDRESS``
   (``Client(address)``, after a probe that it answers as a scheduler within the connect
   timeout) -- the same tasks either way; a :class:`~workbench.sweep.tasks.Preload` plugin
   starts each worker's episode children.  Each episode runs under its time limit
   (:meth:`SweepConfig.episode_limit_s`); a child that dies makes its episode ``crashed``, one
   past the limit ``timeout``.  A reference's nominal episodes run first: where one crashed or
   timed out, the episodes judged against it are not run (they could not succeed) and say why.
   Results are taken as they complete (``as_completed``), and each is written to the cache at
   once, atomically: Ctrl-C (or SIGTERM) keeps them all and raises :class:`SweepInterrupted`;
   the same command resumes.
5. **Judge** (:func:`~workbench.results.sweep.judge`) each episode against its reference's
   nominal peak; the scores follow (:mod:`workbench.results.sweep`), and
   :meth:`~workbench.results.sweep.SweepResult.not_ok` names the references that failed.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

from workbench.errors import UsageError, one_line
from workbench.io import file_digest, model_digest
from workbench.results.sweep import (
    NOMINAL,
    TARGET_FIXED,
    TARGET_OPTIMUM,
    FamilyInfo,
    SweepResult,
    SweepRow,
    checks,
    task1_goals,
)
from workbench.scenario import Scenario
from workbench.sweep.cache import (
    FOLDER_MAX_FILES,
    ResultCache,
    code_digest,
    digests,
    episode_key,
    folder_digest,
    is_user_file,
)
from workbench.sweep.config import CACHE_SUBDIR, DEFAULT_OPTIMUM, DEFAULT_REFERENCES, SweepConfig
from workbench.sweep.families import FAMILIES
from workbench.sweep.server import host_process
from workbench.worker import DIED, TIMEOUT, Outcome, WorkerProcess, sigint_ignored

#: what a scheduler's address looks like: ``tcp://HOST:PORT`` (also tls, ws, wss, ucx, inproc)
ADDRESS = re.compile(r"^(tcp|tls|ws|wss|ucx|inproc)://[^\s:/]+(:\d{1,5})?/?$")


#: statuses of a nominal episode after which the episodes judged against it are not run
NOT_RUN_AFTER = ("crashed", "timeout")


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a sweep: what finished is in the cache; the message says how much."""


# ---------------------------------------------------------------------------------------- references
def _ended(outcome: Outcome, doing: str) -> str:
    """Why a host job gave no answer, in words."""
    if outcome.end == TIMEOUT:
        return f"it took too long {doing}: {outcome.detail}"
    if outcome.end == DIED:
        return f"its process died {doing} ({outcome.detail})"
    return f"the sweep's child failed {doing}: {outcome.detail}"


@dataclass
class SweptReference:
    """A reference of the sweep: its display name, spec, what it resolved to and what its keys are made of.

    ``source``: the digest of its class's source file; ``files``: the data files it read when it was
    constructed; ``modules``: the files of the user's modules it imports; ``folder``: the digest of its
    file's folder (``""`` for a reference of the workbench or of an installed package).
    """

    name: str
    spec: str
    target: str
    source: str
    files: list[str]
    modules: list[str] = field(default_factory=list)
    folder: str = ""
    source_file: str = ""
    #: the whole-body controller it runs under (its name carries it, ``energy@robust``, unless ``nominal``)
    controller: str = "nominal"
    #: it declares ``is_optimum``: its nominal peak sets the shared target (``docs/sweep.md``)
    is_optimum: bool = False
    #: run for the target alone (its nominal episodes), not scored: the sweep did not name it
    target_only: bool = False

    def part(self, files: list[str], modules: list[str]) -> dict[str, Any]:
        """The reference's part of an episode's cache key, with what it read and imported on that episode's reset."""
        return {"spec": self.spec, "target": self.target, "source": self.source, "folder": self.folder,
                "data": digests(sorted(set(self.files) | set(files))),
                "modules": digests(sorted(set(self.modules) | set(modules)))}


def warm_up_in(host: WorkerProcess, base: Scenario) -> None:
    """Load (or compile, once per machine) the kernels in ``host`` (:class:`~workbench.sweep.server.WarmUp`);
    bad input every episode would meet (a missing model) is refused here, one line, exit code 2.  A warm-up
    that fails otherwise is left to the episodes, which report it."""
    from workbench.sweep.server import WarmUp
    from workbench.timeouts import TIMEOUT_STARTUP_S

    outcome = host.run(WarmUp(base.to_dict()), 2 * TIMEOUT_STARTUP_S)
    if outcome.finished and outcome.value:
        raise UsageError(outcome.value)


def resolve_references(specs: tuple[str, ...] | None, warn: Callable[[str], None], host: WorkerProcess,
                       limit_s: float = math.inf, exclude: tuple[Path, ...] = (), strict: bool = True) -> tuple[
        list[SweptReference], dict[str, str]]:
    """Construct each reference once in ``host``; those that fail are skipped (defaults) or refused (named ones).

    ``limit_s``: how long a constructor may take; ``exclude``: folders not hashed with a reference's
    folder (the sweep's outputs and cache); ``strict=False``: named references that fail are skipped too.
    """
    from workbench.sweep.server import Construct

    named = specs is not None
    explicit = named and strict
    refs: list[SweptReference] = []
    skipped: dict[str, str] = {}
    used: dict[str, int] = {}
    for spec in specs if named else DEFAULT_REFERENCES:  # type: ignore[union-attr]
        base = spec.rpartition(":")[2] if ":" in spec else spec  # references.reference_name, without importing them
        used[base] = used.get(base, 0) + 1
        name = base if used[base] == 1 else f"{base}-{used[base]}"
        outcome = host.run(Construct(spec), limit_s)
        info: dict[str, Any] = outcome.value if outcome.finished else {
            "error": _ended(outcome, "while it was constructed"), "usage": False}
        if "error" in info:
            if explicit:
                if info.get("usage"):
                    raise UsageError(info["error"])
                raise UsageError(f"--reference {spec!r} cannot be constructed: {info['error']}")
            skipped[name] = info["error"]
            warn(f"skipping reference {name}: {info['error']}")
            continue
        source_file = info.get("source_file") or ""
        try:
            source = file_digest(source_file) if source_file else ""
        except OSError:
            source = ""
        folder = ""
        if is_user_file(source_file):
            where = os.path.dirname(source_file)
            folder, cut = folder_digest(where, exclude)
            if cut:
                warn(f"reference {name}: its folder {where} holds more than {FOLDER_MAX_FILES} files; the cache key "
                     f"covers the first {FOLDER_MAX_FILES} (keep a reference in a folder of its own)")
        refs.append(SweptReference(name, spec, info["target"], source, list(info.get("files", [])),
                                   list(info.get("modules", [])), folder, source_file,
                                   is_optimum=bool(info.get("is_optimum", False))))
    return refs, skipped


# ---------------------------------------------------------------------------------------- the plan
@dataclass
class PlannedEpisode:
    """One episode of the plan: where it sits, what it runs, the initial angle its nominal has."""

    family: str
    level: Any
    label: str
    seed: int
    reference: SweptReference
    scenario: Scenario
    nominal_q2: float
    key: str = ""
    #: the key of the nominal episode it is judged against (its own for a nominal episode)
    nominal_key: str = ""
    #: whether its result may be cached (not where the key could not record what the reference reads)
    cacheable: bool = True


def _nominal_scenario(base: Scenario, q2_0: float, seed: int) -> Scenario:
    return base.replace(q2_0=float(q2_0), seed=seed)


def under_controllers(refs: list[SweptReference], controllers: tuple[str, ...]) -> list[SweptReference]:
    """Each reference under each controller variant: a reference of its own, named ``NAME@CONTROLLER``
    (``NAME`` alone under ``nominal``), so that the plan, the keys and the scores treat the pair as one."""
    out = []
    for ref in refs:
        for c in controllers:
            name = ref.name if c == "nominal" else f"{ref.name}@{c}"
            out.append(replace(ref, name=name, controller=c))
    return out


def plan(config: SweepConfig, refs: list[SweptReference]) -> list[PlannedEpisode]:
    """Every episode: per reference, the nominal ones (one per initial angle) first, then the families.

    A reference run for the target alone (``target_only``) runs its nominal episodes only.
    """
    base = config.base
    first_seed = config.seeds[0]
    cells: list[tuple[str, Any, str, int, Scenario, float]] = []
    angles: list[float] = []
    for name in config.families:
        fam = FAMILIES[name]
        for level in config.levels_of(name):
            sc = base.replace(**fam.overrides(level))
            q2 = sc.q2_0
            if q2 not in angles:
                angles.append(q2)
            for seed in (config.seeds if fam.random else (first_seed,)):
                cells.append((name, list(level) if fam.pair else level, fam.label(level), seed,
                              sc.replace(seed=seed), q2))
    if base.q2_0 not in angles:
        angles.insert(0, base.q2_0)
    out: list[PlannedEpisode] = []
    for ref in refs:  # each under its controller (under_controllers)
        c = ref.controller
        for q in angles:
            out.append(PlannedEpisode(NOMINAL, q, f"{q:g}", first_seed, ref,
                                      _nominal_scenario(base, q, first_seed).replace(controller=c), q))
        if ref.target_only:
            continue
        for name, level, label, seed, sc, q2 in cells:
            out.append(PlannedEpisode(name, level, label, seed, ref, sc.replace(controller=c), q2))
    return out


def target_reference(config: SweepConfig, refs: list[SweptReference], warn: Callable[[str], None],
                     host: WorkerProcess, limit_s: float, exclude: tuple[Path, ...]) -> SweptReference | None:
    """The reference whose nominal peaks set the shared target: the optimum (``is_optimum``) under the
    nominal controller; ``None`` with ``--target-rad``.

    Where the sweep does not run the optimum under the nominal controller, it is added for its
    nominal episodes alone (``target_only``): the one swept under another controller, else
    :data:`DEFAULT_OPTIMUM` (:func:`prepare` says so once its nominal episodes can start).  An optimum that
    cannot be constructed is refused (one line, exit code 2).
    """
    if config.target_rad is not None:
        return None
    for r in refs:
        if r.is_optimum and r.controller == "nominal":
            return r
    known = next((r for r in refs if r.is_optimum), None)
    if known is not None:
        return replace(known, name=known.name.split("@")[0], controller="nominal", target_only=True)
    found, _ = resolve_references((DEFAULT_OPTIMUM,), lambda text: None, host, limit_s, exclude, strict=False)
    if not found or not found[0].is_optimum:
        raise UsageError(f"the target is {config.success_fraction:g} x the optimum's nominal peak, and the "
                         f"optimum {DEFAULT_OPTIMUM!r} cannot be constructed: give --target-rad RAD (a fixed "
                         "amplitude) instead")
    return replace(found[0], target_only=True)


def assign_keys(episodes: list[PlannedEpisode], warn: Callable[[str], None], explicit: bool, host: WorkerProcess,
                limit_s: Callable[[Scenario], float] = lambda sc: math.inf) -> tuple[
        list[PlannedEpisode], dict[str, str]]:
    """Give each episode its cache key (its reference reset in ``host`` on its scenario); drop the references
    whose nominal episodes cannot start.

    A reference's reset on a nominal scenario that raises (no cached trajectory for this
    horizon, say) would fail every one of its episodes: a default reference is skipped with a
    warning, a named one is an error (one line, exit code 2).  A reset that kills the host or
    outlives ``limit_s`` of its scenario is told in one warning: that reference is not reset
    again, and its episodes run with keys that lack what it reads, not cached.
    """
    from workbench import __version__
    from workbench.sweep.server import Reset

    model = model_digest()
    code = code_digest()
    keys: dict[tuple[str, Any], tuple[str, bool]] = {}
    broken: dict[str, str] = {}
    unreset: set[str] = set()
    for e in episodes:
        ref = e.reference
        if ref.name in broken:
            continue
        scenario = e.scenario.to_dict()
        memo = (ref.name, tuple(sorted(scenario.items())))
        if memo not in keys:
            files: list[str] = []
            modules: list[str] = []
            complete = ref.name not in unreset
            if complete:
                outcome = host.run(Reset(ref.spec, scenario), limit_s(e.scenario))
                if outcome.finished:
                    files, modules = outcome.value["files"], outcome.value["modules"]
                    error = outcome.value["error"]
                    if error is not None and e.family == NOMINAL:
                        broken[ref.name] = error
                        continue
                else:
                    complete = False
                    unreset.add(ref.name)
                    warn(f"reference {ref.name}: {_ended(outcome, 'while it was reset')}; its episodes run, and "
                         "are not cached")
            part = ref.part(files, modules)
            if not complete:
                part["unread"] = True
            keys[memo] = (episode_key(model, scenario, part, __version__, code), complete)
        e.key, e.cacheable = keys[memo]
    target_only = {e.reference.name for e in episodes if e.reference.target_only}
    for name, error in broken.items():
        if name in target_only:  # not the user's: prepare refuses the target it cannot set
            continue
        if explicit:
            raise UsageError(f"--reference {name}: cannot start its nominal episode: {error}")
        warn(f"skipping reference {name}: {error}")
    kept = [e for e in episodes if e.reference.name not in broken]
    nominal = {(e.reference.name, e.nominal_q2): e.key for e in kept if e.family == NOMINAL}
    for e in kept:
        e.nominal_key = nominal.get((e.reference.name, e.nominal_q2), "")
    return kept, broken


# ---------------------------------------------------------------------------------------- Dask
def check_address(address: str) -> str:
    """A scheduler address, ``SCHEME://HOST:PORT``; anything else is a one-line error."""
    if not ADDRESS.match(address.strip()):
        raise UsageError(f"--scheduler {address!r}: expected a Dask scheduler address such as tcp://127.0.0.1:8786")
    return address.strip()


async def _identity(address: str, timeout: float) -> dict[str, Any]:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def probe_scheduler(address: str, timeout: float) -> None:
    """Refuse, within about ``timeout``, an address where no Dask scheduler answers (one line, exit code 2).

    ``Client(address, timeout=...)`` waits forever on something that accepts the connection and
    never answers (a plain TCP server); the probe asks for the scheduler's identity under its own
    deadline first.
    """
    import asyncio

    try:
        info = asyncio.run(asyncio.wait_for(_identity(address, timeout), timeout))
    except TimeoutError:
        raise UsageError(f"--scheduler {address!r}: cannot connect within {timeout:g} s (nothing answered as a "
                         "Dask scheduler there); is a Dask scheduler running there?") from None
    except Exception as exc:  # OSError, a comm error: the address does not answer
        why = one_line(exc, typed=False)
        raise UsageError(f"--scheduler {address!r}: cannot connect within {timeout:g} s ({why}); "
                         "is a Dask scheduler running there?") from None
    kind = info.get("type") if isinstance(info, dict) else None
    if kind != "Scheduler":
        what = f"a Dask {kind}" if isinstance(kind, str) else "something that is not a Dask scheduler"
        raise UsageError(f"--scheduler {address!r}: cannot connect: {what} answered there, not a scheduler")


#: the loggers of Dask (and what it runs on) that the sweep keeps quiet
QUIET_LOGGERS = ("distributed", "tornado", "bokeh", "asyncio")


@contextmanager
def _quiet_logs() -> Iterator[None]:
    """Dask's loggers (each, children with their own level too) silenced for the sweep, restored after."""
    manager = logging.Logger.manager
    names = [n for n in list(manager.loggerDict) if n.split(".")[0] in QUIET_LOGGERS] + list(QUIET_LOGGERS)
    previous = {n: logging.getLogger(n).level for n in set(names)}
    for n in previous:
        logging.getLogger(n).setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for n, level in previous.items():
            logging.getLogger(n).setLevel(level)


@contextmanager
def dask_client(config: SweepConfig, specs: tuple[str, ...], stream: TextIO) -> Iterator[tuple[Any, str]]:
    """A Dask client (and, without ``--scheduler``, its local cluster) with the workers set up; what it is."""
    from distributed import Client, LocalCluster

    from workbench.sweep.tasks import Preload

    cluster = None
    with _quiet_logs():
        if config.scheduler:
            address = check_address(config.scheduler)
            probe_scheduler(address, config.connect_timeout_s)
            try:
                client = Client(address, timeout=config.connect_timeout_s, set_as_default=False)
            except Exception as exc:  # OSError, TimeoutError, a comm error: the address does not answer
                raise UsageError(f"--scheduler {address!r}: cannot connect within {config.connect_timeout_s:g} s "
                                 f"({one_line(exc, typed=False)}); is a Dask scheduler running there?") from None
            what = f"the Dask scheduler at {address}"
            try:
                client.wait_for_workers(1, timeout=config.connect_timeout_s)
            except Exception:
                _close(client, None)
                raise UsageError(f"--scheduler {address!r}: the scheduler has no worker (waited "
                                 f"{config.connect_timeout_s:g} s); start one with `dask worker {address}`") from None
        else:
            # no dashboard; the scheduler's HTTP routes (health, metrics) on a free loopback port, not :8787
            with sigint_ignored():  # the workers start ignoring Ctrl-C: the sweep stops them itself, quietly
                cluster = LocalCluster(n_workers=config.workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.CRITICAL, host="127.0.0.1",
                                       scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
            client = Client(cluster, set_as_default=False)
            what = f"a local Dask cluster of {config.workers} worker process{'es' if config.workers > 1 else ''}"
        try:
            try:
                client.register_plugin(Preload(specs, quiet=cluster is not None), name=Preload.name)
            except Exception as exc:
                why = one_line(exc, typed=False)
                raise UsageError(f"the Dask workers could not load the workbench: {why}") from None
            yield client, what
        finally:
            _close(client, cluster)


#: how long closing the client, then the local cluster, may take [s]
CLOSE_TIMEOUT_S = 60.0


def _close(client: Any, cluster: Any) -> None:
    """Close the client, then the local cluster (its workers before its scheduler), quietly.

    The client first: nothing then asks the scheduler for anything while the cluster retires
    its workers and stops the scheduler last, so no worker's heartbeat meets a closed scheduler.
    After Ctrl-C the workers may be gone already; a close that fails is not an error of the sweep.
    """
    for thing in (client, cluster):
        if thing is None:
            continue
        try:
            thing.close(timeout=CLOSE_TIMEOUT_S)
        except Exception:  # already closed, or a worker killed by the same Ctrl-C
            pass


@contextmanager
def _term_as_interrupt() -> Iterator[None]:
    """While the episodes run, SIGTERM stops the sweep as Ctrl-C does (what finished is kept)."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) is signal.SIG_IGN:
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _not_run(e: PlannedEpisode, nominal: dict[str, Any]) -> dict[str, Any]:
    """The result of an episode not run because its nominal episode crashed or timed out (it could not succeed)."""
    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.paper import PAPER_AMPLITUDE

    status = nominal.get("status", "crashed")
    reason = nominal.get("reason") or ""
    verb = "timed out" if status == "timeout" else status
    m = EpisodeMetrics.failed(e.reference.name, e.scenario, status,
                              f"not run: its nominal episode (q2_0 = {e.nominal_q2:g}) {verb}: {reason}",
                              PAPER_AMPLITUDE)
    return {"metrics": m.to_dict(), "cacheable": False}


def run_episodes(config: SweepConfig, todo: list[PlannedEpisode], cache: ResultCache, stream: TextIO,
                 log: Callable[[str], None], warmed: bool = False) -> tuple[dict[str, dict[str, Any]], str]:
    """Run ``todo`` (unique keys) on Dask; each result is cached as it completes; ``{key: result}``, the cluster.

    ``warmed``: the kernels were loaded already (else, for a local cluster, in a child first).

    The nominal episodes go first; an episode judged against a nominal one still to run waits for
    it, and is not run where it crashed or timed out (:func:`_not_run`).
    """
    from distributed import as_completed
    from tqdm import tqdm

    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.paper import PAPER_AMPLITUDE
    from workbench.sweep.tasks import run_episode

    results: dict[str, dict[str, Any]] = {}
    if not todo:
        return results, "nothing (every episode was cached)"
    if not config.scheduler and not warmed:
        with host_process() as host:  # compiled once, so the local workers' children load the kernels from the cache
            warm_up_in(host, config.base)
    specs = tuple(dict.fromkeys(e.reference.spec for e in todo))
    keys = {e.key for e in todo}
    waiting: dict[str, list[PlannedEpisode]] = {}
    first: list[PlannedEpisode] = []
    for e in todo:
        if e.nominal_key and e.nominal_key != e.key and e.nominal_key in keys:
            waiting.setdefault(e.nominal_key, []).append(e)
        else:
            first.append(e)

    def keep(e: PlannedEpisode, res: dict[str, Any]) -> None:
        if res.get("cacheable") and e.cacheable:
            cache.put(e.key, {"reference": e.reference.name, "scenario": e.scenario.to_dict(),
                              "metrics": res["metrics"], "ran_on": res.get("ran_on", ""),
                              "process": res.get("process")})
        results[e.key] = res

    with _term_as_interrupt():
        try:
            with dask_client(config, specs, stream) as (client, what):
                log(f"running on {what}")
                futures: dict[Any, PlannedEpisode] = {}

                def submit(e: PlannedEpisode) -> Any:
                    fut = client.submit(run_episode, e.reference.spec, e.reference.name, e.scenario.to_dict(),
                                        config.episode_limit_s(e.scenario), key=f"workbench-sweep-{e.key}",
                                        pure=False)
                    futures[fut] = e
                    return fut

                bar = tqdm(total=len(todo), unit="episode", desc="sweep", file=stream, dynamic_ncols=True,
                           disable=None if config.progress else True)
                pending = as_completed([submit(e) for e in first], loop=client.loop)
                try:
                    for fut in pending:
                        e = futures[fut]
                        try:
                            res = fut.result()
                        except Exception as exc:  # the Dask worker died, or the task could not run
                            why = f"the episode's task failed: {one_line(exc, typed=False)}"
                            m = EpisodeMetrics.failed(e.reference.name, e.scenario, "crashed", why, PAPER_AMPLITUDE)
                            res = {"metrics": m.to_dict(), "cacheable": False}
                        keep(e, res)
                        bar.update(1)
                        status = res["metrics"].get("status")
                        for d in waiting.pop(e.key, []):
                            if status in NOT_RUN_AFTER:
                                keep(d, _not_run(d, res["metrics"]))
                                bar.update(1)
                            else:
                                pending.add(submit(d))
                finally:
                    bar.close()
                    if len(results) < len(todo):
                        client.cancel(list(futures))
        except KeyboardInterrupt:
            raise SweepInterrupted(f"{len(results)} of {len(todo)} episodes finished and are kept in "
                                   f"{cache.folder}; run the same command to resume") from None
    return results, what


# ---------------------------------------------------------------------------------------- the whole sweep
@dataclass
class Plan:
    """The planned sweep before it runs: references, episodes, what the cache holds."""

    refs: list[SweptReference]
    skipped: dict[str, str]
    episodes: list[PlannedEpisode]
    #: the reference whose nominal peaks set the shared target (``None``: ``--target-rad``)
    target: SweptReference | None = None
    cached: dict[str, dict[str, Any]] = field(default_factory=dict)
    todo: list[PlannedEpisode] = field(default_factory=list)


def prepare(config: SweepConfig, cache: ResultCache, warn: Callable[[str], None],
            exclude: tuple[Path, ...] = (), lookup: bool = True, host: WorkerProcess | None = None) -> Plan:
    """Everything before the episodes run: references, plan, keys (errors: one line, exit 2), and, with
    ``lookup``, the cache look-ups (:func:`look_up`).  ``exclude``: folders not hashed with a reference's;
    ``host``: the child that constructs and resets the references (default: one for this call)."""
    pert = config.base.perturbation()
    if pert:
        raise UsageError(f"the base scenario is perturbed ({', '.join(f'{k} = {v!r}' for k, v in pert.items())}): "
                         "a sweep perturbs the nominal plant; leave the perturbation keys out of --config")
    if config.scheduler:
        check_address(config.scheduler)
    with contextlib.ExitStack() as stack:
        if host is None:
            host = stack.enter_context(host_process())
        refs, skipped = resolve_references(config.references, warn, host, config.episode_limit_s(config.base),
                                           exclude)
        refs = under_controllers(refs, config.controllers)
        target = target_reference(config, refs, warn, host, config.episode_limit_s(config.base), exclude)
        extra = [target] if target is not None and target.target_only else []
        episodes = plan(config, refs + extra)
        episodes, broken = assign_keys(episodes, warn, explicit=config.references is not None, host=host,
                                       limit_s=config.episode_limit_s)
    if target is not None and target.name in broken:  # no nominal peak to set the target from
        raise UsageError(f"the target is a fraction of {target.name}'s nominal peak, and {target.name} cannot start "
                         f"its nominal episode: {broken[target.name]}; give --target-rad RAD (a fixed amplitude) "
                         "instead")
    if target is not None and target.target_only:
        warn(f"{target.name} is not swept: its nominal episodes run to set the target "
             f"({config.success_fraction:g} x its nominal peak)")
    skipped.update(broken)
    refs = [r for r in refs if r.name not in broken]
    if not refs:
        raise UsageError("no reference can run: " + "; ".join(f"{k}: {v}" for k, v in skipped.items()))
    p = Plan(refs, skipped, episodes, target)
    if lookup:
        look_up(p, cache)
    return p


def look_up(p: Plan, cache: ResultCache) -> Plan:
    """Split the plan's distinct episodes into the cached ones and those to run (``p.cached``, ``p.todo``)."""
    p.cached.clear()
    p.todo.clear()
    seen: set[str] = set()
    for e in p.episodes:
        if e.key in seen:
            continue
        seen.add(e.key)
        record = cache.get(e.key) if e.cacheable else None
        if record is not None:
            p.cached[e.key] = {"metrics": record["metrics"], "cacheable": True}
        else:
            p.todo.append(e)
    return p


def targets(config: SweepConfig, episodes: list[PlannedEpisode], results: dict[str, dict[str, Any]],
            target: SweptReference | None) -> tuple[dict[float, float | None], dict[float, float | None]]:
    """The shared target per initial angle, and the optimum's nominal peak it comes from (``{}`` with a fixed
    target): ``config.success_fraction`` x the peak of ``target``'s nominal episode from that angle (``None``
    where that episode did not finish ok), or ``config.target_rad`` from every angle."""
    angles = sorted({e.nominal_q2 for e in episodes})
    if target is None:
        return {q: float(config.target_rad) for q in angles}, {}  # type: ignore[arg-type]
    peaks: dict[float, float | None] = {}
    for e in episodes:
        if e.family == NOMINAL and e.reference.name == target.name:
            peaks[e.nominal_q2] = _ok_peak(results[e.key]["metrics"])
    return ({q: (config.success_fraction * peaks[q] if peaks.get(q) is not None else None) for q in angles},
            peaks)


def _ok_peak(m: dict[str, Any]) -> float | None:
    peak = m.get("peak_q2_rad")
    return float(peak) if m.get("status") == "ok" and peak is not None and math.isfinite(peak) else None


def judge_rows(config: SweepConfig, episodes: list[PlannedEpisode], results: dict[str, dict[str, Any]],
               cached: set[str], target: dict[float, float | None]) -> list[SweepRow]:
    """One row per planned episode of a scored reference (not one run for the target alone), judged by every
    rule (:func:`~workbench.results.sweep.checks`): against ``target`` (the shared target per initial angle)
    and, for the relative rules, its reference's own nominal peak from its initial angle."""
    nominal: dict[tuple[str, float], float | None] = {}
    for e in episodes:
        if e.family == NOMINAL:
            nominal[(e.reference.name, e.nominal_q2)] = _ok_peak(results[e.key]["metrics"])
    goals = task1_goals()
    rows = []
    for e in episodes:
        if e.reference.target_only:
            continue
        m = results[e.key]["metrics"]
        peak = nominal.get((e.reference.name, e.nominal_q2))
        verdicts, why = checks(m, target.get(e.nominal_q2), peak, config.success_fraction, goals)
        if not verdicts["combined"] and target.get(e.nominal_q2) is None and not why.startswith("status"):
            why = f"no target from q2_0 = {e.nominal_q2:g}: the optimum's nominal episode did not finish ok"
        rows.append(SweepRow(family=e.family, level=e.level, label=e.label, seed=e.seed, reference=e.reference.name,
                             metrics=m, nominal_peak_rad=peak, success=verdicts["combined"], why=why, key=e.key,
                             cached=e.key in cached, target_rad=target.get(e.nominal_q2), checks=verdicts))
    return rows


def sweep(config: SweepConfig, cache_dir: Path, stream: TextIO | None = None,
          log: Callable[[str], None] | None = None, out: Path | None = None,
          on_planned: Callable[[], None] | None = None, host: WorkerProcess | None = None) -> SweepResult:
    """Run the sweep ``config`` (cache under ``cache_dir``) and return its result (nothing written but the cache).

    ``out``: the output folder (with the cache, never hashed as part of a reference's folder);
    ``on_planned``: called once the references and keys are known, before the cache is read and
    anything runs (the command line takes its folder locks there); ``host``: the host child
    (:func:`~workbench.sweep.server.host_process`; the command line starts it first thing, so
    that it imports while the command does), stopped here once the keys are made.
    """
    from workbench.analysis.provenance import provenance

    stream = sys.stderr if stream is None else stream
    say = log or (lambda text: print(f"sweep: {text}", flush=True))

    def warn(text: str) -> None:
        stream.write(f"workbench sweep: warning: {text}\n")
        stream.flush()

    t0 = time.perf_counter()
    cache = ResultCache(cache_dir, enabled=config.cache, warn=warn)
    exclude = tuple(Path(d).resolve() for d in (out, cache_dir) if d is not None)
    with host or host_process() as host:
        host.start()
        p = prepare(config, cache, warn, exclude, lookup=False, host=host)
        if on_planned is not None:
            on_planned()
        look_up(p, cache)
        extra = sum(1 for e in p.episodes if e.reference.target_only)
        for_target = f", {extra} more of {p.target.name} for the target" if extra and p.target is not None else ""
        say(f"{len(p.episodes) - extra} episodes ({len(p.refs)} references x {len(config.families)} families"
            f"{for_target}; {len(p.cached) + len(p.todo)} distinct): {len(p.cached)} cached, {len(p.todo)} to run")
        if p.todo and not config.scheduler:  # the kernels, once, before the local workers' children look for them
            warm_up_in(host, config.base)
    results, what = run_episodes(config, p.todo, cache, stream, say, warmed=True)
    results.update(p.cached)
    target, optimum_peaks = targets(config, p.episodes, results, p.target)
    rows = judge_rows(config, p.episodes, results, set(p.cached), target)
    families = [FamilyInfo(name=f.name, keys=f.keys, unit=f.unit, random=f.random, description=f.description,
                           levels=tuple(tuple(lv) if isinstance(lv, list) else lv for lv in config.levels_of(f.name)),
                           labels=tuple(f.label(lv) for lv in config.levels_of(f.name)), pair=f.pair)
                for f in (FAMILIES[n] for n in config.families)]
    goals = task1_goals()
    settings = {
        "success_fraction": config.success_fraction,
        "target": {"rule": TARGET_FIXED if p.target is None else TARGET_OPTIMUM,
                   "fraction": None if p.target is None else config.success_fraction,
                   "reference": None if p.target is None else p.target.name,
                   "added": p.target is not None and p.target.target_only,
                   "target_rad": {f"{q:g}": v for q, v in target.items()},
                   "optimum_peak_rad": {f"{q:g}": v for q, v in optimum_peaks.items()}},
        "task1_goals": {"y_e_max_mm": goals[0], "orientation_max_mrad": goals[1], "yaw_max_mrad": goals[2]},
        "base_scenario": config.base.to_dict(),
        "duration_s": config.base.duration_s,
        "seeds": list(config.seeds),
        "controllers": list(config.controllers),
        "scheduler": what,
        "cache": str(cache_dir) if config.cache else None,
        "model_sha256": model_digest(),
        "episode_limit_s": config.episode_limit_s(config.base),
    }
    return SweepResult(families=families, references=[r.name for r in p.refs], rows=rows, settings=settings,
                       skipped=p.skipped, provenance=provenance(config.controllers), wall_s=time.perf_counter() - t0,
                       computed=len(p.todo), cached=len(p.cached))


def default_cache_dir(out: Path) -> Path:
    """The cache of a sweep written to ``out``."""
    return Path(out) / CACHE_SUBDIR
