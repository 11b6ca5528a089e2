"""The report drawn by several processes at once, its parts merged into one PDF (pypdf).

Nearly all of a report's time is matplotlib drawing and writing its pages, one page family
after another on one core.  Here the page families (:func:`~workbench.report.build.page_families`)
are shared out over ``parts`` forked children (:class:`~workbench.worker.WorkerProcess`, serving
this module), longest first to the least loaded: each share is drawn into a PDF of its own, with
the pages' global numbers in their footers, and this process merges the parts in page order
into ``path``, atomically.  This process draws none: its heap stays free of the pages' objects.
A child that fails or dies has its share drawn here afterwards (a report is never short of a
page); where ``fork`` is missing, or ``parts`` is 1, the report is drawn in this process alone.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_pdf import PdfPages

from workbench.io import atomic_path
from workbench.worker import WorkerProcess

#: at most this many processes draw one report (more parts: more copies of the fonts, little gain)
MAX_PARTS = 4


def share_out(costs: Sequence[float], parts: int) -> list[list[int]]:
    """Indices of ``costs`` in ``parts`` shares of nearly equal sums (longest first to the lightest), each sorted."""
    shares: list[list[int]] = [[] for _ in range(max(1, parts))]
    load = [0.0] * len(shares)
    for i in sorted(range(len(costs)), key=lambda i: (-costs[i], i)):
        k = min(range(len(shares)), key=lambda k: (load[k], k))
        shares[k].append(i)
        load[k] += costs[i]
    return [sorted(s) for s in shares if s]


#: what draws a page family (its pages) and what writes one page (pdf, figure, provenance, page number)
Draw = Callable[[Any], list[Any]]
Save = Callable[[PdfPages, Any, Any, int], None]


def _draw(families: Sequence[Any], share: Sequence[int], offsets: Sequence[int], provenance: Any,
          path: Path, metadata: dict[str, Any], draw: Draw, save: Save) -> None:
    """Draw the families ``share`` into the PDF ``path``, each page numbered from ``offsets``."""
    with PdfPages(path, metadata=metadata) as pdf:
        for i in share:
            for j, fig in enumerate(draw(families[i])):
                save(pdf, fig, provenance, offsets[i] + j + 1)


#: this module, as :class:`~workbench.worker.WorkerProcess` names it
SERVER = "workbench.report.parallel"
_WORK: tuple[Any, ...] = ()


def setup(work: tuple[Any, ...]) -> None:
    """A forked part: what every share needs (families, offsets, provenance, metadata, draw, save), inherited."""
    global _WORK
    _WORK = work


def handle(job: tuple[list[int], str]) -> None:
    """Draw the share ``job[0]`` into the PDF ``job[1]``."""
    families, offsets, provenance, metadata, draw, save = _WORK
    _draw(families, job[0], offsets, provenance, Path(job[1]), metadata, draw, save)


def merge(parts: Sequence[tuple[Path, Sequence[int]]], path: Path, metadata: dict[str, Any]) -> int:
    """Write the pages of ``parts`` (each a PDF and its pages' global indices) in global order at ``path``."""
    from pypdf import PdfReader, PdfWriter

    pages: dict[int, Any] = {}
    readers = [PdfReader(part) for part, _ in parts]
    for reader, (part, indices) in zip(readers, parts, strict=True):
        if len(reader.pages) != len(indices):
            raise RuntimeError(f"report part {part.name}: {len(reader.pages)} pages, expected {len(indices)}")
        pages.update(zip(indices, reader.pages, strict=True))
    writer = PdfWriter()
    for i in sorted(pages):
        writer.add_page(pages[i])
    info = readers[0].metadata or {}
    writer.add_metadata({k: v for k, v in info.items() if k != "/Producer"})
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        writer.write(fh)
    return len(pages)


def write_parallel(path: str | Path, families: Sequence[Any], provenance: Any, metadata: dict[str, Any],
                   parts: int, draw: Draw, save: Save) -> int:
    """The report of ``families`` (:class:`~workbench.report.build.PageFamily`) at ``path``, drawn by up to
    ``parts`` processes (``draw``: a family's pages; ``save``: one page into a PDF); returns the page count."""
    path = Path(path)
    offsets, n = [], 0
    for fam in families:
        offsets.append(n)
        n += len(fam.titles)
    shares = share_out([fam.cost for fam in families], min(parts, MAX_PARTS))
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{path.name}.parts-", dir=path.parent) as tmp:
        files = [Path(tmp) / f"part{k}.pdf" for k in range(len(shares))]
        work = (families, offsets, provenance, metadata, draw, save)
        children = [WorkerProcess(SERVER, work, fork=True) for _ in shares]
        try:
            for child, share, f in zip(children, shares, files, strict=True):
                child.submit((share, str(f)))
            outcomes = [child.collect() for child in children]
        finally:
            for child in children:
                child.kill()
        for out, share, f in zip(outcomes, shares, files, strict=True):
            if not out.finished:  # drawn here: the same pages, or the failure with its traceback
                _draw(families, share, offsets, provenance, f, metadata, draw, save)
        pages = [[offsets[i] + j for i in share for j in range(len(families[i].titles))] for share in shares]
        return merge(list(zip(files, pages, strict=True)), path, metadata)


__all__ = ["MAX_PARTS", "merge", "share_out", "write_parallel"]
