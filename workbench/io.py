"""Files: atomic output (results and reports are never left half-written), JSON- and CSV-safe values, digests."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import UsageError


def usual_permissions(path: str | Path) -> None:
    """Give ``path`` the permissions a new file gets (``0666 & ~umask``; ``mkstemp`` makes 0600)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def write_synced(fd: int, data: bytes) -> None:
    """Write all of ``data`` to ``fd`` (a short write continues) and flush it to the disk."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
    os.fsync(fd)


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    usual_permissions(tmp)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def _default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def dumps(obj: Any) -> str:
    return json.dumps(obj, indent=2, default=_default, allow_nan=True) + "\n"


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, dumps(obj))


# ---------------------------------------------------------------------- JSON- and CSV-safe values
def sanitise(obj: Any) -> Any:
    """JSON-safe copy: NaN and infinities become ``None``, numpy scalars Python numbers."""
    if isinstance(obj, dict):
        return {k: sanitise(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [sanitise(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return sanitise(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def csv_table(rows: Iterable[Mapping[str, Any]], first: Iterable[str] = ()) -> str:
    """``rows`` (sanitised dicts) as CSV: the columns ``first``, then every other key in order of appearance;
    ``None`` (a NaN, a missing key) as an empty cell."""
    rows = list(rows)
    keys: list[str] = list(first)
    for r in rows:
        keys.extend(k for k in r if k not in keys)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    return buf.getvalue()


# ---------------------------------------------------------------------- digests of files
_digests: dict[tuple[str, int, int], str] = {}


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


# ---------------------------------------------------------------------- checking outputs up front
def _writable_dir(d: Path) -> bool:
    """Whether a file can be made in ``d``: tried, not guessed (``os.access`` says yes to root, even on /proc)."""
    if not os.access(d, os.W_OK | os.X_OK):
        return False
    try:
        fd, probe = tempfile.mkstemp(prefix=".probe.", suffix=".tmp", dir=d)
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


def check_output_file(path: str | Path | None, option: str) -> Path | None:
    """Refuse, before any work, an output file the run could not write (one line, exit 2).

    ``path`` must not be empty, not be an existing folder, and its folder must exist and be
    writable; an existing file is replaced (atomically) only at the end.  ``None`` passes.
    """
    if path is None:
        return None
    text = str(path)
    if not text.strip():
        raise UsageError(f"{option} '': expected a file path")
    p = Path(text)
    if p.is_dir():
        raise UsageError(f"{option} {text!r} is a folder: expected a file path")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{option} {text!r}: folder {str(parent)!r} does not exist")
    if not _writable_dir(parent) or (p.exists() and not os.access(p, os.W_OK)):
        raise UsageError(f"{option} {text!r}: not writable")
    return p


def check_output_dir(path: str | Path, option: str) -> Path:
    """Refuse, before any work, an output folder the run could not write (one line, exit 2).

    The folder may be missing (it is created, with its parents, when the outputs are
    installed) but not be a file, and the nearest existing folder above it must be writable.
    """
    text = str(path)
    if not text.strip():
        raise UsageError(f"{option} '': expected a folder path")
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {text!r} is a file: expected a folder")
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise UsageError(f"{option} {text!r}: {str(probe)!r} is a file, so the folder cannot be made")
    if not _writable_dir(probe):
        raise UsageError(f"{option} {text!r}: {str(probe)!r} is not writable")
    return p
