"""The sweep's report (:mod:`workbench.report.robustness`): every reference stays visible, and each page
shows the rule its numbers come from."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from tests.support.sweeps import row
from workbench.report.robustness import colours, page_titles, success_page, sweep_pages
from workbench.report.sweep_scores import FAMILY_TITLE, family_page
from workbench.results.sweep import NOMINAL, RULES, FamilyInfo, SweepResult


def _result(refs: list[str]) -> SweepResult:
    """Every reference with the same verdicts (the case where curves coincide): delay fails at 20 ms."""
    fam = FamilyInfo(name="delay", keys=("delay_ms",), unit="ms", random=False, description="", levels=(0, 5, 20),
                     labels=("0", "5", "20"))
    rows = []
    for ref in refs:
        rows.append(replace(row(ref, NOMINAL, "0.1", 0, True), level=0.1, target_rad=0.84,
                            checks={r: True for r in RULES}, metrics={"peak_q2_rad": 1.0, "status": "ok"}))
        for label in fam.labels:
            ok = label != "20"
            rows.append(replace(row(ref, "delay", label, 0, ok), target_rad=0.84, checks={r: ok for r in RULES},
                                metrics={"peak_q2_rad": 1.0 if ok else 0.2, "status": "ok"}))
    settings = {"success_fraction": 0.8, "base_scenario": {"q2_0": 0.1}, "task1_goals": {},
                "target": {"rule": "optimum", "fraction": 0.8, "reference": "trajopt", "target_rad": {"0.1": 0.84}}}
    return SweepResult(families=[fam], references=refs, rows=rows, settings=settings, provenance={})


def test_the_success_page_gives_each_reference_its_own_row_however_many_coincide() -> None:
    refs = [f"ref{i}" for i in range(6)] + [f"ref{i}@robust" for i in range(6)]
    result = _result(refs)
    for rule in ("swing", "combined"):
        fig = success_page(result, rule)
        (image,) = [im for ax in fig.axes for im in ax.images]
        cells = np.asarray(image.get_array())
        assert cells.shape == (len(refs), 3)  # a row per reference: none hides another
        assert np.array_equal(cells, np.tile([1.0, 1.0, 0.0], (len(refs), 1)))
        labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
        assert labels == refs


def test_a_variant_keeps_its_references_colour() -> None:
    c = colours(_result(["sac", "energy", "sac@robust", "energy@robust"]))
    assert c["sac"] == c["sac@robust"] != c["energy"] == c["energy@robust"]


def test_the_family_heatmap_shows_the_family_scores_and_names_the_target() -> None:
    result = _result(["a", "b"])
    fig = family_page(result.references, {rule: result.scores(rule)[1] for rule in RULES}, result.target(), "here")
    for image in [im for ax in fig.axes for im in ax.images]:
        assert np.allclose(np.asarray(image.get_array()), [[2 / 3], [2 / 3]])
    text = " ".join(t.get_text() for t in fig.texts)
    assert "0.8 x the nominal peak |q2| of the optimum (trajopt)" in text and "0.84 rad from 0.1" in text
    assert [p.texts[0].get_text() for p in sweep_pages(result)] == page_titles()
    assert FAMILY_TITLE in page_titles()
