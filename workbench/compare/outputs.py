"""A comparison's outputs, all of them or none: staged in a hidden folder, then swapped in as one set.

Under ``out``: ``report.pdf``, ``metrics.json`` (one ``EpisodeMetrics.to_dict`` per episode,
NaN written as ``null``), ``metrics.csv`` (the same, ``EpisodeMetrics.flat``), ``traces/*.npz``
and, with ``video``, ``videos/*.mp4``.  An error or Ctrl-C (or SIGTERM) leaves the previous
outputs untouched and no partial file behind; an unwritable path is refused before any work
(:func:`check_outputs`) and a file-system error is one line (:class:`OutputError`, exit code 2).

The staging folder ``out/.compare-*`` records its owner (pid, start time, host); the next run
removes those whose owner is gone (a killed run).  :func:`install` swaps the whole set: see there.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

from workbench.analysis.metrics import EpisodeMetrics
from workbench.errors import UsageError
from workbench.io import atomic_path, check_output_dir, check_output_file, csv_table, model_digest, sanitise
from workbench.results.sweep import COMPATIBLE_KEYS, SWEEP_FORMAT, RobustnessScores, check_format, scores_from
from workbench.scenario import Scenario

OUTPUT_FILES = ("report.pdf", "metrics.json", "metrics.csv")
OUTPUT_DIRS = ("traces", "videos")
#: everything under ``out`` that is ours, in the order the previous set goes aside (its index files first)
OUTPUT_SET = OUTPUT_FILES + OUTPUT_DIRS
#: the staging folder's scratch space (the children's result files, the frames), never installed
WORK_DIR = ".work"
STAGING_PREFIX = ".compare-"
#: in the staging folder: ``pid start-time host`` of the process that owns it
OWNER_FILE = "owner"
#: a staging folder with no owner file (a run that is just starting, or an old version's) is stale after this [s]
UNOWNED_STALE_S = 3600.0

_replace = os.replace  # every move of the install goes through here (the tests watch it)


class OutputError(UsageError):
    """An output could not be written (a file-system error): one line, exit code 2, nothing installed."""


def os_reason(exc: OSError) -> str:
    """``strerror: 'path'`` of an ``OSError``, on one line."""
    what = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
    return f"{what}: {str(exc.filename)!r}" if exc.filename else what


def check_outputs(out: str | Path, json_path: str | Path | None) -> tuple[Path, Path | None]:
    """Refuse, before any work, an ``--out`` or ``--json`` the run could not write (one line, exit 2).

    ``--json`` may not lie inside a piece of the output set (``out/traces/...``, ``out/report.pdf``):
    the install would replace it.  ``out/metrics.json`` itself is allowed (the same content).
    """
    from workbench.lock import LOCK_FILE

    out_p = check_output_dir(out, "--out")
    json_p = check_output_file(json_path, "--json")
    if json_p is not None:
        try:
            rel = json_p.resolve().relative_to(out_p.resolve())
        except ValueError:
            rel = None
        if rel is not None and rel.parts and rel.parts[0] in OUTPUT_SET and rel != Path("metrics.json"):
            raise UsageError(f"--json {str(json_path)!r} lies in {rel.parts[0]} under --out {str(out)!r}, "
                             "which every run replaces: give a path outside the output set")
        if rel is not None and rel.parts and (rel.parts[0] == LOCK_FILE or rel.parts[0].startswith(STAGING_PREFIX)):
            what = "the folder's lock file" if rel.parts[0] == LOCK_FILE else "a run's staging folder"
            raise UsageError(f"--json {str(json_path)!r} is {what} under --out {str(out)!r}: give another path")
    return out_p, json_p


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name one file: the same resolved path, or (both existing) the same inode."""
    a, b = Path(a), Path(b)
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def metrics_csv(metrics: Iterable[EpisodeMetrics], robustness: Mapping[str, float] | None = None) -> str:
    """One :meth:`EpisodeMetrics.flat` row per episode (``task1.y_e_max_mm`` ...); NaN as an empty cell.

    ``robustness`` (:func:`robustness_scores`): a last column :data:`ROBUSTNESS_KEY`, the sweep's
    score of each row's reference (empty where the sweep did not score it).
    """
    rows = [sanitise(m.flat()) for m in metrics]
    if robustness is not None:
        rows = with_robustness(rows, robustness)
    return csv_table(rows)


