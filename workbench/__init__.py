"""Swing-up workbench: one MuJoCo plant (a cable-suspended aerial platform with a Kinova Gen3),
a hierarchical whole-body controller, and interchangeable swing-up references.

``import workbench`` registers the Gymnasium environment ``workbench/SwingUp-v0`` without
importing Gymnasium or the simulator (the command line must start fast): if Gymnasium is
already imported it registers now, otherwise as soon as Gymnasium's import completes (a
one-shot import hook), so ``gymnasium.make("workbench/SwingUp-v0")`` works after
``import workbench`` in either order.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from types import ModuleType
from typing import Any

__version__ = "0.1.0"


def _register_env() -> None:
    from workbench.sim.env_config import register

    register()


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds nothing itself: wraps Gymnasium's loader so that the environment registers after its import."""

    def find_spec(self, name: str, path: Any = None, target: ModuleType | None = None) -> Any:
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)  # one shot: the real finders locate Gymnasium
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module: ModuleType) -> None:
            exec_module(module)
            _register_env()

        spec.loader.exec_module = exec_then_register  # type: ignore[method-assign]
        return spec


if "gymnasium" in sys.modules:
    _register_env()
elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
