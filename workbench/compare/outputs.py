"""A comparison's outputs, all of them or none: staged in a hidden folder, then moved into place.

Under ``out``: ``report.pdf``, ``metrics.json`` (one ``EpisodeMetrics.to_dict`` per episode,
NaN written as ``null``), ``metrics.csv`` (the same, ``EpisodeMetrics.flat``), ``traces/*.npz``
and, with ``video``, ``videos/*.mp4``.  An error or Ctrl-C (or SIGTERM) leaves the previous
outputs untouched and no partial file behind.
"""

from __future__ import annotations

import csv
import io
import math
import os
import shutil
import signal
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from workbench.analysis.metrics import EpisodeMetrics

OUTPUT_FILES = ("report.pdf", "metrics.json", "metrics.csv")
OUTPUT_DIRS = ("traces", "videos")
#: the staging folder's scratch space (the children's result files, the frames), never installed
WORK_DIR = ".work"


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


def metrics_csv(metrics: Iterable[EpisodeMetrics]) -> str:
    """One :meth:`EpisodeMetrics.flat` row per episode (``task1.y_e_max_mm`` ...); NaN as an empty cell."""
    rows = [sanitise(m.flat()) for m in metrics]
    keys: list[str] = []
    for r in rows:
        keys.extend(k for k in r if k not in keys)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    return buf.getvalue()


@contextmanager
def staging_folder(out: Path) -> Iterator[Path]:
    """A hidden folder inside ``out`` to build the outputs in; always removed afterwards.

    While it exists, SIGTERM cleans up like Ctrl-C; on an error a folder ``out`` that this
    created (and that holds nothing else) is removed too.
    """
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".compare-", dir=out))
    previous_term = _term_as_interrupt()
    try:
        yield staging
    except BaseException:
        if created and out.exists() and not any(p for p in out.iterdir() if p != staging):
            shutil.rmtree(out, ignore_errors=True)
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)


def _term_as_interrupt() -> Any:
    """While comparing, SIGTERM cleans up like Ctrl-C; returns the handler to restore (or ``None``)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def install(staging: Path, out: Path) -> None:
    """Move the finished outputs from ``staging`` into ``out`` (folders first, the PDF last).

    Temporary files are created private (0600); the outputs get the usual ``0666 & ~umask``.
    """
    mask = os.umask(0)
    os.umask(mask)
    for f in staging.rglob("*"):
        if f.is_file():
            f.chmod(0o666 & ~mask)
    for name in OUTPUT_DIRS:
        src = staging / name
        if not src.exists():
            continue
        dst = out / name
        if dst.exists():
            old = staging / f".old-{name}"
            os.replace(dst, old)
        os.replace(src, dst)
    for name in ("metrics.csv", "metrics.json", "report.pdf"):
        os.replace(staging / name, out / name)