# ---------------------------------------------------------------------- the robustness score of a sweep
#: the key (JSON) and column (CSV) of each reference's robustness score, when a sweep result applies
ROBUSTNESS_KEY = "robustness_score"
#: a sweep result to read instead of ``<out>/sweep/sweep.json`` (where ``workbench sweep`` writes by default)
SWEEP_ENV = "WORKBENCH_SWEEP"


#: where the sweep a comparison reads came from: the option, the environment, or beside ``--out``
SWEEP_GIVEN, SWEEP_FROM_ENV, SWEEP_BESIDE_OUT = "--sweep", f"${SWEEP_ENV}", "beside --out"


def sweep_source(out: str | Path, sweep: str | Path | None = None) -> tuple[Path, str]:
    """The sweep result a comparison written to ``out`` reads, and where that came from: ``sweep``
    (:data:`SWEEP_GIVEN`), else ``$WORKBENCH_SWEEP`` (:data:`SWEEP_FROM_ENV`), else
    ``out/sweep/sweep.json`` (:data:`SWEEP_BESIDE_OUT`: ``workbench sweep``'s default beside
    ``workbench compare``'s).  The path may not exist."""
    if sweep is not None:
        return Path(sweep), SWEEP_GIVEN
    env = os.environ.get(SWEEP_ENV)
    if env:
        return Path(env), SWEEP_FROM_ENV
    return Path(out) / "sweep" / "sweep.json", SWEEP_BESIDE_OUT


def find_sweep(out: str | Path, sweep: str | Path | None = None) -> Path | None:
    """The sweep result :func:`sweep_source` names, where it is a file; ``None`` if absent."""
    path, _ = sweep_source(out, sweep)
    return path if path.is_file() else None


class SweepUnusable(ValueError):
    """A sweep result that cannot be read, or does not apply to the comparison (the message says why)."""


def read_sweep(path: str | Path, base: Scenario) -> RobustnessScores:
    """The scores of the sweep result at ``path`` (every rule's, per family, its target), where it applies to
    ``base``; ``scores`` (the combined rule's) checked as numbers in [0, 1].

    :class:`SweepUnusable` (why, in words) where ``path`` is missing or a folder, is not a sweep
    result (``workbench sweep``'s ``sweep.json``), ran another horizon, shaping, limits, mode or
    platform wrench (:data:`~workbench.results.sweep.COMPATIBLE_KEYS`) or another model (its
    ``model_sha256``), or holds a score that is not a number in [0, 1].
    """
    path = Path(path)
    if path.is_dir():
        raise SweepUnusable("is a folder: expected the sweep.json that `workbench sweep` writes")
    if not path.exists():
        raise SweepUnusable("does not exist")
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise SweepUnusable(f"cannot be read: {os_reason(exc)}") from None
    except ValueError:  # not JSON, not text
        raise SweepUnusable("is not JSON: expected the sweep.json that `workbench sweep` writes") from None
    if not isinstance(data, dict):
        raise SweepUnusable(f"is not a sweep result (no format {SWEEP_FORMAT!r}): expected the sweep.json that "
                            "`workbench sweep` writes")
    try:
        check_format(data.get("format"))
    except ValueError as exc:
        raise SweepUnusable(str(exc)) from None
    settings = data.get("settings")
    theirs = settings.get("base_scenario") if isinstance(settings, dict) else None
    scores = data.get("scores")
    if not isinstance(theirs, dict) or not isinstance(scores, dict):
        raise SweepUnusable("is not a complete sweep result (its settings.base_scenario or scores are missing)")
    mine = base.to_dict()
    differ = [f"{k} = {theirs[k]!r} (this comparison: {mine[k]!r})" for k in COMPATIBLE_KEYS
              if k in theirs and k in mine and sanitise(theirs[k]) != sanitise(mine[k])]
    if differ:
        raise SweepUnusable(f"ran another scenario: {'; '.join(differ)}")
    digest = settings.get("model_sha256")
    if digest is not None:
        from workbench.paths import default_model_path

        try:
            now = model_digest()
        except OSError:  # the model itself is checked (one line) when the episodes load it
            now = None
        if now is not None and digest != now:
            raise SweepUnusable(f"ran another model (its model_sha256 {str(digest)[:12]}... is not that of "
                                f"{default_model_path()}, {now[:12]}...)")
    out: dict[str, float] = {}
    for ref, v in scores.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0.0 <= v <= 1.0:
            raise SweepUnusable(f"gives reference {str(ref)!r} the score {v!r}: a robustness score is a number "
                                "in [0, 1]")
        out[str(ref)] = float(v)
    return replace(scores_from(data, str(path)), scores=out)


