"""The sweep's episode cache: one JSON file per episode, keyed by everything the episode depends on.

:func:`episode_key` hashes (SHA-256) the plant (the MJCF's bytes), the scenario with its
perturbation (``Scenario.to_dict``: nominal perturbation keys left out, so a key added later at
its nominal value changes no hash), the reference and the workbench's code.  The seed is part
of the scenario.  The reference's part is its spec, options, the class it resolved to, and the
bytes of

* its class's source file and of every module *of the user's* it imports (:func:`module_closure`
  of its module, and every module imported while it was constructed and reset; a module of the
  workbench, of the standard library or of an installed package is not the user's);
* every data file it reads when it is constructed and reset on that scenario (a policy
  ``policy.zip``, a trajectory optimisation's cached ``.npz``): :class:`FileReads`;
* where its file lies outside the workbench and the installed packages, every file under that
  file's folder (:func:`folder_digest`: what it imports or reads there that the two above cannot
  see, a helper imported inside a function, a file read in ``__call__``), less ``__pycache__``,
  ``.git``, hidden files and folders and the sweep's own output and cache folders, bounded
  (:data:`FOLDER_MAX_FILES`, :data:`FOLDER_CONTENT_BYTES`).

The workbench's part is its version and :func:`code_digest`, a digest of the installed
``workbench/`` and ``baselines/`` packages' files (computed once per run from their bytes,
remembered while a file's size and modification time stay the same).  What the success rule
decides from the metrics (the fraction, the goals) is not in the key: changing it recomputes
nothing.

The files a reference reads are found, not declared: :class:`FileReads` records, through an
audit hook (``sys.addaudithook``, PEP 578), every file opened for reading while it is active,
less Python's own files (sources, byte code, extension modules, the interpreter's and the
installed packages' folders) and the system's (``/proc``, ``/etc``, ...).

:class:`ResultCache` stores each result as ``<dir>/<key[:2]>/<key>.json``, written atomically
as it arrives, so an interrupted sweep keeps every finished episode.  A record that cannot be
read, or does not hold what a result holds (:func:`record_problem`), is taken for missing, with
a one-line warning naming its file: the episode runs again and its record is replaced.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import os
import sys
import sysconfig
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from types import FunctionType, ModuleType
from typing import Any

from workbench.io import atomic_write_text, dumps, file_digest

#: bump when what a cached result holds, or how it is computed, changes incompatibly
CACHE_FORMAT = "workbench-sweep-cache-2"
#: suffixes of files that are code, not data (imports read them)
_CODE_SUFFIXES = (".py", ".pyc", ".pyo", ".so", ".pyd", ".pth", ".dylib", ".dll")
#: folders whose files are the system's, not a reference's data
_SYSTEM_DIRS = ("/proc", "/sys", "/dev", "/etc", "/usr", "/lib", "/lib64", "/bin", "/sbin", "/var/lib", "/run")

#: a folder hashed for a reference: at most this many files (sorted, walked top-down) ...
FOLDER_MAX_FILES = 2000
#: ... of which this many bytes by their contents, the rest by their size and modification time
FOLDER_CONTENT_BYTES = 64 << 20
#: folder names never hashed (with every hidden one)
_SKIPPED_DIRS = ("__pycache__", "node_modules")

_active: list[set[str]] = []
_hooked = False


def _audit(event: str, args: tuple[Any, ...]) -> None:
    """The audit hook: ``open`` of a file for reading, while a :class:`FileReads` is active."""
    if event != "open" or not _active:
        return
    try:
        path, mode, flags = args
        if isinstance(path, int):
            return
        if mode is None:
            if flags is not None and flags & os.O_ACCMODE != os.O_RDONLY:
                return
        elif any(c in mode for c in "wax+"):
            return
        name = os.fsdecode(os.fspath(path))
    except Exception:  # an audit hook must never raise into the code it watches
        return
    for reads in _active:
        reads.add(name)


@functools.lru_cache(maxsize=1)
def _library_dirs() -> tuple[str, ...]:
    dirs = {sys.prefix, sys.base_prefix, sys.exec_prefix}
    for key in ("stdlib", "platstdlib", "purelib", "platlib"):
        try:
            dirs.add(sysconfig.get_paths()[key])
        except KeyError:
            pass
    home = Path.home()
    dirs.update(str(home / d) for d in (".cache", ".config", ".local", ".matplotlib"))
    return tuple(os.path.abspath(d) for d in dirs if d)


def is_data_file(path: str) -> bool:
    """Whether ``path`` is a data file a reference could depend on (not code, not the system's or a library's)."""
    p = os.path.abspath(path)
    parts = p.split(os.sep)
    if (p.endswith(_CODE_SUFFIXES) or "__pycache__" in parts or not os.path.isfile(p)
            or any(d.endswith((".egg-info", ".dist-info")) for d in parts)):  # package metadata: how names resolve
        return False
    return not any(p == d or p.startswith(d.rstrip(os.sep) + os.sep) for d in _SYSTEM_DIRS + _library_dirs())


class FileReads:
    """The data files opened for reading while this is active (``with FileReads() as reads``)."""

    def __init__(self) -> None:
        self._opened: set[str] = set()

    def __enter__(self) -> FileReads:
        global _hooked
        if not _hooked:  # once per process (a hook cannot be removed; it is idle outside this context)
            sys.addaudithook(_audit)
            _hooked = True
        _active.append(self._opened)
        return self

    def __exit__(self, *exc: Any) -> None:
        _active.remove(self._opened)

    @property
    def files(self) -> list[str]:
        """The data files read (absolute paths, sorted): :func:`is_data_file` of each file opened."""
        return sorted({os.path.abspath(p) for p in self._opened if is_data_file(p)})


def digests(files: list[str]) -> list[str]:
    """The SHA-256 of each file, sorted (where they lie does not matter, only what they hold)."""
    out = []
    for f in files:
        try:
            out.append(file_digest(f))
        except OSError:  # gone since it was read: nothing to depend on
            continue
    return sorted(set(out))


def source_digest(cls: Any) -> str:
    """SHA-256 of the source file of a reference's class (``""`` where there is none)."""
    try:
        path = inspect.getsourcefile(cls)
    except (TypeError, OSError):
        return ""
    try:
        return file_digest(path) if path else ""
    except OSError:
        return ""


