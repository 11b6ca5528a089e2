"""numba's private internals (:mod:`workbench.numba_compat`): still there in the installed numba, and each
function doing on a tiny kernel what the compiled controller and the warm-up rely on."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest
from numba import njit

from workbench import numba_compat as nc

ROOT = Path(__file__).resolve().parent.parent


@njit(cache=False)
def _add(a, b):  # noqa: ANN001, ANN202 - a numba kernel
    return a[0] + b[0]


@njit(cache=True)
def _cacheable(x):  # noqa: ANN001, ANN202 - never called here: nothing is written to the cache
    return x + 1


def _lacks(what: str) -> str:
    return (f"numba {numba.__version__} lacks {what}, which workbench/numba_compat.py relies on: adapt that "
            "module (its fallback is slower or takes the cache for cold, but the rest of the code must not "
            "read numba's internals)")


@pytest.mark.parametrize("name", [n for n in nc.RELIES_ON if not n.startswith("kernel.")])
def test_the_installed_numba_has_each_private_name_the_module_relies_on(name: str) -> None:
    module, attrs = name.split(":")
    try:
        obj = importlib.import_module(module)
    except ImportError as exc:
        raise AssertionError(_lacks(f"the module {module} ({exc})")) from None
    for part in attrs.split("."):
        assert hasattr(obj, part), _lacks(f"{module}:{attrs} (no attribute {part!r})")
        obj = getattr(obj, part)


def test_a_cached_dispatcher_has_the_attributes_the_module_relies_on() -> None:
    """``kernel.overloads`` and ``kernel._cache._cache_file._load_index`` (read without compiling)."""
    for name in (n for n in nc.RELIES_ON if n.startswith("kernel.")):
        obj = _cacheable
        for part in name.split(".")[1:]:
            assert hasattr(obj, part), _lacks(f"the dispatcher attribute {name} (no attribute {part!r})")
            obj = getattr(obj, part)
    assert nc.no_refcount_options() == {"_nrt": False}, _lacks("numba.core.options.DefaultOptions._nrt")
    assert nc.version() == numba.__version__


def test_argument_types_are_the_signature_numba_compiles_for_a_call() -> None:
    a, b = np.arange(3.0), np.arange(4, dtype=np.int64)
    _add(a, b)
    assert nc.argument_types((a, b)) in _add.signatures, (nc.argument_types((a, b)), _add.signatures)
    assert nc.argument_types((a[::2], b)) not in _add.signatures  # another layout: another signature


def test_fingerprints_tell_array_types_apart_and_give_none_for_what_numba_cannot_type() -> None:
    a, b = np.zeros(3), np.ones(7)
    assert nc.fingerprints(a, b) == nc.fingerprints(b, a)  # one dtype, dimension count and layout
    assert nc.fingerprints(a) != nc.fingerprints(a.astype(np.float32))
    assert nc.fingerprints(a) != nc.fingerprints(np.zeros((3, 1)))
    assert nc.fingerprints(a, "text") is None  # numba cannot type it: no key, the dispatcher decides
    assert nc.fingerprints(np.array([object()])) is None


def test_entry_point_is_the_compiled_function_of_those_types() -> None:
    a, b = np.arange(3.0) + 1.5, np.arange(3.0)
    fn = nc.entry_point(_add, (a, b))
    assert fn is not _add and callable(fn)
    assert fn(a, b) == _add(a, b) == 1.5
    ints = np.arange(2, dtype=np.int64)  # a signature not compiled yet: compiled on the way
    assert nc.entry_point(_add, (ints, ints))(ints + 3, ints) == 3
    assert nc.entry_point(len, (a,)) is len  # not a dispatcher: itself


_CACHED = """
import json, sys
sys.path.insert(0, {folder!r})
from workbench.numba_compat import cached
import tiny
before = cached(tiny.kernel)
tiny.kernel(2.0)
print(json.dumps([before, cached(tiny.kernel), cached(tiny.uncached), cached(object())]))
"""


def test_cached_is_false_before_a_cache_exists_and_true_after_a_cached_compile(tmp_path: Path) -> None:
    """In fresh interpreters with an empty ``NUMBA_CACHE_DIR``: cold, compiled into the cache, then warm."""
    folder = tmp_path / "mod"
    folder.mkdir()
    (folder / "tiny.py").write_text(textwrap.dedent("""
        from numba import njit

        @njit(cache=True)
        def kernel(x):
            return 2.0 * x

        @njit
        def uncached(x):
            return x
    """))
    env = os.environ | {"NUMBA_CACHE_DIR": str(tmp_path / "numba"),
                        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    code = _CACHED.format(folder=str(folder))
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
            for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr
    first, second = (r.stdout.strip().splitlines()[-1] for r in runs)
    assert first == "[false, true, false, false]", first  # cold; the compile wrote the cache
    assert second == "[true, true, false, false]", second  # the next process finds it
