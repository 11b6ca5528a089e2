"""``workbench sweep``: the success rule, the score formula, the cache, Dask (a real scheduler and worker), bad input.

The sweeps here are small (3 s episodes of ``hold`` and ``energy``); the scheduler and the worker
are separate processes on 127.0.0.1, as a cluster elsewhere would be.
"""

from __future__ import annotations

import csv
import json
import math
import os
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
from workbench.results.sweep import NOMINAL, SweepRow, judge, scores
from workbench.scenario import Scenario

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
    assert len(re.findall(rb"/Type\s*/Page[^s]", (remote.out / "sweep.pdf").read_bytes())) >= 3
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


def _keys(spec: str, exclude: tuple[Path, ...] = (), sc: Scenario | None = None) -> set[str]:
    """The cache keys of a one-level sweep of ``spec`` (planned, nothing run)."""
    from workbench.sweep.config import SweepConfig
    from workbench.sweep.run import prepare

    config = SweepConfig(references=(spec,), families=("delay",), levels={"delay": (0.0, 2.0)},
                         base=sc or Scenario(duration_s=1.0), cache=False)
    p = prepare(config, ResultCacheOff(), lambda text: None, exclude=exclude, lookup=False)
    return {e.key for e in p.episodes}


class ResultCacheOff:
    """A cache that holds nothing (``prepare`` without looking anything up)."""

    folder = Path("/nonexistent")

    def get(self, key: str) -> None:
        return None


def test_the_key_holds_the_files_a_reference_reads_its_source_and_the_scenario(tmp_path) -> None:
    src = tmp_path / "from_file.py"
    src.write_text(FROM_FILE)
    (tmp_path / "gain.txt").write_text("0.2")
    (tmp_path / "elsewhere").mkdir()
    spec = f"{src}:FromFile"

    k0 = _keys(spec)
    assert len(k0) == 2 and _keys(spec) == k0  # the same inputs, the same keys
    (tmp_path / "gain.txt").write_text("0.3")  # the data it reads in reset
    k1 = _keys(spec)
    assert k1.isdisjoint(k0)
    assert _keys(spec, sc=Scenario(duration_s=1.5)).isdisjoint(k1)  # another scenario
    src.write_text(FROM_FILE + "\n# edited\n")  # its source
    assert _keys(spec).isdisjoint(k1)


HELPED = '''
import sys
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "elsewhere"))

import helper  # noqa: E402  (beside this file)
from far import far_gain  # noqa: E402  (in another folder)


class Helped:
    def reset(self, scenario):
        self.data = None

    def __call__(self, t, q, qdot):
        if self.data is None:  # read on the first step, not in reset: no audit hook sees it then
            self.data = float((HERE / "data.txt").read_text())
        g = helper.gain() + far_gain() + self.data
        return g, -g
'''


def test_the_key_covers_the_users_modules_and_the_folder_of_the_reference(tmp_path) -> None:
    here, far = tmp_path / "ref", tmp_path / "elsewhere"
    here.mkdir()
    far.mkdir()
    (here / "helped.py").write_text(HELPED)
    (here / "helper.py").write_text("def gain():\n    return 0.1\n")
    (here / "data.txt").write_text("0.0")
    (far / "far.py").write_text("def far_gain():\n    return 0.0\n")
    (far / "notes.txt").write_text("not read")
    spec = f"{here / 'helped.py'}:Helped"
    out = here / "sweep-out"  # the sweep's own outputs in the reference's folder: never part of its key
    k = _keys(spec, exclude=(out.resolve(),))
    changes = [
        (here / "helper.py", "def gain():\n    return 0.2\n", True),  # a helper module beside it
        (far / "far.py", "def far_gain():\n    return 0.1\n", True),  # a module of the user's in another folder
        (here / "data.txt", "0.5", True),  # a file it reads only while it steps (its folder's)
        (far / "notes.txt", "still not read", False),  # another folder's file it does not read
        (here / "__pycache__" / "helper.cpython-311.pyc", "byte code", False),
        (here / ".helper.py.swp", "an editor's", False),
        (out / "sweep.json", "{}", False),
        (out / "cache" / "ab" / "ab.json", "{}", False),
    ]
    for path, text, changes_key in changes:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        now = _keys(spec, exclude=(out.resolve(),))
        assert now.isdisjoint(k) if changes_key else now == k, path
        k = now


