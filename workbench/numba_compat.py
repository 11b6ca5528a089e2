"""numba internals the workbench relies on, in one place (placeholder; replaced by the layout branch)."""

from __future__ import annotations

from typing import Any


def cached(kernel: Any) -> bool:
    """Whether numba's disk cache holds ``kernel`` for its current source (``False`` where that cannot be read)."""
    try:
        return bool(kernel._cache._cache_file._load_index())
    except Exception:  # another numba: taken for cold
        return False
