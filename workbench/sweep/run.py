"""Run a sweep: plan the episodes, look them up in the cache, run the rest on Dask, judge, write.

1. **References** (:func:`resolve_references`): each is constructed once here (the registry:
   a name, ``module:Class`` or ``file.py:Class``), recording the data files it reads.  A default
   one that cannot be constructed, or cannot start its nominal episode (a missing policy, no
   cached trajectory for the horizon), is skipped with a one-line warning; a named one is an
   error (one line, exit code 2).
2. **Plan** (:func:`plan`): per reference, the nominal episode of each initial angle, and every
   family x level x seed (a deterministic family: the first seed only).  Every scenario is
   built, so validated, before anything runs.
3. **Keys** (:mod:`workbench.sweep.cache`): each episode's reference is reset here on its
   scenario to record what else it reads; episodes with the same key run once.
4. **Run** (:func:`run_episodes`): what the cache lacks goes to Dask, on a ``LocalCluster`` of
   ``workers`` processes of one thread each, or on the scheduler at ``--scheduler ADDRESS``
   (``Client(address)``) -- the same tasks either way; a :class:`~workbench.sweep.tasks.Preload`
   plugin sets each worker up once.  Results are taken as they complete (``as_completed``), and
   each is written to the cache at once, atomically: Ctrl-C (or SIGTERM) keeps them all and
   raises :class:`SweepInterrupted`; the same command resumes.
5. **Judge** (:func:`~workbench.sweep.results.judge`) each episode against its reference's
   nominal peak; the scores follow (:mod:`workbench.sweep.results`).
"""

from __future__ import annotations

import logging
import math
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from workbench.errors import UsageError
from workbench.scenario import Scenario
from workbench.sweep.cache import FileReads, ResultCache, digests, episode_key, model_digest, source_digest
from workbench.sweep.config import CACHE_SUBDIR, DEFAULT_REFERENCES, SweepConfig
from workbench.sweep.families import FAMILIES
from workbench.sweep.results import NOMINAL, FamilyInfo, SweepResult, SweepRow, judge, task1_goals

#: what a scheduler's address looks like: ``tcp://HOST:PORT`` (also tls, ws, wss, ucx, inproc)
ADDRESS = re.compile(r"^(tcp|tls|ws|wss|ucx|inproc)://[^\s:/]+(:\d{1,5})?/?$")


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during a sweep: what finished is in the cache; the message says how much."""


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (its type where it has none)."""
    return " ".join(str(exc).split()) or type(exc).__name__


# ---------------------------------------------------------------------------------------- references
@dataclass
class SweptReference:
    """A reference of the sweep: its display name, spec, the constructed instance and what it read."""

    name: str
    spec: str
    instance: Any
    target: str
    source: str  # digest of its class's source file
    files: list[str]  # data files read when it was constructed

    def fingerprint(self, scenario: Scenario) -> tuple[dict[str, Any], str | None]:
        """The reference's part of an episode's cache key on ``scenario``, and the error of its reset (if any)."""
        error = None
        with FileReads() as reads:
            try:
                self.instance.reset(scenario)
            except Exception as exc:  # its episode reports it; the key still says what it read
                error = one_line(exc)
        data = digests(sorted(set(self.files) | set(reads.files)))
        return {"spec": self.spec, "target": self.target, "source": self.source, "data": data}, error


def resolve_references(specs: tuple[str, ...] | None, warn: Callable[[str], None]) -> tuple[
        list[SweptReference], dict[str, str]]:
    """Construct each reference once; those that fail are skipped (defaults) or refused (named ones)."""
    from workbench import references as refmod

    explicit = specs is not None
    refs: list[SweptReference] = []
    skipped: dict[str, str] = {}
    used: dict[str, int] = {}
    for spec in specs if explicit else DEFAULT_REFERENCES:  # type: ignore[union-attr]
        base = refmod.reference_name(spec)
        used[base] = used.get(base, 0) + 1
        name = base if used[base] == 1 else f"{base}-{used[base]}"
        try:
            with FileReads() as reads:
                cls = refmod.resolve(spec)
                instance = refmod.make(spec)
        except Exception as exc:
            if explicit:
                if isinstance(exc, UsageError):
                    raise
                raise UsageError(f"--reference {spec!r} cannot be constructed: {one_line(exc)}") from None
            skipped[name] = one_line(exc)
            warn(f"skipping reference {name}: {one_line(exc)}")
            continue
        target = spec if ":" in spec else f"{cls.__module__}:{getattr(cls, '__qualname__', cls)}"
        refs.append(SweptReference(name, spec, instance, target, source_digest(cls), reads.files))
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


