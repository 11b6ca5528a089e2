"""IPOPT on an NLP whose functions are compiled to C once and kept on disk.

CasADi's virtual machine evaluates an expression graph node by node; the same graph generated
as C (:class:`casadi.CodeGenerator`) and compiled runs the mpc's Hessian and constraint Jacobian
about ten times faster (``docs/mpc.md`` measures it).  The library is keyed by the SHA-256 of its C
source, the compiler and its flags, and kept beside this module in ``__pycache__/casadi/`` (as
numba keeps its kernels), or in ``~/.cache/workbench/casadi/`` where that folder cannot be written.
Two processes that need the same library compile it once: the second waits on a file lock, and the
library is moved into place whole.  Without a C compiler (``$CC``, else ``cc``) or where it fails,
:func:`ipopt` returns the interpreted solver and says so.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca

#: the flags of the compiled library (``-O1``: compiled in seconds, nearly as fast as ``-O2``, measured)
CFLAGS = ("-O1", "-fPIC", "-shared")


def compiler() -> str | None:
    """The C compiler: ``$CC``, else ``cc``, or ``None`` where neither is on the path."""
    return shutil.which(os.environ.get("CC", "cc"))


def cache_dir() -> Path:
    """Where compiled libraries are kept (module docstring); created on first use."""
    for folder in (Path(__file__).resolve().parent / "__pycache__" / "casadi",
                   Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "workbench" / "casadi"):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            if os.access(folder, os.W_OK):
                return folder
        except OSError:
            continue
    raise OSError("no writable folder for compiled NLP libraries (tried __pycache__ and ~/.cache)")


def source(solver: ca.Function) -> str:
    """The C source of ``solver``'s NLP: the problem function and every derivative IPOPT calls."""
    cg = ca.CodeGenerator("nlp_functions.c", {"with_header": False})
    cg.add(solver.oracle())
    for name in solver.get_function():
        cg.add(solver.get_function(name))
    return cg.dump()


def library(solver: ca.Function) -> Path:
    """The compiled library of ``solver``'s NLP, compiled now if it is not on disk yet.

    Raises ``RuntimeError`` with the compiler's message where there is no compiler or it fails.
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError(f"no C compiler ({os.environ.get('CC', 'cc')}) on the path")
    code = source(solver)
    key = hashlib.sha256("\0".join([code, cc, *CFLAGS, ca.__version__]).encode()).hexdigest()[:20]
    folder = cache_dir()
    lib = folder / f"nlp-{key}.so"
    if lib.exists():
        return lib
    with open(folder / f"nlp-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another process may be compiling the same library
        if lib.exists():
            return lib
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            c_file, out = Path(tmp) / "nlp.c", Path(tmp) / "nlp.so"
            c_file.write_text(code)
            done = subprocess.run([cc, *CFLAGS, str(c_file), "-o", str(out), "-lm"], capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"{cc} failed on the NLP's C source: {done.stderr.strip()[-300:]}")
            os.replace(out, lib)
    return lib


def ipopt(name: str, nlp: dict[str, Any], options: list[dict[str, Any]],
          compiled: bool) -> tuple[list[ca.Function], str]:
    """IPOPT on ``nlp``, one solver per dict of ``options`` (sharing one compiled library): ``(solvers, how)``,
    ``how`` ``"compiled"`` (the functions from :func:`library`) or ``"interpreted"`` (CasADi's virtual
    machine: asked for, or after the compiler's reason in brackets)."""
    first = ca.nlpsol(name, "ipopt", nlp, options[0])
    how = "interpreted"
    if compiled:
        try:
            lib = str(library(first))
            return [ca.nlpsol(f"{name}_{i}", "ipopt", lib, o) for i, o in enumerate(options)], "compiled"
        except (RuntimeError, OSError) as exc:
            how = f"interpreted ({exc})"
    return [first] + [ca.nlpsol(f"{name}_{i}", "ipopt", nlp, o) for i, o in enumerate(options[1:], 1)], how


__all__ = ["CFLAGS", "cache_dir", "compiler", "ipopt", "library", "source"]
