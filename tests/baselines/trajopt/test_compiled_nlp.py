"""The NLP compiled to C: the same solution as CasADi's virtual machine, compiled once per source, and
the interpreted solver (with the reason) where there is no compiler."""

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from baselines.trajopt import compiled_nlp

OPTS = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-12}


def _nlp(S=ca.MX) -> dict:
    """Rosenbrock's valley with a parameter and a disc constraint (a solution on the boundary)."""
    x, p = S.sym("x", 2), S.sym("p")
    return {"x": x, "p": p, "f": (p - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2, "g": x[0] ** 2 + x[1] ** 2}


def _solve(solver: ca.Function, p: float) -> tuple[np.ndarray, dict]:
    res = solver(x0=[-1.0, 1.5], p=p, lbg=-np.inf, ubg=1.0)
    return np.array(res["x"]).ravel(), solver.stats()


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setattr(compiled_nlp, "cache_dir", lambda: tmp_path)
    return tmp_path


@pytest.mark.skipif(compiled_nlp.compiler() is None, reason="no C compiler")
def test_the_compiled_solver_finds_the_interpreted_solution(cache: Path) -> None:
    (compiled, strict), how = compiled_nlp.ipopt("t", _nlp(), [OPTS, {**OPTS, "ipopt.max_iter": 3}], True)
    (interpreted,), _ = compiled_nlp.ipopt("t", _nlp(ca.SX), [OPTS], False)
    assert how == "compiled" and len(list(cache.glob("*.so"))) == 1  # both option sets share one library
    for p in (1.0, 0.5):
        xc, sc = _solve(compiled, p)
        xi, si = _solve(interpreted, p)
        assert sc["success"] and si["success"]
        np.testing.assert_allclose(xc, xi, atol=1e-9)
        # the minimiser of (C) on the disc: the unconstrained one (p, p^2) where it lies inside
        if p ** 2 + p ** 4 < 1.0:
            np.testing.assert_allclose(xc, [p, p * p], atol=1e-7)
    _, stats = _solve(strict, 1.0)
    assert stats["iter_count"] <= 3  # each solver keeps its own options


@pytest.mark.skipif(compiled_nlp.compiler() is None, reason="no C compiler")
def test_a_library_is_compiled_once_per_source(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    solver = ca.nlpsol("t", "ipopt", _nlp(), OPTS)
    first = compiled_nlp.library(solver)

    def no_compiler(*args, **kwargs):
        raise AssertionError("compiled again")

    monkeypatch.setattr(compiled_nlp.subprocess, "run", no_compiler)
    assert compiled_nlp.library(ca.nlpsol("t2", "ipopt", _nlp(), OPTS)) == first
    other = _nlp()
    other["f"] = other["f"] + other["x"][1]
    with pytest.raises(AssertionError, match="compiled again"):  # another problem is another source
        compiled_nlp.library(ca.nlpsol("t3", "ipopt", other, OPTS))


def test_without_a_compiler_the_interpreted_solver_says_why(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", "no-such-cc")
    (solver,), how = compiled_nlp.ipopt("t", _nlp(), [OPTS], True)
    assert how.startswith("interpreted") and "no-such-cc" in how
    x, stats = _solve(solver, 1.0)
    assert stats["success"] and not list(cache.glob("*.so"))