def _nominal_scenario(base: Scenario, q2_0: float, seed: int) -> Scenario:
    return base.replace(q2_0=float(q2_0), seed=seed)


def plan(config: SweepConfig, refs: list[SweptReference]) -> list[PlannedEpisode]:
    """Every episode: per reference, the nominal ones (one per initial angle) first, then the families."""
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
    for ref in refs:
        for q in angles:
            out.append(PlannedEpisode(NOMINAL, q, f"{q:g}", first_seed, ref, _nominal_scenario(base, q, first_seed), q))
        for name, level, label, seed, sc, q2 in cells:
            out.append(PlannedEpisode(name, level, label, seed, ref, sc, q2))
    return out


def assign_keys(episodes: list[PlannedEpisode], warn: Callable[[str], None],
                explicit: bool) -> tuple[list[PlannedEpisode], dict[str, str]]:
    """Give each episode its cache key; drop the references whose nominal episodes cannot start.

    A reference's reset on a nominal scenario that raises (no cached trajectory for this
    horizon, say) would fail every one of its episodes: a default reference is skipped with a
    warning, a named one is an error (one line, exit code 2).
    """
    from workbench import __version__

    model = model_digest()
    keys: dict[tuple[str, Any], str] = {}
    broken: dict[str, str] = {}
    for e in episodes:
        if e.reference.name in broken:
            continue
        memo = (e.reference.name, tuple(sorted(e.scenario.to_dict().items())))
        if memo not in keys:
            fp, error = e.reference.fingerprint(e.scenario)
            if error is not None and e.family == NOMINAL:
                broken[e.reference.name] = error
                continue
            keys[memo] = episode_key(model, e.scenario.to_dict(), fp, __version__)
        e.key = keys[memo]
    for name, error in broken.items():
        if explicit:
            raise UsageError(f"--reference {name}: cannot start its nominal episode: {error}")
        warn(f"skipping reference {name}: {error}")
    return [e for e in episodes if e.reference.name not in broken], broken


# ---------------------------------------------------------------------------------------- Dask
def check_address(address: str) -> str:
    """A scheduler address, ``SCHEME://HOST:PORT``; anything else is a one-line error."""
    if not ADDRESS.match(address.strip()):
        raise UsageError(f"--scheduler {address!r}: expected a Dask scheduler address such as tcp://127.0.0.1:8786")
    return address.strip()


