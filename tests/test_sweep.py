"""``workbench sweep``: the success rule, the score formula, the cache, Dask (a real scheduler and worker), bad input.

The sweeps here are small (3 s episodes of ``hold`` and ``energy``); the scheduler and the worker
are separate processes on 127.0.0.1, as a cluster elsewhere would be.
"""

from __future__ import annotations

import csv
import json
import math
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from workbench.cli.main import main
from workbench.scenario import Scenario
from workbench.sweep.results import NOMINAL, SweepRow, judge, scores

GOALS = (0.5, 2.0, 2.0)


def metrics(status: str = "ok", peak: float | None = 1.0, y_e: float = 0.01, ori: float = 0.01,
            yaw: float = 0.01) -> dict:
    """An episode's metrics as ``EpisodeMetrics.to_dict`` writes them (the keys the success rule reads)."""
    return {"status": status, "reason": "" if status == "ok" else "it broke", "peak_q2_rad": peak,
            "task1": {"y_e_max_mm": y_e, "orientation_max_mrad": ori, "yaw_max_mrad": yaw}}


# ------------------------------------------------------------------------------ the success rule
def test_success_needs_ok_the_fraction_of_the_nominal_peak_and_task1_within_its_goals() -> None:
    assert judge(metrics(peak=0.8), 1.0, 0.8, GOALS) == (True, "")  # exactly the fraction: enough
    assert judge(metrics(peak=2.0), 1.0, 0.8, GOALS)[0]  # a push that swings it higher is no failure
    ok, why = judge(metrics(peak=0.799), 1.0, 0.8, GOALS)
    assert not ok and "0.8 x the nominal" in why
    assert judge(metrics(peak=0.6), 1.0, 0.5, GOALS)[0]  # the fraction is an option
    for status in ("diverged", "singular", "failed", "crashed"):
        ok, why = judge(metrics(status, peak=5.0), 1.0, 0.8, GOALS)  # a big swing that diverged is not a success
        assert not ok and why.startswith(f"status {status}")
    # task 1: each goal on its own, a value at the goal passes
    assert judge(metrics(y_e=0.5, ori=2.0, yaw=2.0), 1.0, 0.8, GOALS)[0]
    for bad, word in ((dict(y_e=0.51), "y_e"), (dict(ori=2.01), "orientation"), (dict(yaw=2.01), "yaw")):
        ok, why = judge(metrics(**bad), 1.0, 0.8, GOALS)
        assert not ok and why.startswith("task 1") and word in why
    assert not judge(metrics(y_e=math.nan), 1.0, 0.8, GOALS)[0]  # a task-1 error that is not a number fails
    # no nominal peak to compare with: nothing succeeds
    for nominal in (None, math.nan, 0.0):
        assert not judge(metrics(), nominal, 0.8, GOALS)[0]
    assert not judge(metrics(peak=None), 1.0, 0.8, GOALS)[0]


def test_the_default_goals_are_the_task1_goals() -> None:
    from workbench.sim.env_config import TASK1_GOALS

    assert judge(metrics(ori=TASK1_GOALS[1]), 1.0)[0]
    assert not judge(metrics(ori=TASK1_GOALS[1] * 1.01), 1.0)[0]


# ------------------------------------------------------------------------------ the score formula
def row(ref: str, family: str, label: str, seed: int, success: bool) -> SweepRow:
    return SweepRow(family=family, level=label, label=label, seed=seed, reference=ref, metrics={},
                    nominal_peak_rad=1.0, success=success, why="")


def test_score_is_the_mean_over_families_of_the_mean_over_levels_of_the_success_over_seeds() -> None:
    rows = [
        row("a", NOMINAL, "0.1", 0, False),  # nominal rows are not scored
        # a random family, 2 levels x 3 seeds: 2/3 and 0 -> 1/3
        row("a", "noise", "0", 0, True), row("a", "noise", "0", 1, True), row("a", "noise", "0", 2, False),
        row("a", "noise", "1", 0, False), row("a", "noise", "1", 1, False), row("a", "noise", "1", 2, False),
        # a deterministic family, 4 levels: 3 of 4 -> 0.75
        row("a", "mass", "0.5", 0, True), row("a", "mass", "1", 0, True), row("a", "mass", "1.5", 0, True),
        row("a", "mass", "2", 0, False),
        row("b", "noise", "0", 0, True), row("b", "noise", "1", 0, True),
        row("b", "mass", "1", 0, False),
    ]
    ratios, per_family, total = scores(rows)
    assert ratios["a"]["noise"] == pytest.approx({"0": 2 / 3, "1": 0.0})
    assert ratios["a"]["mass"] == {"0.5": 1.0, "1": 1.0, "1.5": 1.0, "2": 0.0}
    assert per_family["a"] == pytest.approx({"noise": 1 / 3, "mass": 0.75})
    # each family weighs the same: not the pooled 5 successes of 10 episodes
    assert total["a"] == pytest.approx((1 / 3 + 0.75) / 2) and total["a"] != pytest.approx(0.5)
    assert per_family["b"] == {"noise": 1.0, "mass": 0.0} and total["b"] == 0.5
    assert NOMINAL not in per_family["a"]


