"""Swing-up workbench: one MuJoCo plant (a cable-suspended aerial platform with a Kinova Gen3),
a hierarchical whole-body controller, and interchangeable swing-up references."""

__version__ = "0.1.0"
