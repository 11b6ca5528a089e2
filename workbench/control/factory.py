"""``make_controller``: the controller the episode runner and the environment use, chosen by name.

The variants (:data:`~workbench.scenario.CONTROLLERS`, the scenario's ``controller`` key and
``--controller NAME``) all satisfy the :class:`~workbench.control.types.Controller` protocol:

* ``nominal``: :class:`~workbench.control.compiled.FastHierarchicalController`, the paper's
  hierarchy (eqs. 5-10), compiled;
* ``observer``: :class:`~workbench.control.robust.ObserverController`, with a
  generalized-momentum disturbance observer compensating what the model misses;
* ``estimator``: a :class:`~workbench.control.robust.StateEstimate` (a Kalman filter on the
  nominal model) between the sensor and the hierarchy;
* ``robust``: both, the estimate feeding the observer.

``docs/observer.md`` gives the equations, the defaults and what each buys.
"""

from __future__ import annotations

from typing import Any, Literal

from workbench.control.clear import HierarchicalController
from workbench.control.types import Controller, Mode
from workbench.errors import UsageError
from workbench.plant.model import Plant
from workbench.scenario import CONTROLLERS

#: one line per variant, for ``--help`` and the report's settings
DESCRIPTIONS = {
    "nominal": "the paper's hierarchy on the nominal model and the measured state",
    "observer": "the hierarchy with a generalized-momentum disturbance observer (compensates what the model misses)",
    "estimator": "the hierarchy on a Kalman-filtered state estimate (against sensor noise)",
    "robust": "the disturbance observer on the Kalman-filtered state estimate",
}

#: the options each variant takes beyond the hierarchy's own (their defaults: docs/observer.md)
OBSERVER_OPTIONS = ("observer_gain", "arm_observer_gain", "latency_s")
ESTIMATOR_OPTIONS = ("noise_q", "noise_qdot", "accel_std")


def make_controller(plant: Plant, mode: Mode = "passive", impl: Literal["fast", "clear"] = "fast",
                    name: str = "nominal", **options: Any) -> Controller:
    """The controller variant ``name`` on ``plant`` (the nominal model it computes on).

    ``impl="fast"`` (default) gives the compiled implementations; ``impl="clear"`` the oracle
    :class:`HierarchicalController` (``nominal`` only), equal to the compiled one to ~1e-11
    relative (``tests/control/test_compiled.py``).  ``options``: the hierarchy's (gains, ``cond_limit``, ...)
    and the variant's (:data:`OBSERVER_OPTIONS`, :data:`ESTIMATOR_OPTIONS`).
    """
    if name not in CONTROLLERS:
        raise UsageError(f"controller {name!r}: allowed values are {', '.join(CONTROLLERS)}")
    if impl == "clear":
        if name != "nominal":
            raise ValueError(f"the clear implementation is the nominal controller only, not {name!r}")
        return HierarchicalController(plant, mode=mode, **options)
    if impl != "fast":
        raise ValueError(f"impl {impl!r} is not one of ('fast', 'clear')")
    if name == "nominal":
        from workbench.control.compiled import FastHierarchicalController  # numba: imported on use

        return FastHierarchicalController(plant, mode=mode, **options)
    from workbench.control.robust import ObserverController, StateEstimate

    estimator = {k: options.pop(k) for k in ESTIMATOR_OPTIONS if k in options}
    if name == "estimator":
        gains = [k for k in ("observer_gain", "arm_observer_gain") if k in options]
        if gains:
            raise ValueError(f"controller 'estimator' runs no observer: it takes no {', '.join(gains)}")
        options["observer_gain"] = 0.0  # its bookkeeping only: the predicted acceleration
    inner = ObserverController(plant, mode=mode, **options)
    if name == "observer":
        if estimator:
            raise ValueError(f"controller 'observer' takes no estimator option ({', '.join(estimator)})")
        return inner
    return StateEstimate(inner, **estimator)


__all__ = ["CONTROLLERS", "DESCRIPTIONS", "make_controller"]