# ------------------------------------------------------------------------------ a real scheduler and worker
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``dask scheduler`` and one ``dask worker`` (one thread, no nanny: its pid runs the tasks) on 127.0.0.1."""
    tmp = tmp_path_factory.mktemp("dask")
    info = tmp / "scheduler.json"
    log = (tmp / "dask.log").open("w")
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", "0", "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                                  "--scheduler-file", str(info)],
                                 stdout=log, stderr=subprocess.STDOUT)
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not (info.exists() and info.stat().st_size) and time.monotonic() < deadline:
            assert scheduler.poll() is None, (tmp / "dask.log").read_text()
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written in one go; let it be closed
        address = json.loads(info.read_text())["address"]
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                   "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", "--name", "test-worker"],
                                  stdout=log, stderr=subprocess.STDOUT)
        yield SimpleNamespace(address=address, worker_pid=worker.pid, tmp=tmp)
    finally:
        if worker is not None:
            _stop(worker)
        _stop(scheduler)
        log.close()


SMALL = ["--reference", "hold", "--reference", "energy", "--family", "payload_mass", "--levels", "payload_mass=0,0.05",
         "--family", "sensor_noise", "--levels", "sensor_noise=0,0.0005", "--seeds", "2", "--duration", "3"]


def _cached_line(out: str) -> tuple[int, int]:
    m = re.search(r"(\d+) cached, (\d+) to run", out)
    assert m, out
    return int(m.group(1)), int(m.group(2))


def _ran_on(cache: Path) -> dict[str, str]:
    return {p.stem: json.loads(p.read_text())["ran_on"] for p in cache.glob("??/*.json")}


@pytest.fixture(scope="module")
def remote(cluster, tmp_path_factory):
    """The small sweep sent to the cluster by address (``--scheduler``)."""
    out = tmp_path_factory.mktemp("sweep") / "out"
    copy = out.parent / "copy.json"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["sweep", *SMALL, "--scheduler", cluster.address, "--out", str(out), "--json", str(copy)])
    return SimpleNamespace(rc=rc, out=out, stdout=buf.getvalue(), copy=copy,
                           data=json.loads((out / "sweep.json").read_text()) if rc == 0 else None)


def test_a_sweep_sent_to_a_dask_scheduler_runs_on_its_worker_and_writes_its_outputs(cluster, remote) -> None:
    from workbench.sweep.outputs import ROW_COLUMNS

    assert remote.rc == 0, remote.stdout
    # per reference: the nominal episode; 2 payload levels; 2 noise levels x 2 seeds -> 7 rows, 5 distinct
    assert _cached_line(remote.stdout) == (0, 10)
    d = remote.data
    assert d["settings"]["scheduler"].endswith(cluster.address)
    assert json.loads(remote.copy.read_text()) == d
    assert d["references"] == ["hold", "energy"] and len(d["episodes"]) == 14
    ran = _ran_on(remote.out / "cache")
    assert len(ran) == 10 and {r.rsplit(":", 1)[1] for r in ran.values()} == {str(cluster.worker_pid)}
    with (remote.out / "sweep.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert list(table[0])[:len(ROW_COLUMNS)] == list(ROW_COLUMNS) and len(table) == 14
    assert (remote.out / "sweep.pdf").read_bytes().startswith(b"%PDF")
    assert len(re.findall(rb"/Type\s*/Page[^s]", (remote.out / "sweep.pdf").read_bytes())) == 3
    # every verdict is the success rule applied to the episode's metrics and its nominal peak
    nominal = {(e["reference"], e["level"]): e["metrics"]["peak_q2_rad"] for e in d["episodes"]
               if e["family"] == NOMINAL}
    for e in d["episodes"]:
        assert e["nominal_peak_rad"] == nominal[(e["reference"], 0.1)]
        assert (e["success"], e["why"]) == judge(e["metrics"], e["nominal_peak_rad"], 0.8)
        if e["family"] != NOMINAL and e["label"] == "0":  # the unperturbed level is the nominal episode itself
            assert e["metrics"]["peak_q2_rad"] == nominal[(e["reference"], 0.1)] and e["success"]
    # physics: the energy law pumps the swing, holding the home pose does not
    assert nominal[("energy", 0.1)] > 2 * nominal[("hold", 0.1)]
    # the scores in the JSON are the formula applied to the CSV's verdicts
    rows = [SweepRow(family=r["family"], level=r["level"], label=r["level"], seed=int(r["seed"]),
                     reference=r["reference"], metrics={}, nominal_peak_rad=None, success=r["success"] == "1", why="")
            for r in table]
    ratios, per_family, total = scores(rows)
    assert (d["scores"], d["family_scores"], d["success"]) == (total, per_family, ratios)
    assert set(d["success"]["energy"]["sensor_noise"]) == {"0", "0.0005"}


def test_a_second_run_computes_nothing_and_a_new_seed_or_level_only_those(cluster, remote, capsys) -> None:
    assert remote.rc == 0
    before = _ran_on(remote.out / "cache")
    assert main(["sweep", *SMALL, "--scheduler", cluster.address, "--out", str(remote.out)]) == 0
    assert _cached_line(capsys.readouterr().out) == (10, 0)
    assert _ran_on(remote.out / "cache") == before
    again = json.loads((remote.out / "sweep.json").read_text())
    assert again["computed"] == 0 and again["scores"] == remote.data["scores"]
    # a third seed and a new payload level, on the local cluster (the same tasks, the same cache):
    # per reference 2 noise levels x seed 2, and payload 0.1 -> 6 episodes
    more = [a if a != "payload_mass=0,0.05" else "payload_mass=0,0.05,0.1" for a in SMALL]
    more[more.index("--seeds") + 1] = "3"
    assert main(["sweep", *more, "--workers", "1", "--out", str(remote.out)]) == 0
    assert _cached_line(capsys.readouterr().out) == (10, 6)
    after = _ran_on(remote.out / "cache")
    new = set(after) - set(before)
    assert len(new) == 6 and all(after[k] == before[k] for k in before)
    assert str(cluster.worker_pid) not in {after[k].rsplit(":", 1)[1] for k in new}  # the local worker ran them
    d = json.loads((remote.out / "sweep.json").read_text())
    assert len(d["episodes"]) == 2 * (1 + 3 + 2 * 3) and d["computed"] == 6
    # a changed success fraction recomputes nothing: the verdicts are made from the cached metrics
    assert main(["sweep", *more, "--success-fraction", "0.5", "--out", str(remote.out)]) == 0
    assert _cached_line(capsys.readouterr().out) == (16, 0)


def test_ctrl_c_keeps_every_finished_episode_and_exits_130(cluster, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    # 12 s episodes: the other nine take seconds after the first is cached, even on a loaded machine
    args = ["sweep", "--reference", "energy", "--family", "delay", "--levels", "delay=0,1,2,3,4,5,6,7,8,9",
            "--duration", "12", "--scheduler", cluster.address, "--out", str(out)]
    p = subprocess.Popen([sys.executable, "-m", "workbench", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    deadline = time.monotonic() + 120
    while not list((out / "cache").glob("??/*.json")) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.05)
    assert p.poll() is None, "the sweep ended before its first episode was cached"
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "interrupted" in lines[0] and "resume" in lines[0], stderr
    kept = len(list((out / "cache").glob("??/*.json")))
    assert 1 <= kept < 10 and not (out / "sweep.json").exists()
    assert f"{kept} of 10 episodes finished" in lines[0]
    assert main([*args]) == 0  # the same command resumes: what finished is not run again
    assert _cached_line(capsys.readouterr().out) == (kept, 10 - kept)


# ------------------------------------------------------------------------------ what the cache key holds
FROM_FILE = '''
from pathlib import Path

DATA = Path(__file__).with_name("gain.txt")


class FromFile:
    def reset(self, scenario):
        self.gain = float(DATA.read_text())

    def __call__(self, t, q, qdot):
        return self.gain, -self.gain
'''


def test_the_key_holds_the_files_a_reference_reads_its_source_and_the_scenario(tmp_path) -> None:
    from workbench.sweep.cache import episode_key
    from workbench.sweep.run import resolve_references

    src = tmp_path / "from_file.py"
    src.write_text(FROM_FILE)
    (tmp_path / "gain.txt").write_text("0.2")
    (tmp_path / "other.txt").write_text("x")

    def key(sc: Scenario | None = None) -> str:
        sc = sc or Scenario()
        refs, skipped = resolve_references((f"{src}:FromFile",), warn=lambda s: None)
        fp, error = refs[0].fingerprint(sc)
        assert error is None and not skipped
        return episode_key("model", sc.to_dict(), fp, "0")

    k0 = key()
    assert key() == k0  # the same inputs, the same key
    (tmp_path / "other.txt").write_text("y")  # a file it does not read
    assert key() == k0
    (tmp_path / "gain.txt").write_text("0.3")  # the data it reads in reset
    k1 = key()
    assert k1 != k0
    assert key(Scenario(seed=1)) != k1 and key(Scenario(delay_ms=5.0)) != k1
    src.write_text(FROM_FILE + "\n# edited\n")  # its source
    assert key() != k1


def test_a_default_reference_that_cannot_be_constructed_is_skipped_with_one_warning(monkeypatch) -> None:
    import workbench.sweep.run as run

    monkeypatch.setattr(run, "DEFAULT_REFERENCES", ("hold", "no-such-reference"))
    warnings: list[str] = []
    refs, skipped = run.resolve_references(None, warnings.append)
    assert [r.name for r in refs] == ["hold"] and list(skipped) == ["no-such-reference"]
    assert len(warnings) == 1 and "no-such-reference" in warnings[0] and "\n" not in warnings[0]


# ------------------------------------------------------------------------------ the comparison reads the score
def test_a_comparison_finds_the_sweeps_scores_where_they_apply(remote, tmp_path, monkeypatch) -> None:
    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.compare.outputs import ROBUSTNESS_KEY, metrics_csv, robustness_scores, with_robustness
    from workbench.report.tables import TABLES, tables_of

    monkeypatch.delenv("WORKBENCH_SWEEP", raising=False)
    base = Scenario(duration_s=3.0)
    assert robustness_scores(tmp_path, base) is None  # no sweep result beside the comparison
    found = robustness_scores(remote.out.parent, base, remote.out / "sweep.json")
    assert found == json.loads((remote.out / "sweep.json").read_text())["scores"] and set(found) == {"hold", "energy"}
    monkeypatch.setenv("WORKBENCH_SWEEP", str(remote.out / "sweep.json"))
    assert robustness_scores(tmp_path, base) == found
    assert robustness_scores(tmp_path, base.replace(limits="hardware")) is None  # another setting: not this sweep's
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "sweep.json").write_text("{not json")
    monkeypatch.delenv("WORKBENCH_SWEEP")
    assert robustness_scores(tmp_path, base) is None  # unreadable: no column rather than an error
    m = [EpisodeMetrics.failed(name, base, "ok", "") for name in ("energy", "sine")]
    rows = list(csv.DictReader(metrics_csv(m, found).splitlines()))
    assert float(rows[0][ROBUSTNESS_KEY]) == found["energy"] and rows[1][ROBUSTNESS_KEY] == ""
    assert ROBUSTNESS_KEY not in metrics_csv(m)  # no sweep, no column
    records = with_robustness([e.to_dict() for e in m], found)
    assert records[0][ROBUSTNESS_KEY] == found["energy"] and records[1][ROBUSTNESS_KEY] is None
    assert tables_of(SimpleNamespace()) is TABLES
    first = tables_of(SimpleNamespace(robustness=found))[0][1]
    assert len(first) == len(TABLES[0][1]) + 1 and first[-1].value(m[0]) == found["energy"]


# ------------------------------------------------------------------------------ the command line
def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, timeout=120)


def test_list_shows_every_family_with_its_unit_and_default_levels() -> None:
    from workbench.sweep.families import FAMILIES

    r = run_cli("sweep", "--list")
    assert r.returncode == 0, r.stderr
    for f in FAMILIES.values():
        assert f.name in r.stdout and f.levels_text() in r.stdout and len(f.levels) >= 4
    assert "10 x level rad/s" in r.stdout  # what the velocity noise of sensor_noise is


@pytest.mark.parametrize("args, word", [
    (["--family", "payload"], "payload"),
    (["--reference", "nope", "--family", "delay"], "nope"),
    (["--levels", "delay=1,abc"], "abc"),
    (["--levels", "delay=500"], "500"),
    (["--levels", "initial_state=0.1"], "0.1"),
    (["--levels", "nothing=1"], "nothing"),
    (["--family", "delay", "--levels", "push=1"], "push"),
    (["--seeds", "x"], "x"),
    (["--success-fraction", "1.5"], "1.5"),
    (["--scheduler", "localhost"], "localhost"),
])
def test_bad_input_is_one_line_and_exit_2(args, word, tmp_path) -> None:
    r = run_cli("sweep", *args, "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


def test_a_scheduler_that_does_not_answer_is_one_line_and_exit_2(tmp_path) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    r = run_cli("sweep", "--scheduler", address, "--connect-timeout", "1", "--reference", "hold", "--family", "delay",
                "--levels", "delay=0", "--duration", "0.1", "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and address in lines[0] and "cannot connect" in lines[0], r.stderr
