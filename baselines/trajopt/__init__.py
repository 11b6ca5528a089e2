"""Trajectory optimisation: the CasADi model, the optimal-control problem and its cache (``ocp``),
the replay (``reference``), the ``optimize`` command (``cli``)."""