def test_the_key_holds_the_workbenchs_own_code(tmp_path) -> None:
    from workbench.sweep.cache import code_digest, episode_key, workbench_roots

    roots = workbench_roots()
    assert any(Path(r).name == "workbench" for r in roots) and any(Path(r).name == "baselines" for r in roots)
    assert code_digest() == code_digest()
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    d0 = code_digest([str(pkg)])
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\0")  # byte code, numba's caches: not code
    assert code_digest([str(pkg)]) == d0
    (pkg / "a.py").write_text("x = 2\n")
    d1 = code_digest([str(pkg)])
    assert d1 != d0
    (pkg / "b.py").write_text("")
    assert code_digest([str(pkg)]) != d1
    assert episode_key("m", {}, {}, "0", d0) != episode_key("m", {}, {}, "0", d1)


def test_a_change_to_a_helper_module_reruns_the_episodes(tmp_path, capsys) -> None:
    here = tmp_path / "ref"
    here.mkdir()
    (tmp_path / "elsewhere").mkdir()
    (here / "helped.py").write_text(HELPED)
    (here / "helper.py").write_text("def gain():\n    return 0.1\n")
    (here / "data.txt").write_text("0.0")
    (tmp_path / "elsewhere" / "far.py").write_text("def far_gain():\n    return 0.0\n")
    args = ["sweep", "--reference", f"{here / 'helped.py'}:Helped", "--family", "delay", "--levels", "delay=0,2",
            "--duration", "0.05", "--workers", "1", "--out", str(here / "out")]
    assert main(args) == 0
    assert _cached_line(capsys.readouterr().out) == (0, 2)
    assert main(args) == 0
    assert _cached_line(capsys.readouterr().out) == (2, 0)
    (here / "helper.py").write_text("def gain():\n    return 0.2\n")
    assert main(args) == 0
    assert _cached_line(capsys.readouterr().out) == (0, 2)


def test_a_default_reference_that_cannot_be_constructed_is_skipped_with_one_warning(monkeypatch) -> None:
    import workbench.sweep.run as run

    monkeypatch.setattr(run, "DEFAULT_REFERENCES", ("hold", "no-such-reference"))
    warnings: list[str] = []
    with run.host_process() as host:
        refs, skipped = run.resolve_references(None, warnings.append, host)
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
def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True, text=True, timeout=timeout)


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


# ------------------------------------------------------------------------------ the episode children (workbench.worker)
BROKEN = {
    "dies.py": "import os\n\n\nclass Dies:\n    def reset(self, scenario):\n        pass\n\n"
               "    def __call__(self, t, q, qdot):\n        os._exit(3)\n",
    "segv.py": "import os\nimport signal\n\n\nclass ResetDies:\n    def reset(self, scenario):\n"
               "        os.kill(os.getpid(), signal.SIGSEGV)\n\n    def __call__(self, t, q, qdot):\n"
               "        return 0.0, 0.0\n",
    "blocks.py": "import time\n\n\nclass Blocks:\n    def reset(self, scenario):\n        pass\n\n"
                 "    def __call__(self, t, q, qdot):\n        time.sleep(1e6)\n",
    "raises.py": "class Raises:\n    def reset(self, scenario):\n        pass\n\n"
                 "    def __call__(self, t, q, qdot):\n        raise RuntimeError('boom in step')\n",
    "nan.py": "class Nan:\n    def reset(self, scenario):\n        pass\n\n"
              "    def __call__(self, t, q, qdot):\n        return float('nan'), float('nan')\n",
    "prints.py": "import sys\n\n\nclass Prints:\n    def reset(self, scenario):\n"
                 "        print('x' * 100000)\n        sys.stdout.flush()\n\n    def __call__(self, t, q, qdot):\n"
                 "        print('step', t)\n        return 0.0, 0.0\n",
}