def load_robustness(out: str | Path, base: Scenario, sweep: str | Path | None = None,
                    warn: Callable[[str], None] | None = None) -> tuple[Path | None, RobustnessScores | None]:
    """The sweep a comparison reads (:func:`sweep_source`) and its scores (:func:`read_sweep`), where they
    apply to ``base``.

    An explicit ``sweep`` that cannot be used is refused (one-line :class:`~workbench.errors.UsageError`
    naming it and why, exit code 2).  One found by the implicit lookup (``$WORKBENCH_SWEEP``, or
    ``out/sweep/sweep.json``) that cannot be used is skipped with a one-line ``warn`` saying why
    (a missing ``out/sweep/sweep.json`` silently: no sweep has run).  Returns ``(path, scores)``:
    ``path`` the file found (``None`` if there is none), ``scores`` ``None`` where none apply.
    """
    path, origin = sweep_source(out, sweep)
    if origin == SWEEP_BESIDE_OUT and not path.exists():
        return None, None
    try:
        return path, read_sweep(path, base)
    except SweepUnusable as exc:
        if origin == SWEEP_GIVEN:
            raise UsageError(f"--sweep {str(path)!r} {exc}") from None
        if warn is not None:
            where = f"{SWEEP_ENV}={str(path)!r}" if origin == SWEEP_FROM_ENV else f"{str(path)!r} ({origin})"
            warn(f"the sweep {where} {exc}; its robustness scores are not used")
        return (path if path.exists() else None), None


def robustness_scores(out: str | Path, base: Scenario, sweep: str | Path | None = None,
                      warn: Callable[[str], None] | None = None) -> dict[str, float] | None:
    """``{reference: robustness score}`` of the sweep :func:`load_robustness` finds, where it applies to ``base``.

    ``None`` when there is no sweep result or the one found implicitly cannot be used (``warn``
    says why); an explicit ``sweep`` that cannot be used is a :class:`~workbench.errors.UsageError`.
    """
    found = load_robustness(out, base, sweep, warn)[1]
    return None if found is None else found.scores


def for_controller(robustness: Mapping[str, float] | None, controller: str) -> dict[str, float] | None:
    """A sweep's scores of the references under ``controller``, by reference name.

    A sweep names a reference under a variant other than ``nominal`` ``NAME@VARIANT``
    (:func:`workbench.sweep.run.under_controllers`).
    """
    if robustness is None:
        return None
    if controller == "nominal":
        return {k: v for k, v in robustness.items() if "@" not in k}
    tail = f"@{controller}"
    return {k[:-len(tail)]: v for k, v in robustness.items() if k.endswith(tail)}


def sweep_for_controller(sweep: RobustnessScores, controller: str) -> RobustnessScores:
    """``sweep``'s scores (every rule's, per family) of the references under ``controller``, by reference
    name (:func:`for_controller`)."""
    rules = {rule: for_controller(sc, controller) or {} for rule, sc in sweep.rules.items()}
    families = {rule: for_controller(sc, controller) or {} for rule, sc in sweep.families.items()}  # type: ignore[arg-type]
    return replace(sweep, scores=for_controller(sweep.scores, controller) or {}, rules=rules, families=families)


def with_robustness(records: list[dict[str, Any]], robustness: Mapping[str, float] | None) -> list[dict[str, Any]]:
    """``records`` (metrics JSON objects or CSV rows) each with :data:`ROBUSTNESS_KEY` of its reference added."""
    if robustness is None:
        return records
    return [{**r, ROBUSTNESS_KEY: sanitise(robustness.get(r.get("reference", "")))} for r in records]


@contextmanager
def staging_folder(out: Path) -> Iterator[Path]:
    """A hidden folder inside ``out`` to build the outputs in; always removed afterwards.

    Stale staging folders of runs that were killed are removed first.  While it exists, SIGTERM
    cleans up like Ctrl-C; on an error a folder ``out`` that this created (and that holds nothing
    else) is removed too.
    """
    created = not out.exists()
    staging: Path | None = None
    try:
        out.mkdir(parents=True, exist_ok=True)
        remove_stale_staging(out)
        staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
        (staging / OWNER_FILE).write_text(owner_record())
    except OSError as exc:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        _remove_if_made(out, created, staging)
        raise OutputError(f"--out {str(out)!r}: cannot make the output folder: {os_reason(exc)}") from None
    previous_term = _term_as_interrupt()
    try:
        yield staging
    except BaseException:
        _remove_if_made(out, created, staging)
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)


