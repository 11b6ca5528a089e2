"""Soft Actor-Critic: training on workbench/SwingUp-v0 (``training``), the SAC reference
(``reference``), the ``train`` command (``cli``)."""