# ---------------------------------------------------------------------------------------- code
@functools.lru_cache(maxsize=1)
def workbench_roots() -> tuple[str, ...]:
    """The folders of the workbench's own packages (``workbench/``, ``baselines/``): :func:`code_digest`'s."""
    import importlib.util

    import workbench

    roots = [os.path.dirname(os.path.abspath(workbench.__file__))]
    # found, not imported: the workbench never imports the references' package (it may be absent)
    spec = importlib.util.find_spec("baselines")
    if spec is not None and spec.origin:
        roots.append(os.path.dirname(os.path.abspath(spec.origin)))
    return tuple(roots)


def _under(path: str, folders: Iterable[str]) -> bool:
    return any(path == d or path.startswith(d.rstrip(os.sep) + os.sep) for d in folders)


def _walk(folder: str, exclude: Iterable[str] = ()) -> Iterator[str]:
    """Every file under ``folder``, sorted, top-down; hidden ones, ``__pycache__`` and ``exclude`` left out."""
    skip = {os.path.abspath(e) for e in exclude}
    for here, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d not in _SKIPPED_DIRS
                         and os.path.join(here, d) not in skip)
        for name in sorted(files):
            if not name.startswith(".") and not name.endswith((".pyc", ".pyo")):
                yield os.path.join(here, name)


