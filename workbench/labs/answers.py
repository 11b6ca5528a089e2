"""What runs inside the student's kernel after the notebook: its answers, written as JSON for the checker.

Kept free of the simulator: importing it in the kernel costs nothing.  A value that is not
plain data (numbers, text, lists, dicts, NumPy scalars and arrays) is written as
``{"__unserialisable__": repr}``, which the check reports as a wrong answer.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any


def plain(value: Any, depth: int = 0) -> Any:
    """``value`` as JSON-ready data (NaN and infinities as ``None``); see the module docstring."""
    if depth > 8:
        return {"__unserialisable__": "nested too deeply"}
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "tolist") and callable(value.tolist):  # NumPy scalars and arrays
        try:
            return plain(value.tolist(), depth + 1)
        except Exception:  # a foreign object with a tolist of its own
            pass
    if isinstance(value, (list, tuple)):
        return [plain(v, depth + 1) for v in value]
    if isinstance(value, dict):
        return {str(k): plain(v, depth + 1) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    text = repr(value)
    return {"__unserialisable__": text if len(text) < 80 else text[:77] + "..."}


def dump(namespace: dict[str, Any], names: Iterable[str], path: str) -> None:
    """Write ``{name: plain(value)}`` of the ``names`` present in ``namespace`` to ``path``."""
    out = {n: plain(namespace[n]) for n in names if n in namespace}
    Path(path).write_text(json.dumps(out))
