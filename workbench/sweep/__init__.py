"""``workbench sweep``: robustness sweeps of references over perturbation families, on Dask.

``families`` (what each family sets, its unit and levels), ``config`` (what a sweep runs),
``cache`` (keys and the on-disk store), ``server`` (what the sweep's child processes run: every
line of a reference's code, under :class:`workbench.worker.WorkerProcess`), ``tasks`` (what a
Dask worker runs: it sends each episode to such a child), ``run`` (the whole sweep), ``outputs``
(sweep.json, sweep.csv, sweep.pdf).  The success rule, the scores and the typed result live in
:mod:`workbench.results.sweep`, below this package and the report that reads them.
``docs/sweep.md`` has the design.

The names below are loaded on first use (PEP 562): the command line's parser reads the
families without importing Dask or the simulator.
"""

from __future__ import annotations

from workbench.lazy import lazy_exports

_FROM = {
    "workbench.sweep.families": ("FAMILIES", "Family", "get_family"),
    "workbench.sweep.config": ("DEFAULT_REFERENCES", "SweepConfig"),
    "workbench.results.sweep": ("SweepResult", "SweepRow", "judge", "scores", "load_scores"),
    "workbench.sweep.run": ("SweepInterrupted", "sweep"),
    "workbench.sweep.outputs": ("write_outputs",),
}
__getattr__, __dir__, __all__ = lazy_exports(__name__, _FROM)
