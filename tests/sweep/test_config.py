"""The sweep's configuration (:mod:`workbench.sweep.config`): seeds."""

from __future__ import annotations

import pytest


def test_parse_seeds_keeps_its_range_message_and_takes_lists() -> None:
    from workbench.errors import UsageError
    from workbench.sweep.config import parse_seeds

    assert parse_seeds("3") == (0, 1, 2) and parse_seeds("0,4,7") == (0, 4, 7) and parse_seeds(" 2 ") == (0, 1)
    with pytest.raises(UsageError, match=r"must be 1 to 1000"):  # not swallowed into the generic message
        parse_seeds("0")
