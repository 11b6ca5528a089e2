"""The references of a comparison: resolved once in the parent, their declared roles read.

A reference declares its roles through optional attributes of its class (see
:mod:`workbench.references.protocol`): ``is_optimum`` (its peak is the optimum of the
optimality gap) and ``training_curve`` (the CSV of its training).  Nothing here guesses a
role from a reference's name.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from workbench.paths import PROJECT_ROOT
from workbench.results.compare import ReferenceInfo, TrainingCurve


def shown_path(path: str | os.PathLike) -> str:
    """``path`` relative to the project root where it lies inside it (as the report shows it)."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(PROJECT_ROOT))
    except ValueError:
        return str(p)


def read_training_curve(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The :data:`~workbench.references.protocol.TRAINING_CURVE_COLUMNS` of a training-curve CSV, as floats."""
    from workbench.references.protocol import TRAINING_CURVE_COLUMNS

    path = Path(path)
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    missing = [c for c in TRAINING_CURVE_COLUMNS if rows and c not in rows[0]]
    if not rows or missing:
        raise ValueError(f"{path.name}: {'no rows' if not rows else 'missing columns ' + ', '.join(missing)}")
    return {c: np.array([float(r[c]) for r in rows]) for c in TRAINING_CURVE_COLUMNS}


def capture_training_curve(path: str | os.PathLike) -> TrainingCurve:
    """Read a declared training curve and the ``metadata.json`` beside it; failures are recorded."""
    path = Path(path)
    source = shown_path(path)
    try:
        columns = read_training_curve(path)
    except FileNotFoundError:
        return TrainingCurve(source, missing=True)
    except (OSError, ValueError) as exc:
        return TrainingCurve(source, error=str(exc))
    meta, meta_error = None, None
    meta_path = path.with_name("metadata.json")
    if meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            meta_error = f"{meta_path.name}: unreadable"
    return TrainingCurve(source, columns, metadata=meta, metadata_error=meta_error)


def declared_training_curve(cls: Any) -> Path | None:
    """The ``training_curve`` a reference class declares: a path, or a no-argument callable giving one."""
    value = getattr(cls, "training_curve", None)
    if callable(value):
        value = value()
    return None if value is None else Path(value)


def _training_curve_of(cls: Any) -> TrainingCurve | None:
    try:
        path = declared_training_curve(cls)
    except Exception as exc:  # a broken declaration is shown on the curve's page, not fatal
        return TrainingCurve(f"{getattr(cls, '__name__', cls)}.training_curve", error=" ".join(str(exc).split()))
    return capture_training_curve(path) if path is not None else None


def _entry_targets() -> dict[str, str]:
    from workbench.references.registry import ENTRY_POINT_GROUP

    return {ep.name: ep.value for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def resolve_references(specs: Sequence[str]) -> list[ReferenceInfo]:
    """Load every reference class (in this process, so the children inherit the imports).

    A reference that cannot be loaded is kept with its ``error``; it is marked, not fatal.
    """
    from workbench import references as refmod

    targets: dict[str, str] | None = None
    infos: list[ReferenceInfo] = []
    used: dict[str, int] = {}
    for spec in specs:
        base = refmod.reference_name(spec)
        used[base] = used.get(base, 0) + 1
        name = base if used[base] == 1 else f"{base}-{used[base]}"
        info = ReferenceInfo(name=name, spec=spec)
        try:
            cls = refmod.resolve(spec)
            info.target = (spec if spec.rpartition(":")[0].endswith(".py")
                           else f"{cls.__module__}:{getattr(cls, '__qualname__', cls)}")
            rate = getattr(cls, "rate_hz", None)
            info.rate_hz = float(rate) if isinstance(rate, (int, float)) and not isinstance(rate, bool) else None
            info.is_optimum = getattr(cls, "is_optimum", False) is True
            info.training_curve = _training_curve_of(cls)
            label = getattr(cls, "label", "")
            info.label = " ".join(label.split()) if isinstance(label, str) else ""
        except Exception as exc:  # unknown name, missing module, broken file: marked, not fatal
            info.error = " ".join(str(exc).split()) or type(exc).__name__
            if targets is None:
                targets = _entry_targets()
            info.target = targets.get(spec, "")
        infos.append(info)
    return infos