def code_digest(roots: Iterable[str] | None = None) -> str:
    """SHA-256 over the files of the workbench's packages (:func:`workbench_roots`): their names and bytes.

    Cheap once their digests are remembered: a file is read again only when its size or
    modification time changes.
    """
    h = hashlib.sha256()
    for root in (workbench_roots() if roots is None else tuple(roots)):
        for path in _walk(root):
            try:
                digest = file_digest(path)
            except OSError:  # gone while walking: nothing to depend on
                continue
            h.update(f"{os.path.relpath(path, os.path.dirname(root))}\0{digest}\n".encode())
    return h.hexdigest()


def is_user_file(path: str | None) -> bool:
    """Whether ``path`` is a file of the user's: not the workbench's, a library's or the system's."""
    if not path:
        return False
    p = os.path.abspath(path)
    if not os.path.isfile(p) or "__pycache__" in p.split(os.sep):
        return False
    return not _under(p, _SYSTEM_DIRS + _library_dirs() + workbench_roots())


def _module_file(module: Any) -> str | None:
    f = getattr(module, "__file__", None)
    return os.path.abspath(f) if isinstance(f, str) else None


def module_closure(root: ModuleType) -> set[str]:
    """The files of the user's modules reachable from ``root``'s namespace (``import x``, ``from x import f``),
    transitively, ``root``'s own among them where it is the user's."""
    files: set[str] = set()
    seen: set[int] = set()
    stack = [root]
    while stack:
        module = stack.pop()
        if id(module) in seen:
            continue
        seen.add(id(module))
        path = _module_file(module)
        if not is_user_file(path):
            continue
        files.add(path)  # type: ignore[arg-type]
        try:
            values = list(vars(module).values())
        except TypeError:
            continue
        for value in values:
            if isinstance(value, ModuleType):
                stack.append(value)
            elif isinstance(value, (type, FunctionType)):
                other = sys.modules.get(getattr(value, "__module__", None) or "")
                if other is not None:
                    stack.append(other)
    return files


def user_module_files(names: Iterable[str]) -> set[str]:
    """The files of the user's modules among the modules ``names`` (``sys.modules`` keys)."""
    out = set()
    for name in names:
        path = _module_file(sys.modules.get(name))
        if is_user_file(path):
            out.add(path)  # type: ignore[arg-type]
    return out


def folder_digest(folder: str | os.PathLike, exclude: Iterable[str | os.PathLike] = (),
                  max_files: int = FOLDER_MAX_FILES, content_bytes: int = FOLDER_CONTENT_BYTES) -> tuple[str, bool]:
    """SHA-256 over the files under ``folder`` (:func:`_walk`): names and bytes; and whether it was cut short.

    The first ``content_bytes`` are hashed by content, files past them by size and modification
    time (a change still shows, a touch too); past ``max_files`` files the rest is not seen
    (then ``True``: the caller warns).
    """
    h = hashlib.sha256()
    used = 0
    folder = os.path.abspath(os.fspath(folder))
    for count, path in enumerate(_walk(folder, [os.fspath(e) for e in exclude])):
        if count >= max_files:
            return h.hexdigest(), True
        try:
            st = os.stat(path)
            if used + st.st_size <= content_bytes:
                what = file_digest(path)
                used += st.st_size
            else:
                what = f"size {st.st_size} mtime {st.st_mtime_ns}"
        except OSError:
            continue
        h.update(f"{os.path.relpath(path, folder)}\0{what}\n".encode())
    return h.hexdigest(), False


def episode_key(model: str, scenario: Mapping[str, Any], reference: Mapping[str, Any], version: str,
                code: str = "") -> str:
    """The cache key of one episode: SHA-256 of the plant, the scenario, the reference, the workbench's
    version and its code (:func:`code_digest`)."""
    payload = {"format": CACHE_FORMAT, "model": model, "scenario": dict(scenario), "reference": dict(reference),
               "workbench": version, "code": code}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=repr).encode()).hexdigest()


# ---------------------------------------------------------------------------------------- records
_NUMBERS = ("peak_q2_rad", "q2_at_end_rad", "energy_gain_J", "wall_s", "real_time_factor")
_TEXTS = ("reference", "status", "reason")
_GROUPS = ("task1", "thrust", "limits")


