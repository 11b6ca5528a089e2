"""The reference registry: a name, ``module:Class`` or ``path/to/file.py:Class`` to an instance.

Names come from the built-ins and the entry-point group ``workbench.references`` (where the
baselines register theirs, and any installed package can add its own).
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import inspect
import numbers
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


def allowed_text() -> str:
    """What ``--reference`` takes, in words: the registered names, ``module:Class`` or ``file.py:Class``."""
    return f"{', '.join(available())}, module:Class or file.py:Class"


def _classes_in(module: Any) -> str:
    names = sorted(n for n, v in vars(module).items() if inspect.isclass(v) and not n.startswith("_")
                   and getattr(v, "__module__", None) == module.__name__)
    return f"its classes are {', '.join(names)}" if names else "it defines no class"


def _load_file_class(spec: str) -> type:
    path_str, _, cls_name = spec.rpartition(":")
    path = Path(path_str)
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "does not exist"
        raise ReferenceProtocolError(f"reference file {path_str!r} {what} (in {spec!r}): allowed are "
                                     f"{allowed_text()}")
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
        raise ReferenceProtocolError(f"reference file {path_str!r} has no class {cls_name!r}: {_classes_in(module)}")
    return getattr(module, cls_name)


def _load_module_class(spec: str) -> type:
    mod_name, _, cls_name = spec.partition(":")
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        missing = isinstance(exc, ModuleNotFoundError) and exc.name is not None and \
            (mod_name == exc.name or mod_name.startswith(exc.name + "."))
        hint = f" (in {spec!r}): allowed are {allowed_text()}" if missing else ""
        raise ReferenceProtocolError(f"reference module {mod_name!r} cannot be imported: "
                                     f"{' '.join(str(exc).split())}{hint}") from None
    if not hasattr(module, cls_name):
        raise ReferenceProtocolError(f"reference module {mod_name!r} has no class {cls_name!r}: {_classes_in(module)}")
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
    close = difflib.get_close_matches(spec, available(), n=1, cutoff=0.6)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ReferenceProtocolError(f"unknown reference {spec!r}{hint}: allowed are {allowed_text()}")


def check_resolvable(spec: str) -> None:
    """Refuse, cheaply and before any work, a spec that cannot resolve: an unknown name, a missing
    reference file, a module that does not exist (:class:`ReferenceProtocolError`, the message
    :func:`resolve` gives).  Nothing is imported or executed; :func:`resolve` finds what is left
    (a missing class, a file that fails to import)."""
    if spec in BUILTINS or spec in {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)}:
        return
    if ":" not in spec:
        resolve(spec)  # raises: unknown name
    path_part = spec.rpartition(":")[0]
    if path_part.endswith(".py") or "/" in path_part or "\\" in path_part:
        if not Path(path_part).is_file():
            _load_file_class(spec)  # raises: no such file
        return
    mod_name = spec.partition(":")[0]
    try:
        found = importlib.util.find_spec(mod_name) is not None
    except (ImportError, ValueError):  # a parent package that does not exist, an empty name
        found = False
    if not found:
        _load_module_class(spec)  # raises: cannot be imported



def _check_options(spec: str, cls: type, options: dict[str, Any]) -> None:
    """Refuse, by name, an option the constructor does not take, or text where its default is a number."""
    try:
        params = inspect.signature(cls).parameters
    except (TypeError, ValueError):  # no signature to read: the constructor itself decides
        return
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return
    named = [n for n, p in params.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    for key, value in options.items():
        if key not in named:
            close = difflib.get_close_matches(key, named, n=1, cutoff=0.5)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ReferenceProtocolError(f"reference {spec!r} has no option {key!r}{hint}: its options are "
                                         f"{', '.join(named) if named else 'none'}")
        default = params[key].default
        if (isinstance(value, str) and isinstance(default, numbers.Real) and not isinstance(default, bool)):
            raise ReferenceProtocolError(f"reference {spec!r}: option {key} = {value!r} is not a number "
                                         f"(its default is {default!r})")


def make(spec: str | Any, **options: Any) -> Any:
    """Instantiate and check a reference from a spec string (or check an instance).

    Its options are checked against the constructor's signature (an unknown name, text for a
    number), and a ``ValueError``/``TypeError`` the constructor raises on them becomes a
    :class:`ReferenceProtocolError` naming the reference and its message (one line, exit 2).
    """
    if not isinstance(spec, str):
        check_protocol(spec, type(spec).__name__)
        return spec
    return instantiate(spec, resolve(spec), options)


def instantiate(spec: str, cls: Any, options: dict[str, Any] | None = None) -> Any:
    """:func:`make` of a class already resolved from ``spec`` (its file or module is not loaded again)."""
    options = dict(options or {})
    if not inspect.isclass(cls):
        raise ReferenceProtocolError(f"reference {spec!r} is not a class")
    _check_options(spec, cls, options)
    try:
        obj = cls(**options)
    except ReferenceProtocolError:
        raise
    except (TypeError, ValueError) as exc:
        shown = ", ".join(f"{k}={v!r}" for k, v in options.items()) or "no options"
        raise ReferenceProtocolError(f"reference {spec!r} refused its options ({shown}): "
                                     f"{' '.join(str(exc).split())}") from None
    check_protocol(obj, repr(spec))
    return obj


def reference_name(spec: str | Any) -> str:
    """A short display name for a reference spec."""
    if isinstance(spec, str):
        return spec.rpartition(":")[2] if ":" in spec else spec
    return getattr(spec, "name", type(spec).__name__)


