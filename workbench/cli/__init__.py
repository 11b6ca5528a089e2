"""The ``workbench`` command line (``workbench.cli:main``)."""

from workbench.cli.main import main

__all__ = ["main"]
