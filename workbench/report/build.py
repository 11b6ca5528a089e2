"""The report's pages in order, and the PDF written atomically."""

from __future__ import annotations

import gc
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from workbench.io import atomic_path
from workbench.report.analysis import analysis_page
from workbench.report.figures import FIGURE_SET, figure_set
from workbench.report.filmstrip import filmstrip_pages
from workbench.report.format import MAX_COLUMNS, chunks, fmt_q2, footer, frames_ok
from workbench.report.headline import bars_page
from workbench.report.overlays import overlay_page
from workbench.report.parallel import write_parallel
from workbench.report.phase import PHASE_TITLE, phase_page_count, phase_pages
from workbench.report.predictions import page_title as prediction_title
from workbench.report.predictions import predicting_references, prediction_page
from workbench.report.sweep_scores import FAMILY_TITLE, family_page
from workbench.report.tables import table_page_count, table_pages
from workbench.report.title import title_page
from workbench.report.training import page_title, training_page
from workbench.worker import can_fork

if TYPE_CHECKING:
    from workbench.results.compare import CompareResult

@dataclass(frozen=True)
class PageFamily:
    """Consecutive pages of the report drawn by one call: their titles, the call, and a rough cost.

    ``cost``: its drawing and writing time relative to the others' (weights from the default
    comparison's, ``benchmarks/compare.py``; only their ratios matter), to share the families out
    over processes.
    """

    titles: tuple[str, ...]
    build: Callable[[], list[Figure]]
    cost: float


def page_families(result: CompareResult) -> list[PageFamily]:
    """The report's page families, in page order (:func:`page_plan` lists their titles)."""
    refs = result.references
    ref_pages = len(chunks(range(len(refs)), MAX_COLUMNS))
    per_ref = max(1, len(refs)) / 6  # the costs below are the default comparison's, six references
    fams = [PageFamily(("Swing-up comparison",), lambda: [title_page(result)], 0.1),
            PageFamily(("Comparison table",) * table_page_count(result), lambda: table_pages(result), 0.4),
            PageFamily(("Headline: amplitude, task-1 error, thrust",), lambda: [bars_page(result)], 0.2)]
    if result.robustness and result.sweep is not None:  # a sweep that scored this comparison's references
        fams.insert(2, PageFamily((FAMILY_TITLE,), lambda: [sweep_family_page(result)], 0.1))
    fams += [PageFamily((f"Overlays, q2(0) = {fmt_q2(q)} rad",), partial(lambda q: [overlay_page(result, q)], q),
                        0.5 * per_ref) for q in result.config.q2_0]
    fams += [PageFamily((title,) * ref_pages, partial(figure_set, result, (title,)), 0.5 * per_ref)
             for title in FIGURE_SET]
    fams.append(PageFamily((PHASE_TITLE,) * phase_page_count(result), lambda: phase_pages(result),
                           0.35 * per_ref * len(result.config.q2_0)))
    fams += [PageFamily((prediction_title(name),), partial(lambda n: [prediction_page(result, n)], name), 0.2)
             for name in predicting_references(result)]
    fams += [PageFamily((page_title(r),), partial(lambda r: [training_page(r)], r), 0.1)
             for r in refs if r.training_curve is not None]
    film = result.filmstrip_episodes()
    fams.append(PageFamily(("Filmstrip",) * (len(chunks(film, MAX_COLUMNS)) if frames_ok(result) else 1),
                           lambda: filmstrip_pages(result), 0.5 * per_ref))
    fams.append(PageFamily(("Linearised analysis",), lambda: [analysis_page(result)], 0.1))
    return fams


def sweep_family_page(result: CompareResult) -> Figure:
    """The per-family scores of the sweep the comparison read, for its references (``FAMILY_TITLE``)."""
    sweep = result.sweep
    assert sweep is not None
    refs = [r.name for r in result.references]
    controller = getattr(result.config.base, "controller", "nominal")
    where = sweep.path + ("" if controller == "nominal" else f" (its NAME@{controller}: the {controller} controller, "
                          "this comparison's)")
    return family_page(refs, sweep.families, sweep.target, where)


def page_plan(result: CompareResult) -> list[str]:
    """The titles of the report's pages, in order (what :func:`build_report` draws)."""
    return [title for fam in page_families(result) for title in fam.titles]


def build_pages(result: CompareResult) -> list[Figure]:
    """Every page of the report as matplotlib figures (in :func:`page_plan`'s order)."""
    return [fig for fam in page_families(result) for fig in built(fam)]


def built(fam: PageFamily) -> list[Figure]:
    """The pages of ``fam``; as many as its titles say, or a RuntimeError."""
    pages = fam.build()
    if len(pages) != len(fam.titles):
        raise RuntimeError(f"the report's {fam.titles[0]!r} pages: drew {len(pages)}, planned {len(fam.titles)}")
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


def pdf_metadata(title: str, subject: str) -> dict[str, Any]:
    """The document information of a workbench PDF."""
    import datetime as dt

    return {"Title": title, "Author": "swing-up workbench", "Subject": subject, "CreationDate": dt.datetime.now(dt.UTC)}


def save_page(pdf: PdfPages, fig: Figure, provenance: Any, number: int) -> None:
    """Write ``fig`` as page ``number`` of ``pdf``, with the provenance footer."""
    footer(fig, provenance, number)
    still_empty_labels(fig)
    pdf.savefig(fig)


def write_pdf(path: str | Path, pages: Iterable[Figure], title: str, subject: str, provenance: Any) -> int:
    """Write ``pages`` as a PDF at ``path`` atomically, each with the provenance footer; returns the page count.

    ``provenance``: what the footer reads (anything with a ``provenance`` dict: a comparison's or a
    sweep's result).
    """
    with atomic_path(path) as tmp, PdfPages(tmp, metadata=pdf_metadata(title, subject)) as pdf:
        n = 0
        for fig in pages:
            n += 1
            save_page(pdf, fig, provenance, n)
    return n


def report_parts(result: CompareResult) -> int:
    """How many processes draw the report: the comparison's ``jobs`` (:func:`~parallel.write_parallel` caps
    it at :data:`~parallel.MAX_PARTS`), 1 where processes cannot be forked."""
    return result.config.jobs if can_fork() else 1


def build_report(result: CompareResult, path: str | Path, parts: int | None = None) -> int:
    """Write the PDF at ``path`` atomically; returns the number of pages.

    ``parts``: processes drawing it (default :func:`report_parts`; :mod:`workbench.report.parallel`).
    """
    parts = report_parts(result) if parts is None else parts
    title, subject = "Swing-up comparison", ", ".join(r.name for r in result.references)
    with collector_paused():
        if parts <= 1:
            return write_pdf(path, build_pages(result), title, subject, result)
        return write_parallel(path, page_families(result), result, pdf_metadata(title, subject), parts,
                              built, save_page)