@pytest.fixture(scope="module")
def broken_refs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("broken")
    for name, text in BROKEN.items():
        (folder / name).write_text(text)
    return folder


def test_a_worker_process_says_how_each_job_ended_and_the_next_job_gets_a_new_one(broken_refs) -> None:
    from workbench.sweep.server import RunEpisode, Setup
    from workbench.worker import DIED, FAILED, FINISHED, TIMEOUT, WorkerProcess

    sc = Scenario(duration_s=0.05).to_dict()
    with WorkerProcess("workbench.sweep.server", Setup(("hold",)), stdout=subprocess.DEVNULL) as child:
        ok = child.run(RunEpisode("hold", "hold", sc), 60)
        assert ok.end == FINISHED and ok.value["metrics"]["status"] == "ok" and ok.value["cacheable"]
        first = ok.pid
        assert child.run(RunEpisode("hold", "hold", sc), 60).pid == first  # one process serves job after job
        printed = child.run(RunEpisode(f"{broken_refs / 'prints.py'}:Prints", "Prints", sc), 60)
        assert printed.end == FINISHED and printed.value["metrics"]["status"] == "ok"  # stdout is not the pipe
        dies = child.run(RunEpisode(f"{broken_refs / 'dies.py'}:Dies", "Dies", sc), 60)
        assert (dies.end, dies.detail, dies.pid) == (DIED, "exit code 3", first)
        segv = child.run(RunEpisode(f"{broken_refs / 'segv.py'}:ResetDies", "ResetDies", sc), 60)
        assert (segv.end, segv.detail) == (DIED, "killed by SIGSEGV") and segv.pid != first
        t0 = time.monotonic()
        blocks = child.run(RunEpisode(f"{broken_refs / 'blocks.py'}:Blocks", "Blocks", sc), 2.0)
        assert blocks.end == TIMEOUT and "2 s" in blocks.detail and time.monotonic() - t0 < 60
        with pytest.raises(ProcessLookupError):  # killed
            os.kill(blocks.pid, 0)
        again = child.run(RunEpisode("hold", "hold", sc), 60)
        assert again.end == FINISHED and again.pid not in (first, segv.pid, blocks.pid)
        wrong = child.run("not a job", 60)
        assert wrong.end == FAILED and "not a sweep job" in wrong.detail and wrong.pid == again.pid
        assert child.run(RunEpisode("hold", "hold", sc), 60).pid == again.pid  # an error costs no process
        assert child.starts == 4
    assert child.pid is None


PARENT = '''
import signal, sys, time
from workbench.sweep.server import RunEpisode, Setup
from workbench.scenario import Scenario
from workbench.worker import WorkerProcess

if sys.argv[2] == "ignore":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
child = WorkerProcess("workbench.sweep.server", Setup(warm=False, construct=False))
child.start()
print(child.pid, flush=True)
child.run(RunEpisode(sys.argv[1], "x", Scenario(duration_s=0.05).to_dict()), 600)
'''


def _gone(pid: int, within_s: float) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        try:  # a child of ours that exited: reap it
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            pass
        time.sleep(0.05)
    return False


