"""Where things are: the project root and its default folders (one home for every path)."""

from __future__ import annotations

import os
from pathlib import Path

#: the repository (or installed source tree) root: the folder holding ``workbench/`` and ``models/``
PROJECT_ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = PROJECT_ROOT / "models"
REPORTS_DIR = PROJECT_ROOT / "reports"
RUNS_DIR = PROJECT_ROOT / "runs"
SAC_DIR = MODELS_DIR / "sac"
SAC_PAPER_DIR = MODELS_DIR / "sac-paper"
SAC_DR_DIR = MODELS_DIR / "sac-dr"
TRAJOPT_DIR = MODELS_DIR / "trajopt"


def default_model_path() -> Path:
    """Path of the shipped MJCF; ``WORKBENCH_MODEL`` overrides it."""
    env = os.environ.get("WORKBENCH_MODEL")
    if env:
        return Path(env)
    return MODELS_DIR / "sam.xml"
