"""The labs the tests run."""

from __future__ import annotations

from workbench.labs import LABS

LAB_NUMBERS = sorted(LABS)