def _is_number(value: Any) -> bool:
    """A JSON number of the metrics (``null`` is how NaN is written); not a bool, not text."""
    return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))


def metrics_problem(metrics: Any) -> str | None:
    """What is wrong with an episode's metrics (``EpisodeMetrics.to_dict``) as read back, or ``None``."""
    if not isinstance(metrics, dict):
        return "no metrics" if metrics is None else f"metrics is {type(metrics).__name__}, expected an object"
    for key in _TEXTS:
        if not isinstance(metrics.get(key), str):
            return f"metrics.{key} is {metrics.get(key)!r}, expected text"
    for key in _NUMBERS:
        if key not in metrics or not _is_number(metrics[key]):
            return f"metrics.{key} is {metrics.get(key)!r}, expected a number"
    for group in _GROUPS:
        values = metrics.get(group)
        if not isinstance(values, dict):
            return f"metrics.{group} is {values!r}, expected an object"
        for k, v in values.items():
            if not _is_number(v):
                return f"metrics.{group}.{k} is {v!r}, expected a number"
    if not isinstance(metrics.get("scenario"), dict):
        return "metrics.scenario is not an object"
    from workbench.analysis.metrics import EpisodeMetrics

    try:
        EpisodeMetrics.from_dict(metrics)
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        return " ".join(str(exc).split()) or type(exc).__name__
    return None


def record_problem(record: Any, key: str) -> str | None:
    """What is wrong with a cache record read back for ``key`` (``None``: it is a result of that key)."""
    if not isinstance(record, dict):
        return f"a JSON {type(record).__name__}, expected an object"
    if record.get("format") != CACHE_FORMAT:
        return f"format {record.get('format')!r}, expected {CACHE_FORMAT!r}"
    if record.get("key") != key:
        return "it holds another key"
    return metrics_problem(record.get("metrics"))


class ResultCache:
    """Episode results on disk: ``<folder>/<key[:2]>/<key>.json`` (``enabled=False``: nothing read).

    ``warn``: where a record taken for missing (unreadable, malformed) and a failed write are told,
    one line each (default: nowhere).
    """

    def __init__(self, folder: str | os.PathLike, enabled: bool = True,
                 warn: Callable[[str], None] | None = None) -> None:
        self.folder = Path(folder)
        self.enabled = enabled
        self.warn = warn or (lambda text: None)
        self._write_failed = False

    def path(self, key: str) -> Path:
        return self.folder / key[:2] / f"{key}.json"

    def get(self, key: str) -> dict[str, Any] | None:
        """The cached record of ``key``, or ``None`` (not there, disabled, or malformed: then a warning)."""
        if not self.enabled:
            return None
        path = self.path(key)
        try:
            text = path.read_text()
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as exc:
            self.warn(f"cache record {path} cannot be read ({getattr(exc, 'strerror', None) or exc}): "
                      "its episode runs again")
            return None
        try:
            record = json.loads(text)
        except ValueError:
            self.warn(f"cache record {path} is not valid JSON: its episode runs again and the record is replaced")
            return None
        problem = record_problem(record, key)
        if problem is not None:
            self.warn(f"cache record {path} is malformed ({problem}): its episode runs again and the record is "
                      "replaced")
            return None
        return record

    def put(self, key: str, record: Mapping[str, Any]) -> bool:
        """Write ``record`` under ``key`` atomically (a reader sees the whole file or none); whether it was.

        A write that fails (a full disk, a folder made read-only during the run) is told once; the
        sweep goes on, its results then not kept for the next run.
        """
        try:
            atomic_write_text(self.path(key), dumps({**record, "format": CACHE_FORMAT, "key": key}))
        except OSError as exc:
            if not self._write_failed:
                self._write_failed = True
                self.warn(f"cannot write the cache {self.folder} ({exc.strerror or exc}): the results of this run "
                          "are not kept for the next")
            return False
        return True

    def __iter__(self) -> Iterator[Path]:
        return iter(sorted(self.folder.glob("??/*.json")))
