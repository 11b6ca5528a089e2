"""The report's pages in order, and the PDF written atomically."""

from __future__ import annotations

import gc
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from workbench.io import atomic_path
from workbench.report.analysis import analysis_page
from workbench.report.figures import figure_set
from workbench.report.filmstrip import filmstrip_pages
from workbench.report.format import MAX_COLUMNS, chunks, fmt_q2, footer, frames_ok
from workbench.report.headline import bars_page
from workbench.report.overlays import overlay_page
from workbench.report.phase import PHASE_TITLE, phase_page_count, phase_pages
from workbench.report.tables import table_page_count, table_pages
from workbench.report.title import title_page
from workbench.report.training import page_title, training_page

if TYPE_CHECKING:
    from workbench.compare.results import CompareResult

FIGURE_SET = ("Platform swing", "Task-1 behaviour", "Manipulator joints", "Commanded q5_ref, q7_ref")


def page_plan(result: CompareResult) -> list[str]:
    """The titles of the report's pages, in order (what :func:`build_report` draws)."""
    ref_pages = len(chunks(range(len(result.references)), MAX_COLUMNS))
    plan = ["Swing-up comparison"]
    plan += ["Comparison table"] * table_page_count(result)
    plan += ["Headline: amplitude, task-1 error, thrust"]
    plan += [f"Overlays, q2(0) = {fmt_q2(q)} rad" for q in result.config.q2_0]
    for title in FIGURE_SET:
        plan += [title] * ref_pages
    plan += [PHASE_TITLE] * phase_page_count(result)
    plan += [page_title(r) for r in result.references if r.training_curve is not None]
    film = result.filmstrip_episodes()
    plan += ["Filmstrip"] * (len(chunks(film, MAX_COLUMNS)) if frames_ok(result) else 1)
    plan.append("Linearised analysis")
    return plan


def build_pages(result: CompareResult) -> list[Figure]:
    """Every page of the report as matplotlib figures (in :func:`page_plan`'s order)."""
    pages = [title_page(result)]
    pages += table_pages(result)
    pages.append(bars_page(result))
    pages += [overlay_page(result, q) for q in result.config.q2_0]
    pages += figure_set(result)
    pages += phase_pages(result)
    pages += [training_page(r) for r in result.references if r.training_curve is not None]
    pages += filmstrip_pages(result)
    pages.append(analysis_page(result))
    return pages


def still_empty_labels(fig: Figure) -> None:
    """Keep the empty axis labels of ``fig`` where they are.

    matplotlib places every axis label at each draw, measuring the tick labels again to do so,
    even where the label is empty and draws nothing.
    """
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if not axis.label.get_text():
                axis.set_label_coords(0.5, 0.5)


@contextmanager
def collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector paused while a report is drawn and written.

    The pages hold hundreds of thousands of matplotlib objects until they are written, and each
    automatic full collection meanwhile walks the whole heap, those pages included (a second or
    more of a comparison's report).  Everything the report allocated is still in the youngest
    generation at the end: one collection of it frees the pages.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
        gc.collect(0)


def write_pdf(path: str | Path, pages: Iterable[Figure], title: str, subject: str, provenance: Any) -> int:
    """Write ``pages`` as a PDF at ``path`` atomically, each with the provenance footer; returns the page count.

    ``provenance``: what the footer reads (anything with a ``provenance`` dict: a comparison's or a
    sweep's result).
    """
    import datetime as dt

    with atomic_path(path) as tmp:
        with PdfPages(tmp, metadata={"Title": title, "Author": "swing-up workbench", "Subject": subject,
                                     "CreationDate": dt.datetime.now(dt.UTC)}) as pdf:
            n = 0
            for fig in pages:
                n += 1
                footer(fig, provenance, n)
                still_empty_labels(fig)
                pdf.savefig(fig)
    return n


def build_report(result: CompareResult, path: str | Path) -> int:
    """Write the PDF at ``path`` atomically; returns the number of pages."""
    with collector_paused():
        return write_pdf(path, build_pages(result), "Swing-up comparison",
                         ", ".join(r.name for r in result.references), result)