@contextmanager
def dask_client(config: SweepConfig, specs: tuple[str, ...], stream: TextIO) -> Iterator[tuple[Any, str]]:
    """A Dask client (and, without ``--scheduler``, its local cluster) with the workers set up; what it is."""
    from distributed import Client, LocalCluster

    from workbench.sweep.tasks import Preload

    for name in ("distributed", "tornado", "bokeh"):
        logging.getLogger(name).setLevel(logging.ERROR)
    cluster = None
    if config.scheduler:
        address = check_address(config.scheduler)
        try:
            client = Client(address, timeout=config.connect_timeout_s, set_as_default=False)
        except Exception as exc:  # OSError, TimeoutError, a comm error: the address does not answer
            raise UsageError(f"--scheduler {address!r}: cannot connect within {config.connect_timeout_s:g} s "
                             f"({one_line(exc)}); is a Dask scheduler running there?") from None
        what = f"the Dask scheduler at {address}"
        try:
            client.wait_for_workers(1, timeout=config.connect_timeout_s)
        except Exception:
            client.close()
            raise UsageError(f"--scheduler {address!r}: the scheduler has no worker (waited "
                             f"{config.connect_timeout_s:g} s); start one with `dask worker {address}`") from None
    else:
        # no dashboard; the scheduler's HTTP routes (health, metrics) on a free loopback port, not :8787
        with _sigint_ignored():  # the workers start ignoring Ctrl-C: the sweep stops them itself, quietly
            cluster = LocalCluster(n_workers=config.workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR, host="127.0.0.1",
                                   scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"})
        client = Client(cluster, set_as_default=False)
        what = f"a local Dask cluster of {config.workers} worker process{'es' if config.workers > 1 else ''}"
    try:
        try:
            client.register_plugin(Preload(specs), name=Preload.name)
        except Exception as exc:
            raise UsageError(f"the Dask workers could not load the workbench: {one_line(exc)}") from None
        yield client, what
    finally:
        _close(client, cluster)


def _close(client: Any, cluster: Any) -> None:
    """Close the client (and the local cluster), quietly: after Ctrl-C the workers may be gone already."""
    for thing in (client, cluster):
        if thing is None:
            continue
        try:
            thing.close(timeout=10)
        except Exception:  # already closed, or a worker killed by the same Ctrl-C
            pass


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while the local workers are spawned: they inherit it (a terminal's Ctrl-C reaches the
    whole process group), and Python and asyncio leave an inherited ignored SIGINT alone."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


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


def run_episodes(config: SweepConfig, todo: list[PlannedEpisode], cache: ResultCache, stream: TextIO,
                 log: Callable[[str], None]) -> tuple[dict[str, dict[str, Any]], str]:
    """Run ``todo`` (unique keys) on Dask; each result is cached as it completes; ``{key: result}``, the cluster."""
    from distributed import as_completed
    from tqdm import tqdm

    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.paper import PAPER_AMPLITUDE
    from workbench.sweep.tasks import run_episode

    results: dict[str, dict[str, Any]] = {}
    if not todo:
        return results, "nothing (every episode was cached)"
    if not config.scheduler:
        from workbench.compare.warmup import warm_up

        warm_up(config.base, stream)  # compile here once, so the local workers load the kernels from the cache
    specs = tuple(dict.fromkeys(e.reference.spec for e in todo))
    with _term_as_interrupt():
        try:
            with dask_client(config, specs, stream) as (client, what):
                log(f"running on {what}")
                futures = {client.submit(run_episode, e.reference.spec, e.reference.name, e.scenario.to_dict(),
                                         key=f"workbench-sweep-{e.key}", pure=False): e for e in todo}
                bar = tqdm(total=len(todo), unit="episode", desc="sweep", file=stream, dynamic_ncols=True,
                           disable=None if config.progress else True)
                try:
                    for fut in as_completed(futures, loop=client.loop):
                        e = futures[fut]
                        try:
                            res = fut.result()
                        except Exception as exc:  # the worker died (a crash), or the task could not run
                            m = EpisodeMetrics.failed(e.reference.name, e.scenario, "crashed",
                                                      f"the episode's task failed: {one_line(exc)}", PAPER_AMPLITUDE)
                            res = {"metrics": m.to_dict(), "cacheable": False}
                        if res.get("cacheable"):
                            cache.put(e.key, {"reference": e.reference.name, "scenario": e.scenario.to_dict(),
                                              "metrics": res["metrics"], "ran_on": res.get("ran_on", "")})
                        results[e.key] = res
                        bar.update(1)
                finally:
                    bar.close()
                    if len(results) < len(futures):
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
    cached: dict[str, dict[str, Any]] = field(default_factory=dict)
    todo: list[PlannedEpisode] = field(default_factory=list)


def prepare(config: SweepConfig, cache: ResultCache, warn: Callable[[str], None]) -> Plan:
    """Everything before the episodes run: references, plan, keys, cache look-ups (errors: one line, exit 2)."""
    pert = config.base.perturbation()
    if pert:
        raise UsageError(f"the base scenario is perturbed ({', '.join(f'{k} = {v!r}' for k, v in pert.items())}): "
                         "a sweep perturbs the nominal plant; leave the perturbation keys out of --config")
    if config.scheduler:
        check_address(config.scheduler)
    refs, skipped = resolve_references(config.references, warn)
    episodes = plan(config, refs)
    episodes, broken = assign_keys(episodes, warn, explicit=config.references is not None)
    skipped.update(broken)
    refs = [r for r in refs if r.name not in broken]
    if not refs:
        raise UsageError("no reference can run: " + "; ".join(f"{k}: {v}" for k, v in skipped.items()))
    p = Plan(refs, skipped, episodes)
    seen: set[str] = set()
    for e in episodes:
        if e.key in seen:
            continue
        seen.add(e.key)
        record = cache.get(e.key)
        if record is not None:
            p.cached[e.key] = {"metrics": record["metrics"], "cacheable": True}
        else:
            p.todo.append(e)
    return p


def judge_rows(config: SweepConfig, episodes: list[PlannedEpisode], results: dict[str, dict[str, Any]],
               cached: set[str]) -> list[SweepRow]:
    """One row per planned episode, judged against its reference's nominal peak from its initial angle."""
    nominal: dict[tuple[str, float], float | None] = {}
    for e in episodes:
        if e.family == NOMINAL:
            m = results[e.key]["metrics"]
            peak = m.get("peak_q2_rad")
            ok = m.get("status") == "ok" and peak is not None and math.isfinite(peak)
            nominal[(e.reference.name, e.nominal_q2)] = float(peak) if ok else None
    goals = task1_goals()
    rows = []
    for e in episodes:
        m = results[e.key]["metrics"]
        peak = nominal.get((e.reference.name, e.nominal_q2))
        success, why = judge(m, peak, config.success_fraction, goals)
        rows.append(SweepRow(family=e.family, level=e.level, label=e.label, seed=e.seed, reference=e.reference.name,
                             metrics=m, nominal_peak_rad=peak, success=success, why=why, key=e.key,
                             cached=e.key in cached))
    return rows


def sweep(config: SweepConfig, cache_dir: Path, stream: TextIO | None = None,
          log: Callable[[str], None] | None = None) -> SweepResult:
    """Run the sweep ``config`` (cache under ``cache_dir``) and return its result (nothing written but the cache)."""
    from workbench.analysis.provenance import provenance

    stream = sys.stderr if stream is None else stream
    say = log or (lambda text: print(f"sweep: {text}", flush=True))

    def warn(text: str) -> None:
        stream.write(f"workbench sweep: warning: {text}\n")
        stream.flush()

    t0 = time.perf_counter()
    cache = ResultCache(cache_dir, enabled=config.cache)
    p = prepare(config, cache, warn)
    n_unique = len(p.cached) + len(p.todo)
    say(f"{len(p.episodes)} episodes ({len(p.refs)} references x {len(config.families)} families, "
        f"{n_unique} distinct): {len(p.cached)} cached, {len(p.todo)} to run")
    results, what = run_episodes(config, p.todo, cache, stream, say)
    results.update(p.cached)
    rows = judge_rows(config, p.episodes, results, set(p.cached))
    families = [FamilyInfo(name=f.name, keys=f.keys, unit=f.unit, random=f.random, description=f.description,
                           levels=tuple(tuple(lv) if isinstance(lv, list) else lv for lv in config.levels_of(f.name)),
                           labels=tuple(f.label(lv) for lv in config.levels_of(f.name)), pair=f.pair)
                for f in (FAMILIES[n] for n in config.families)]
    goals = task1_goals()
    settings = {
        "success_fraction": config.success_fraction,
        "task1_goals": {"y_e_max_mm": goals[0], "orientation_max_mrad": goals[1], "yaw_max_mrad": goals[2]},
        "base_scenario": config.base.to_dict(),
        "duration_s": config.base.duration_s,
        "seeds": list(config.seeds),
        "scheduler": what,
        "cache": str(cache_dir) if config.cache else None,
        "model_sha256": model_digest(),
    }
    return SweepResult(families=families, references=[r.name for r in p.refs], rows=rows, settings=settings,
                       skipped=p.skipped, provenance=provenance(), wall_s=time.perf_counter() - t0,
                       computed=len(p.todo), cached=len(p.cached))


def default_cache_dir(out: Path) -> Path:
    """The cache of a sweep written to ``out``."""
    return Path(out) / CACHE_SUBDIR