def _remove_if_made(out: Path, created: bool, staging: Path | None) -> None:
    if created and out.is_dir() and not any(p for p in out.iterdir() if p != staging):
        shutil.rmtree(out, ignore_errors=True)


def _start_time(pid: int) -> str | None:
    """The process's start time (clock ticks since boot, ``/proc/PID/stat``), or ``None`` where unknown."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def owner_record(pid: int | None = None) -> str:
    """``pid start-time host`` of this process (the start time tells a reused pid apart)."""
    pid = os.getpid() if pid is None else pid
    return f"{pid} {_start_time(pid) or '-'} {socket.gethostname()}\n"


def owner_alive(record: str) -> bool:
    """Whether the process an :data:`OWNER_FILE` names still runs (another host's: assumed so)."""
    parts = record.split()
    pid = int(parts[0])
    start = parts[1] if len(parts) > 1 and parts[1] != "-" else None
    if len(parts) > 2 and parts[2] != socket.gethostname():
        return True  # a folder shared between machines: not ours to judge
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        pass
    now = _start_time(pid)
    if start is not None and now is not None and now != start:
        return False  # the pid was reused
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def remove_stale_staging(out: Path) -> list[Path]:
    """Remove ``out/.compare-*`` staging folders whose owning process is gone; returns them."""
    removed = []
    for d in out.glob(STAGING_PREFIX + "*"):
        if d.is_symlink() or not d.is_dir():
            continue
        try:
            stale = not owner_alive((d / OWNER_FILE).read_text())
        except FileNotFoundError:
            try:
                stale = time.time() - d.stat().st_mtime > UNOWNED_STALE_S
            except OSError:
                continue
        except (OSError, ValueError, IndexError):  # unreadable or foreign: leave it
            continue
        if stale:
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def _term_as_interrupt() -> Any:
    """While comparing, SIGTERM cleans up like Ctrl-C; returns the handler to restore (or ``None``).

    A SIGTERM that whoever started us ignores stays ignored (and so it does in the episodes).
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None
    if signal.getsignal(signal.SIGTERM) is signal.SIG_IGN:
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def install(staging: Path, out: Path) -> None:
    """Replace the output set under ``out`` (:data:`OUTPUT_SET`) by the one built in ``staging``.

    The previous set goes aside into ``staging`` (index files first), then the new one moves in
    (index files last), each piece by one ``rename`` on the same file system, so that a reader
    sees the previous set, part of the new one or none, never pieces of both; pieces of the
    previous set that the new one lacks (``videos/`` from an earlier ``--video``) leave with it.
    On an error (or Ctrl-C) every move is undone.  One rename for the whole set would need our
    outputs to be links into a versioned folder, or ``out`` itself swapped (it may hold files
    that are not ours, ``reports/.gitkeep``, or be a shell's working folder).

    Temporary files are created private (0600); the outputs get the usual ``0666 & ~umask``.
    """
    try:
        mask = os.umask(0)
        os.umask(mask)
        for f in staging.rglob("*"):
            if f.is_file():
                f.chmod(0o666 & ~mask)
        aside = staging / ".previous"
        aside.mkdir()
        moved_aside: list[str] = []
        moved_in: list[str] = []
        try:
            for name in OUTPUT_SET:
                if os.path.lexists(out / name):
                    _replace(out / name, aside / name)
                    moved_aside.append(name)
            for name in reversed(OUTPUT_SET):
                if (staging / name).exists():
                    _replace(staging / name, out / name)
                    moved_in.append(name)
        except BaseException:
            for name in reversed(moved_in):
                _undo(out / name, staging / name)
            for name in reversed(moved_aside):
                _undo(aside / name, out / name)
            raise
    except OSError as exc:
        raise OutputError(f"--out {str(out)!r}: cannot install the outputs: {os_reason(exc)}") from None


def _undo(src: Path, dst: Path) -> None:
    try:
        _replace(src, dst)
    except OSError:  # nothing better to do than leave it where it is
        pass


def publish(staging: Path, out: Path, json_path: Path | None, json_text: str) -> None:
    """Install the set (:func:`install`) and write the ``--json`` copy, prepared beforehand, once it is in."""
    if json_path is None:
        install(staging, out)
        return
    try:
        with atomic_path(json_path) as tmp:
            tmp.write_text(json_text)
            install(staging, out)
    except OSError as exc:
        raise OutputError(f"--json {str(json_path)!r}: cannot write it: {os_reason(exc)}") from None
