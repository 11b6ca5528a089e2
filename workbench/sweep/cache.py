"""The sweep's episode cache: one JSON file per episode, keyed by everything the episode depends on.

:func:`episode_key` hashes (SHA-256) the plant (the MJCF's bytes), the scenario with its
perturbation (``Scenario.to_dict``: nominal perturbation keys left out, so a key added later at
its nominal value changes no hash), the reference (its spec, options, the class it resolved to,
the bytes of that class's source file and of every data file it reads when it is constructed
and reset on that scenario: a policy ``policy.zip``, a trajectory optimisation's cached ``.npz``)
and the workbench's version.  The seed is part of the scenario.  What the success rule
decides from the metrics (the fraction, the goals) is not in the key: changing it recomputes
nothing.

The files a reference reads are found, not declared: :class:`FileReads` records, through an
audit hook (``sys.addaudithook``, PEP 578), every file opened for reading while it is active,
less Python's own files (sources, byte code, extension modules, the interpreter's and the
installed packages' folders) and the system's (``/proc``, ``/etc``, ...).

:class:`ResultCache` stores each result as ``<dir>/<key[:2]>/<key>.json``, written atomically
as it arrives, so an interrupted sweep keeps every finished episode.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import sys
import sysconfig
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from workbench.io import atomic_write_text, dumps

#: bump when what a cached result holds, or how it is computed, changes incompatibly
CACHE_FORMAT = "workbench-sweep-cache-1"
#: suffixes of files that are code, not data (imports read them)
_CODE_SUFFIXES = (".py", ".pyc", ".pyo", ".so", ".pyd", ".pth", ".dylib", ".dll")
#: folders whose files are the system's, not a reference's data
_SYSTEM_DIRS = ("/proc", "/sys", "/dev", "/etc", "/usr", "/lib", "/lib64", "/bin", "/sbin", "/var/lib", "/run")

_digests: dict[tuple[str, int, int], str] = {}
_active: list[set[str]] = []
_hooked = False


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (remembered while its size and modification time stay the same)."""
    p = os.path.abspath(os.fspath(path))
    st = os.stat(p)
    memo = (p, st.st_size, st.st_mtime_ns)
    if memo not in _digests:
        h = hashlib.sha256()
        with open(p, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        _digests[memo] = h.hexdigest()
    return _digests[memo]


def model_digest(path: str | os.PathLike | None = None) -> str:
    """SHA-256 of the MJCF the episodes load (``default_model_path()`` unless ``path``)."""
    from workbench.paths import default_model_path

    return file_digest(path or default_model_path())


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


def episode_key(model: str, scenario: Mapping[str, Any], reference: Mapping[str, Any], version: str) -> str:
    """The cache key of one episode: SHA-256 of the plant, the scenario, the reference and the version."""
    payload = {"format": CACHE_FORMAT, "model": model, "scenario": dict(scenario), "reference": dict(reference),
               "workbench": version}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=repr).encode()).hexdigest()


class ResultCache:
    """Episode results on disk: ``<folder>/<key[:2]>/<key>.json`` (``enabled=False``: nothing read)."""

    def __init__(self, folder: str | os.PathLike, enabled: bool = True) -> None:
        self.folder = Path(folder)
        self.enabled = enabled

    def path(self, key: str) -> Path:
        return self.folder / key[:2] / f"{key}.json"

    def get(self, key: str) -> dict[str, Any] | None:
        """The cached record of ``key``, or ``None`` (not there, disabled, unreadable or not this key's)."""
        if not self.enabled:
            return None
        try:
            record = json.loads(self.path(key).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(record, dict) or record.get("format") != CACHE_FORMAT or record.get("key") != key:
            return None
        return record

    def put(self, key: str, record: Mapping[str, Any]) -> None:
        """Write ``record`` under ``key`` atomically (a reader sees the whole file or none)."""
        atomic_write_text(self.path(key), dumps({**record, "format": CACHE_FORMAT, "key": key}))

    def __iter__(self) -> Iterator[Path]:
        return iter(sorted(self.folder.glob("??/*.json")))
