"""A sweep's outputs: ``sweep.json``, ``sweep.csv`` and ``sweep.pdf`` under ``--out``, each written atomically.

* ``sweep.json``: :meth:`~workbench.results.sweep.SweepResult.to_json` (settings, families and
  their levels, references, the robustness score per reference and rule, the family scores, the
  success ratio per family x level x reference, every episode with its metrics and verdict,
  provenance); NaN written as ``null``.  ``workbench compare`` reads its ``scores``.
* ``sweep.csv``: one row per episode: family, level, seed, reference, success (the combined
  rule) and why not, the shared target, each other rule's verdict (1 or 0), the reference's own
  nominal peak, cached, key, then the metrics (``EpisodeMetrics.flat``).
* ``sweep.pdf``: :mod:`workbench.report.robustness` (scores, robustness curves).

The PDF and the CSV are written first and ``sweep.json`` (the index a comparison reads) last.
"""

from __future__ import annotations

from pathlib import Path

from workbench.analysis.metrics import flatten
from workbench.io import atomic_write_text, check_output_dir, check_output_file, csv_table, dumps, sanitise
from workbench.results.sweep import RULES, SweepResult

OUTPUT_FILES = ("sweep.json", "sweep.csv", "sweep.pdf")
#: the CSV's first columns (the metrics' flattened keys follow)
ROW_COLUMNS = ("family", "level", "seed", "reference", "success", "why", "target_rad", *RULES[1:],
               "nominal_peak_rad", "cached", "key")


def check_outputs(out: str | Path, json_path: str | Path | None,
                  cache_dir: str | Path | None = None) -> tuple[Path, Path | None]:
    """Refuse, before any work, an ``--out``, ``--json`` or ``--cache-dir`` the sweep could not write, or two
    outputs of the run at one path (one would overwrite the other): one line, exit code 2.

    ``cache_dir``: the episode cache (``None``: ``cache/`` under ``--out``, checked with it).
    """
    from workbench.errors import UsageError
    from workbench.sweep.config import CACHE_SUBDIR

    out_p = check_output_dir(out, "--out")
    json_p = check_output_file(json_path, "--json")
    cache_p = check_output_dir(cache_dir if cache_dir is not None else out_p / CACHE_SUBDIR, "--cache-dir")
    where = out_p.resolve()
    files = {(where / name): f"--out's {name}" for name in OUTPUT_FILES}
    cache_text = str(cache_dir) if cache_dir is not None else str(out_p / CACHE_SUBDIR)
    if json_p is not None:
        target = json_p.resolve()
        if target in files:
            raise UsageError(f"--json {str(json_path)!r} is {files[target]} (the one would overwrite the other): "
                             "choose another file")
        if target in (where, cache_p.resolve()) or cache_p.resolve() in target.parents:
            raise UsageError(f"--json {str(json_path)!r} lies at or inside a folder the sweep writes "
                             f"(--out {str(out)!r}, --cache-dir {cache_text!r}): choose another file")
    cache_at = cache_p.resolve()
    if cache_at in files or any(f in cache_at.parents for f in files) or (
            json_p is not None and (cache_at == json_p.resolve() or json_p.resolve() in cache_at.parents)):
        raise UsageError(f"--cache-dir {cache_text!r} is an output file of the sweep (or inside one): "
                         "choose another folder")
    return out_p, json_p


def sweep_csv(result: SweepResult) -> str:
    """One row per episode (:data:`ROW_COLUMNS`, then the metrics); NaN and missing values as empty cells."""
    rows = []
    for r in result.rows:
        head = {"family": r.family, "level": r.label, "seed": r.seed, "reference": r.reference,
                "success": int(r.success), "why": r.why, "target_rad": r.target_rad,
                **{rule: int(r.passed(rule)) for rule in RULES[1:]}, "nominal_peak_rad": r.nominal_peak_rad,
                "cached": int(r.cached), "key": r.key}
        rows.append(sanitise({**head, **flatten(r.metrics)}))
    return csv_table(rows, ROW_COLUMNS)


def write_outputs(result: SweepResult, out: Path, json_path: Path | None = None) -> list[Path]:
    """Write the PDF, the CSV and the JSON (and the ``--json`` copy) under ``out``; the paths written."""
    from workbench.report.robustness import build_sweep_report

    out.mkdir(parents=True, exist_ok=True)
    build_sweep_report(result, out / "sweep.pdf")
    atomic_write_text(out / "sweep.csv", sweep_csv(result))
    text = dumps(sanitise(result.to_json()))
    atomic_write_text(out / "sweep.json", text)
    written = [out / name for name in OUTPUT_FILES]
    if json_path is not None:
        atomic_write_text(json_path, text)
        written.append(json_path)
    return written
