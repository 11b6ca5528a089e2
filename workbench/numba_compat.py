"""numba's private internals, read here only (a leaf: imports numba, nothing of ours).

The compiled controller skips numba's dispatcher on its hot path, its kernels drop reference
counting, and the warm-up asks whether the disk cache is warm: each needs something numba does
not document.  Each such access is one small function below, whose docstring names what it
relies on; where the installed numba lacks it, the function falls back to the public behaviour
(slower, or "not cached"), never to a wrong result.  :data:`RELIES_ON` lists every private name
and ``tests/test_numba_compat.py`` fails loudly, naming the numba version, when one is gone.
"""

from __future__ import annotations

from typing import Any

import numba

try:  # numba's typing of an argument as its dispatcher types it (not re-exported by numba's public API)
    from numba.core.typing.typeof import Purpose as _Purpose
    from numba.core.typing.typeof import typeof as _typeof
except ImportError:  # pragma: no cover - another numba: entry points are not looked up
    _Purpose = _typeof = None

try:  # the C function the dispatcher keys its compiled code by
    from numba._dispatcher import compute_fingerprint as _compute_fingerprint
except ImportError:  # pragma: no cover - another numba: every call goes through the dispatcher
    _compute_fingerprint = None

#: every private name of numba this module reads: module attributes (``module:attr``) and, after ``kernel.``,
#: attributes of a ``@njit(cache=True)`` dispatcher
RELIES_ON = (
    "numba.core.typing.typeof:Purpose.argument",
    "numba.core.typing.typeof:typeof",
    "numba._dispatcher:compute_fingerprint",
    "numba.core.options:DefaultOptions._nrt",
    "kernel.overloads",
    "kernel._cache._cache_file._load_index",
)


def argument_types(args: tuple) -> tuple | None:
    """numba's types of ``args`` as its dispatcher types call arguments (the signature it would compile
    or look up); ``None`` where this numba lacks ``numba.core.typing.typeof.typeof``/``Purpose.argument``."""
    if _typeof is None:
        return None
    return tuple(_typeof(a, _Purpose.argument) for a in args)


def fingerprints(*arrays: Any) -> tuple | None:
    """numba's fingerprint of each of ``arrays`` (its dispatcher's type key: equal for arrays of one dtype,
    dimension count and layout), or ``None`` where one has none (a value numba cannot type: ``ValueError``
    or ``NotImplementedError``) or this numba lacks ``numba._dispatcher.compute_fingerprint``."""
    if _compute_fingerprint is None:
        return None
    try:
        return tuple(_compute_fingerprint(a) for a in arrays)
    except (ValueError, NotImplementedError):
        return None


def entry_point(kernel: Any, args: tuple) -> Any:
    """``kernel``'s compiled function for exactly the types of ``args``, called without numba's dispatch.

    The dispatcher types each argument on every call, a cost that grows with the number of arguments
    (the controller kernel has 23); the entry point of one compiled signature only unboxes them, so it must be given
    arguments of that signature's types (callers key it by :func:`fingerprints`).  Compiles (or loads
    from the disk cache) that signature where it is not compiled yet.  Relies on
    :func:`argument_types` and on the dispatcher's ``overloads`` (signature -> compile result, whose
    ``entry_point`` is the compiled function); ``kernel`` itself where any of them is missing.
    """
    sig = argument_types(args)
    overloads = getattr(kernel, "overloads", None)
    if sig is None or overloads is None:
        return kernel
    cres = overloads.get(sig)
    if cres is None:
        kernel.compile(sig)
        cres = overloads.get(sig)
    fn = getattr(cres, "entry_point", None)
    return fn if callable(fn) else kernel


def no_refcount_options() -> dict[str, bool]:
    """``@njit`` keyword options that turn numba's reference counting (NRT) off: ``{"_nrt": False}``, the
    private but long-standing option ``numba.core.options.DefaultOptions._nrt``; ``{}`` where it is gone."""
    try:
        from numba.core.options import DefaultOptions
    except ImportError:  # pragma: no cover
        return {}
    return {"_nrt": False} if hasattr(DefaultOptions, "_nrt") else {}


def cached(kernel: Any) -> bool:
    """Whether numba's disk cache holds compiled code of ``kernel`` (a ``@njit(cache=True)`` dispatcher) for
    its current source: its cache index (``kernel._cache._cache_file._load_index()``, which numba empties when
    the source changed) is not empty.  ``False`` where that cannot be read (not such a dispatcher, another
    numba): taken for cold."""
    try:
        return bool(kernel._cache._cache_file._load_index())
    except Exception:
        return False


def version() -> str:
    """The installed numba's version (what a failure of :data:`RELIES_ON` names)."""
    return str(numba.__version__)


__all__ = ["RELIES_ON", "argument_types", "cached", "entry_point", "fingerprints", "no_refcount_options", "version"]