def test_a_worker_process_dies_with_its_parent_and_keeps_its_ignored_sigint(broken_refs, tmp_path) -> None:
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    blocks = f"{broken_refs / 'blocks.py'}:Blocks"
    # the parent ignores SIGINT: so does the child, in the middle of its (blocked) job
    parent = subprocess.Popen([sys.executable, str(script), blocks, "ignore"], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(parent.stdout.readline())
        time.sleep(3)  # let it start and take the job
        os.kill(pid, signal.SIGINT)
        assert not _gone(pid, 1.0), "the child did not keep the parent's ignored SIGINT"
        with open(f"/proc/{pid}/status") as fh:
            ignored = int(next(ln for ln in fh if ln.startswith("SigIgn:")).split()[1], 16)
        assert ignored & (1 << (signal.SIGINT - 1))
        parent.kill()  # SIGKILL: no clean-up of its own; the child ends with it
        parent.wait()
        assert _gone(pid, 10.0), "the child outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()


# ------------------------------------------------------------------------------ a sweep beside broken references
@pytest.fixture(scope="module")
def broken(broken_refs, tmp_path_factory):
    """energy beside references that die (in a step, in reset), block, raise and return NaN."""
    out = tmp_path_factory.mktemp("broken-sweep") / "out"
    refs = ["energy", "dies.py:Dies", "segv.py:ResetDies", "blocks.py:Blocks", "raises.py:Raises", "nan.py:Nan"]
    args = [a for r in refs for a in ("--reference", r if r == "energy" else str(broken_refs / r))]
    t0 = time.monotonic()
    r = run_cli("sweep", *args, "--family", "payload_mass", "--levels", "payload_mass=0,0.005", "--duration", "2",
                "--episode-timeout", "3", "--workers", "2", "--out", str(out), timeout=600)
    wall = time.monotonic() - t0
    data = json.loads((out / "sweep.json").read_text()) if (out / "sweep.json").exists() else None
    return SimpleNamespace(r=r, out=out, data=data, wall=wall)


def _episodes(data: dict, ref: str) -> list[dict]:
    return [e for e in data["episodes"] if e["reference"] == ref]


def test_references_that_crash_or_block_cost_only_their_own_episodes(broken) -> None:
    r, d = broken.r, broken.data
    assert r.returncode == 1, r.stderr
    assert d is not None, r.stderr  # the outputs are written all the same
    energy = _episodes(d, "energy")
    assert [e["metrics"]["status"] for e in energy] == ["ok"] * 3 and d["scores"]["energy"] == 1.0
    cached = {p.stem for p in (broken.out / "cache").glob("??/*.json")}
    assert {e["key"] for e in energy} <= cached
    for ref, status, detail in (("Dies", "crashed", "exit code 3"), ("ResetDies", "crashed", "killed by SIGSEGV"),
                                ("Blocks", "timeout", "no result within 3 s")):
        mine = _episodes(d, ref)
        assert mine[0]["family"] == NOMINAL and mine[0]["metrics"]["status"] == status
        assert detail in mine[0]["metrics"]["reason"]
        assert all(e["metrics"]["status"] == status and not e["success"] for e in mine)
        assert not {e["key"] for e in mine} & cached  # never cached: run again next time
        assert d["scores"][ref] == 0.0
    # a blocked episode costs its limit, not the sweep: it did not wait for the other ones to block too
    assert broken.wall < 300


def test_a_sweep_with_a_failed_reference_exits_1_and_names_each_one_and_why(broken) -> None:
    r = broken.r
    assert r.returncode == 1
    not_ok = [ln for ln in r.stderr.splitlines() if ln.startswith("workbench sweep: not ok: ")]
    named = {ln.split(": ")[2]: ln for ln in not_ok}
    assert set(named) == {"Dies", "ResetDies", "Blocks", "Raises", "Nan"}, r.stderr  # not energy
    assert "crashed" in named["Dies"] and "exit code 3" in named["Dies"]
    assert "killed by SIGSEGV" in named["ResetDies"]
    assert "timed out" in named["Blocks"]
    assert "failed" in named["Raises"] and "boom in step" in named["Raises"]
    assert "failed" in named["Nan"] and "non-finite" in named["Nan"]
    assert "Traceback" not in r.stderr
    assert broken.data["not_ok"].keys() == named.keys()


def test_a_reset_that_kills_its_process_is_told_and_its_episodes_are_not_cached(broken) -> None:
    warnings = [ln for ln in broken.r.stderr.splitlines() if "warning" in ln and "ResetDies" in ln]
    assert len(warnings) == 1 and "while it was reset" in warnings[0] and "not cached" in warnings[0]


# ------------------------------------------------------------------------------ quiet shutdown, folder locks
def test_a_clean_sweep_shuts_down_quietly(tmp_path) -> None:
    r = run_cli("sweep", "--reference", "hold", "--reference", "energy", "--family", "delay", "--levels",
                "delay=0,2,5", "--duration", "0.5", "--workers", "2", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    for word in ("Traceback", "CommClosedError", "heartbeat", "Error"):
        assert word not in r.stderr, r.stderr


def test_a_second_sweep_on_the_same_out_is_refused_naming_the_first(broken_refs, tmp_path) -> None:
    import threading

    out = tmp_path / "out"
    first = subprocess.Popen([sys.executable, "-m", "workbench", "sweep", "--reference",
                              f"{broken_refs / 'blocks.py'}:Blocks", "--family", "delay", "--levels", "delay=0",
                              "--duration", "0.05", "--episode-timeout", "60", "--workers", "1", "--out", str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    running = threading.Event()
    said: list[str] = []

    def read() -> None:
        for line in first.stdout:
            said.append(line)
            if "running on" in line:
                running.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert running.wait(120) and first.poll() is None, said  # its episode is blocked: it holds its folders
        assert f"pid {first.pid} " in (out / ".workbench.lock").read_text()
        second = run_cli("sweep", "--reference", "hold", "--family", "delay", "--levels", "delay=0", "--duration",
                         "0.05", "--workers", "1", "--out", str(out))
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and "--out" in lines[0] and f"pid {first.pid}" in lines[0], second.stderr
        assert not (out / "sweep.json").exists()
        # and a run on its cache folder, given as --cache-dir beside another --out
        third = run_cli("sweep", "--reference", "hold", "--family", "delay", "--levels", "delay=0", "--duration",
                        "0.05", "--workers", "1", "--out", str(tmp_path / "other"), "--cache-dir", str(out / "cache"))
        assert third.returncode == 2 and "--cache-dir" in third.stderr and f"pid {first.pid}" in third.stderr, \
            third.stderr
    finally:
        first.send_signal(signal.SIGINT)
        try:
            first.wait(timeout=60)
        except subprocess.TimeoutExpired:
            first.kill()
            first.wait()
        reader.join(5)
    assert first.returncode == 130
    # the lock went with the first run: the next one runs
    r = run_cli("sweep", "--reference", "hold", "--family", "delay", "--levels", "delay=0", "--duration", "0.05",
                "--workers", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr


def test_the_controller_is_a_dimension_of_the_sweep_with_its_own_keys_and_rows(tmp_path) -> None:
    out = tmp_path / "sw"
    r = run_cli("sweep", "--reference", "energy", "--controller", "nominal", "--controller", "observer",
                "--family", "payload_mass", "--levels", "payload_mass=0.05", "--duration", "3", "--out", str(out),
                timeout=300)
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "sweep.json").read_text())
    assert data["references"] == ["energy", "energy@observer"]
    assert data["settings"]["controllers"] == ["nominal", "observer"]
    by = {(row["reference"], row["family"]): row for row in data["episodes"]}
    nominal, observed = by[("energy", "payload_mass")], by[("energy@observer", "payload_mass")]
    assert nominal["metrics"]["controller"] == "nominal" and observed["metrics"]["controller"] == "observer"
    assert nominal["key"] != observed["key"]  # the controller is part of what an episode's result depends on
    # the observer compensates the payload the model does not know: task 1 is held better
    ori = [row["metrics"]["task1"]["orientation_max_mrad"] for row in (nominal, observed)]
    assert ori[1] < ori[0] / 2
    r = run_cli("sweep", "--reference", "energy", "--controller", "nominal", "--controller", "nominal", "--out",
                str(tmp_path / "twice"))
    assert r.returncode == 2 and "given twice" in r.stderr
