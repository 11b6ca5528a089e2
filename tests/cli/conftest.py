from __future__ import annotations

import pytest


# ------------------------------------------------------------------------------ references that do not resolve
@pytest.fixture(params=["name", "module", "file", "class"])
def unresolved(request, failing_refs, tmp_path) -> tuple[str, str, str]:
    """A reference spec that does not resolve, the part of it its refusal names, and what it says is allowed."""
    missing = tmp_path / "missing.py"
    return {
        "name": ("nosuch", "'nosuch'", "allowed are energy, hold"),
        "module": ("no_such_module_wb:Foo", "'no_such_module_wb'", "allowed are energy, hold"),
        "file": (f"{missing}:Foo", repr(str(missing)), "allowed are energy, hold"),
        "class": (f"{failing_refs}:Nope", "'Nope'", "its classes are CtorFails, NaNAtHalf, Raise0"),
    }[request.param]
