"""The ``workbench`` command line (the console script ``workbench.cli:entry``; :func:`main` in-process)."""

from workbench.cli.main import entry, main

__all__ = ["entry", "main"]
