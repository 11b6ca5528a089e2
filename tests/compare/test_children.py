"""The comparison's episode processes (:mod:`workbench.compare.children`): Ctrl-C as the comparison takes it, an
episode killed by an interrupt, and many episodes per worker each on a fresh reference."""

from __future__ import annotations

import json
import signal
from collections import Counter

from tests.support.episode_endings import cli, is_previous_set, previous_set, single_line
from workbench.cli import main
from workbench.scenario import Scenario


# ------------------------------------------------------------------------------ signals
def test_episodes_keep_ignoring_ctrl_c_when_the_comparison_ignores_it(status_refs, tmp_path) -> None:
    out = tmp_path / "out"
    r = cli("compare", "--reference", "hold", "--reference", f"{status_refs}:GroupInterrupt", "--q2-0", "0.1",
            "--duration", "0.5", "--no-render", "--jobs", "2", "--out", str(out),
            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN), timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    m = {x["reference"]: x["status"] for x in json.loads((out / "metrics.json").read_text())}
    assert m == {"hold": "ok", "GroupInterrupt": "ok"}


def test_an_episode_killed_by_an_interrupt_the_comparison_did_not_get_installs_nothing(status_refs, tmp_path,
                                                                                         capsys) -> None:
    out = tmp_path / "out"
    previous_set(out)
    rc = main(["compare", "--reference", "hold", "--reference", f"{status_refs}:SelfInterrupt", "--q2-0", "0.1",
               "--duration", "0.2", "--no-render", "--jobs", "2", "--out", str(out)])
    err = single_line(capsys.readouterr().err)
    assert rc == 130 and "SIGINT" in err and "interrupted" in err
    assert is_previous_set(out) and sorted(p.name for p in out.iterdir()) == [
        ".workbench.lock", "metrics.csv", "metrics.json", "report.pdf", "traces", "videos"]


# ------------------------------------------------------------------------------ the comparison's pool of workers
POOL_REFERENCES = '''
import os
from pathlib import Path

LOG = Path(os.environ["WB_TEST_POOL_LOG"])


class Counting:
    """Logs, at the first call of each episode, its process, its class, how many of that class the process
    has constructed and its own state."""

    def __init__(self):
        cls = type(self)
        cls.made = cls.__dict__.get("made", 0) + 1
        self.calls = 0  # not reset by reset(): a fresh instance per episode shows 0 at each start

    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        if self.calls == 0:
            with LOG.open("a") as fh:
                fh.write(f"{os.getpid()} {type(self).__name__} {type(self).made} {self.calls}\\n")
        self.calls += 1
        return 0.0, 0.0


class Later(Counting):
    pass


class Crashes(Counting):
    def __call__(self, t, q, qdot):
        if t > 0.05:
            os._exit(7)
        return 0.0, 0.0
'''


def test_a_worker_runs_many_episodes_each_on_a_fresh_reference_and_a_crash_costs_one_episode(tmp_path,
                                                                                            monkeypatch) -> None:
    import json

    from workbench.compare import CompareConfig, compare

    refs = tmp_path / "pool_refs.py"
    refs.write_text(POOL_REFERENCES)
    log = tmp_path / "log.txt"
    monkeypatch.setenv("WB_TEST_POOL_LOG", str(log))
    config = CompareConfig(references=(f"{refs}:Counting", f"{refs}:Crashes", f"{refs}:Later"),
                           q2_0=(0.1, 0.0, -0.05), base=Scenario(duration_s=0.2), jobs=1, render=False,
                           progress=False, analysis=False)
    compare(config, tmp_path / "out", build_report=lambda result, path: path.write_bytes(b"%PDF"))
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    status = [(r["reference"], r["status"]) for r in m]
    assert status == [("Counting", "ok")] * 3 + [("Crashes", "crashed")] * 3 + [("Later", "ok")] * 3
    assert all("code 7" in r["reason"] for r in m if r["status"] == "crashed")
    rows = [line.split() for line in log.read_text().splitlines()]
    assert len(rows) == 6 and all(calls == "0" for *_, calls in rows)  # every episode began afresh
    assert all(made == "1" for _, _, made, _ in rows)  # each worker constructed each reference once
    runs = Counter((pid, cls) for pid, cls, _, _ in rows)
    assert max(runs.values()) >= 2  # ... and ran several of its episodes
