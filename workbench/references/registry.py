"""The reference registry: a name, ``module:Class`` or ``path/to/file.py:Class`` to an instance.

Names come from the built-ins and the entry-point group ``workbench.references`` (where the
baselines register theirs, and any installed package can add its own).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from workbench.errors import ReferenceProtocolError
from workbench.references.builtins import Hold, Sine
from workbench.references.protocol import check_protocol

ENTRY_POINT_GROUP = "workbench.references"
BUILTINS: dict[str, type] = {"hold": Hold, "sine": Sine}


# ---------------------------------------------------------------------- registry
def available() -> list[str]:
    """Names a user can pass: the built-ins and the ``workbench.references`` entry points."""
    names = set(BUILTINS)
    names.update(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))
    return sorted(names)


def _load_file_class(spec: str) -> type:
    path_str, _, cls_name = spec.rpartition(":")
    path = Path(path_str)
    if not path.is_file():
        raise ReferenceProtocolError(f"reference file {path_str!r} does not exist")
    mod_name = f"workbench_user_{path.stem}_{abs(hash(str(path.resolve())))}"
    module_spec = importlib.util.spec_from_file_location(mod_name, path)
    if module_spec is None or module_spec.loader is None:
        raise ReferenceProtocolError(f"reference file {path_str!r} cannot be imported")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[mod_name] = module
    try:
        module_spec.loader.exec_module(module)
    except Exception as exc:  # a student's file may fail in any way; say which
        raise ReferenceProtocolError(f"reference file {path_str!r} failed to import: {exc!r}") from None
    if not hasattr(module, cls_name):
        raise ReferenceProtocolError(f"reference file {path_str!r} has no class {cls_name!r}")
    return getattr(module, cls_name)


def _load_module_class(spec: str) -> type:
    mod_name, _, cls_name = spec.partition(":")
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ReferenceProtocolError(f"reference module {mod_name!r} cannot be imported: {exc}") from None
    if not hasattr(module, cls_name):
        raise ReferenceProtocolError(f"reference module {mod_name!r} has no class {cls_name!r}")
    return getattr(module, cls_name)


def resolve(spec: str) -> type:
    """The class behind a name, ``module:Class`` or ``file.py:Class``."""
    if spec in BUILTINS:
        return BUILTINS[spec]
    eps = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    if spec in eps:
        try:
            return eps[spec].load()
        except (ImportError, AttributeError) as exc:
            raise ReferenceProtocolError(f"reference {spec!r} ({eps[spec].value}) cannot be loaded: {exc}") from None
    if ":" in spec:
        path_part = spec.rpartition(":")[0]
        if path_part.endswith(".py") or "/" in path_part or "\\" in path_part:
            return _load_file_class(spec)
        return _load_module_class(spec)
    raise ReferenceProtocolError(
        f"unknown reference {spec!r}: allowed are {', '.join(available())}, module:Class or file.py:Class")



def make(spec: str | Any, **options: Any) -> Any:
    """Instantiate and check a reference from a spec string (or check an instance)."""
    if not isinstance(spec, str):
        check_protocol(spec, type(spec).__name__)
        return spec
    cls = resolve(spec)
    if not inspect.isclass(cls):
        raise ReferenceProtocolError(f"reference {spec!r} is not a class")
    try:
        obj = cls(**options)
    except TypeError as exc:
        raise ReferenceProtocolError(f"reference {spec!r} cannot be built with options {options}: {exc}") from None
    check_protocol(obj, repr(spec))
    return obj


def reference_name(spec: str | Any) -> str:
    """A short display name for a reference spec."""
    if isinstance(spec, str):
        return spec.rpartition(":")[2] if ":" in spec else spec
    return getattr(spec, "name", type(spec).__name__)


