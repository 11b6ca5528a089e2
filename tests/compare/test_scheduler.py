"""The episode scheduler (:mod:`workbench.compare.scheduler`): each episode's own files, and the order episodes
go in."""

from __future__ import annotations

import json

import pytest

from tests.support.episode_endings import config, single_line, stub_report
from workbench.cli import main
from workbench.sim.trace import Trace


# ------------------------------------------------------------------------------ names
def test_close_angles_get_their_own_files_and_duplicates_are_refused(tmp_path, capsys) -> None:
    from workbench.compare import compare
    from workbench.compare.scheduler import episode_stem
    from workbench.plant.model import Q2

    assert episode_stem("hold", 0.1) == "hold_q2_+0.100" and episode_stem("hold", -0.05) == "hold_q2_-0.050"
    out = tmp_path / "out"
    compare(config("hold", q2_0=(0.1, 0.1004)), out, build_report=stub_report)
    m = json.loads((out / "metrics.json").read_text())
    assert len({r["trace"] for r in m}) == 2
    for r in m:
        assert Trace.load(out / r["trace"]).q[0, Q2] == pytest.approx(r["scenario"]["q2_0"], rel=1e-7)  # float32
    assert len(list((out / "traces").iterdir())) == 2
    rc = main(["compare", "--reference", "hold", "--q2-0", "0.1", "--q2-0", "0.1", "--out", str(tmp_path / "dup")])
    err = single_line(capsys.readouterr().err)
    assert rc == 2 and "0.1" in err and "twice" in err
    assert not (tmp_path / "dup").exists()


def test_references_whose_names_slug_alike_get_their_own_files(tmp_path) -> None:
    from workbench.compare.scheduler import Scheduler
    from workbench.results.compare import ReferenceInfo

    cfg = config("a", q2_0=(0.1,))
    status_refs = [ReferenceInfo("a b", "x"), ReferenceInfo("a_b", "y"), ReferenceInfo("a:b", "z")]
    s = Scheduler(cfg, tmp_path, status_refs)
    s.plan()
    assert len({e.stem for e in s.episodes}) == 3


def test_episodes_go_longest_first_once_each_reference_has_shown_what_its_episodes_take() -> None:
    """The order (one child at a time): each reference's first episode in the plan's order, then the
    references whose episodes took longest, so that the run ends on its shortest episodes."""
    from workbench.compare.scheduler import next_episode

    took = {"a": 1.0, "b": 3.0, "c": 2.0}
    pending = [(spec, i) for spec in took for i in range(2)]
    costs: dict[str, list[float]] = {}
    order = []
    while pending:
        spec, i = pending.pop(next_episode([p[0] for p in pending], costs, running=[]))
        order.append(f"{spec}{i}")
        costs.setdefault(spec, []).append(took[spec])
    assert order == ["a0", "b0", "c0", "b1", "c1", "a1"]


def test_a_reference_with_an_episode_running_waits_until_its_cost_is_known() -> None:
    from workbench.compare.scheduler import next_episode

    assert next_episode(["a", "b"], {}, running=["a"]) == 1  # b's cost is to be learnt; a's is on its way
    assert next_episode(["a", "b"], {"b": [1.0]}, running=["a"]) == 1  # a known cost beats one being learnt
    assert next_episode(["a", "b"], {"a": [2.0], "b": [1.0]}, running=[]) == 0
    assert next_episode(["a", "a"], {"a": [1.0]}, running=[]) == 0  # ties: the plan's order
