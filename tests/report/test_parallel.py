"""The report drawn by several processes (:mod:`workbench.report.parallel`): the same pages in the same order, a
failed part drawn again here."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from pypdf import PdfReader

import workbench.report.parallel as parallel
from workbench.report import build_report, page_plan


def _texts(path: Path) -> list[str]:
    """Each page's text, decoded through its fonts (a part's fonts number their glyphs in its own order)."""
    return [page.extract_text() for page in PdfReader(path).pages]


@pytest.mark.parametrize("parts", [2, 3])
def test_parts_give_the_pages_of_one_process_in_its_order(result, tmp_path: Path, parts: int) -> None:
    one, many = tmp_path / "one.pdf", tmp_path / "many.pdf"
    n1 = build_report(result, one, parts=1)
    n = build_report(result, many, parts=parts)
    assert n == n1 == len(page_plan(result)) == len(PdfReader(many).pages)
    # every page's text the same, the footer's page number included: the same pages in the same order
    assert _texts(many) == _texts(one) and _texts(one)[0].startswith("Swing-up comparison")
    info = PdfReader(many).metadata
    assert info.title == "Swing-up comparison" and info["/Author"] == "swing-up workbench"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["many.pdf", "one.pdf"]  # no part left behind


def test_a_part_that_dies_is_drawn_again_here(result, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    monkeypatch.setattr(parallel, "handle", lambda job: os._exit(3))  # every forked part dies
    n = build_report(result, tmp_path / "r.pdf", parts=2)
    assert n == len(page_plan(result))
    assert _texts(tmp_path / "r.pdf") == _texts_of_one(result, tmp_path)


def _texts_of_one(result, tmp_path: Path) -> list[str]:
    build_report(result, tmp_path / "one.pdf", parts=1)
    return _texts(tmp_path / "one.pdf")


def test_a_failure_in_this_process_leaves_no_report_and_no_part(result, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*a, **k):
        raise RuntimeError("drawing failed")

    monkeypatch.setattr(parallel, "merge", boom)
    with pytest.raises(RuntimeError, match="drawing failed"):
        build_report(result, tmp_path / "r.pdf", parts=2)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("parts", [1, 2, 3, 5])
def test_share_out_is_a_partition_within_one_family_of_even(parts: int) -> None:
    """Longest first to the lightest share: every index once, and no share heavier than the lightest plus
    the largest cost (the greedy bound)."""
    rng = np.random.default_rng(parts)
    costs = list(rng.uniform(0.05, 2.0, 17))
    shares = parallel.share_out(costs, parts)
    assert sorted(itertools.chain(*shares)) == list(range(len(costs)))
    assert len(shares) == min(parts, len(costs)) and all(s == sorted(s) for s in shares)
    loads = [sum(costs[i] for i in s) for s in shares]
    assert max(loads) - min(loads) <= max(costs) + 1e-12
    assert parallel.share_out([1.0], 4) == [[0]]
