"""Running a sweep (:mod:`workbench.sweep.run`): on a Dask scheduler, reruns, Ctrl-C, failing references, the
controller dimension, and a comparison finding the sweep's scores."""

from __future__ import annotations

import csv
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from tests.support.sweeps import FIXED_TARGET, cached_line, run_cli
from workbench.cli.main import main
from workbench.results.sweep import NOMINAL, RULES, SweepRow, judge, scores
from workbench.scenario import Scenario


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
        address = None
        while address is None:  # ready: the scheduler file is there, whole, and names the address
            assert scheduler.poll() is None, (tmp / "dask.log").read_text()
            assert time.monotonic() < deadline, "no scheduler file within 60 s"
            try:
                address = json.loads(info.read_text())["address"]
            except (OSError, ValueError, KeyError):  # not written yet, or not to the end
                time.sleep(0.1)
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
        rc = main(["sweep", *FIXED_TARGET,
                   *SMALL, "--scheduler", cluster.address, "--out", str(out), "--json", str(copy)])
    return SimpleNamespace(rc=rc, out=out, stdout=buf.getvalue(), copy=copy,
                           data=json.loads((out / "sweep.json").read_text()) if rc == 0 else None)


def test_a_sweep_sent_to_a_dask_scheduler_runs_on_its_worker_and_writes_its_outputs(cluster, remote) -> None:
    from workbench.sweep.outputs import ROW_COLUMNS

    assert remote.rc == 0, remote.stdout
    # per reference: the nominal episode; 2 payload levels; 2 noise levels x 2 seeds -> 7 rows, 5 distinct
    assert cached_line(remote.stdout) == (0, 10)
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
    # every verdict is the success rules applied to the episode's metrics, the shared target and its nominal peak
    nominal = {(e["reference"], e["level"]): e["metrics"]["peak_q2_rad"] for e in d["episodes"]
               if e["family"] == NOMINAL}
    assert d["settings"]["target"]["rule"] == "fixed" and d["settings"]["target"]["target_rad"] == {"0.1": 0.05}
    for e in d["episodes"]:
        assert e["nominal_peak_rad"] == nominal[(e["reference"], 0.1)] and e["target_rad"] == 0.05
        assert (e["success"], e["why"]) == judge(e["metrics"], 0.05)
        assert e["checks"]["relative"] == judge(e["metrics"], 0.8 * e["nominal_peak_rad"])[0]
        if e["family"] != NOMINAL and e["label"] == "0":  # the unperturbed level is the nominal episode itself
            assert e["metrics"]["peak_q2_rad"] == nominal[(e["reference"], 0.1)] and e["checks"]["relative_swing"]
    # physics: the energy law pumps the swing, holding the home pose does not
    assert nominal[("energy", 0.1)] > 2 * nominal[("hold", 0.1)]
    # the scores in the JSON are the formula applied to the CSV's verdicts
    rows = [SweepRow(family=r["family"], level=r["level"], label=r["level"], seed=int(r["seed"]),
                     reference=r["reference"], metrics={}, nominal_peak_rad=None, success=r["success"] == "1", why="",
                     checks={rule: r[rule] == "1" for rule in RULES[1:]})
            for r in table]
    ratios, per_family, total = scores(rows)
    assert (d["scores"], d["family_scores"]["combined"], d["success"]) == (total, per_family, ratios)
    for rule in RULES:
        assert d["rule_scores"][rule] == scores(rows, rule)[2]
    assert set(d["success"]["energy"]["sensor_noise"]) == {"0", "0.0005"}


def test_a_second_run_computes_nothing_and_a_new_seed_or_level_only_those(cluster, remote, capsys) -> None:
    assert remote.rc == 0
    before = _ran_on(remote.out / "cache")
    assert main(["sweep", *FIXED_TARGET, *SMALL, "--scheduler", cluster.address, "--out", str(remote.out)]) == 0
    assert cached_line(capsys.readouterr().out) == (10, 0)
    assert _ran_on(remote.out / "cache") == before
    again = json.loads((remote.out / "sweep.json").read_text())
    assert again["computed"] == 0 and again["scores"] == remote.data["scores"]
    # a third seed and a new payload level, on the local cluster (the same tasks, the same cache):
    # per reference 2 noise levels x seed 2, and payload 0.1 -> 6 episodes
    more = [a if a != "payload_mass=0,0.05" else "payload_mass=0,0.05,0.1" for a in SMALL]
    more[more.index("--seeds") + 1] = "3"
    assert main(["sweep", *FIXED_TARGET, *more, "--workers", "1", "--out", str(remote.out)]) == 0
    assert cached_line(capsys.readouterr().out) == (10, 6)
    after = _ran_on(remote.out / "cache")
    new = set(after) - set(before)
    assert len(new) == 6 and all(after[k] == before[k] for k in before)
    assert str(cluster.worker_pid) not in {after[k].rsplit(":", 1)[1] for k in new}  # the local worker ran them
    d = json.loads((remote.out / "sweep.json").read_text())
    assert len(d["episodes"]) == 2 * (1 + 3 + 2 * 3) and d["computed"] == 6
    # a changed success fraction recomputes nothing: the verdicts are made from the cached metrics
    assert main(["sweep", *FIXED_TARGET, *more, "--success-fraction", "0.5", "--out", str(remote.out)]) == 0
    assert cached_line(capsys.readouterr().out) == (16, 0)


def test_ctrl_c_keeps_every_finished_episode_and_exits_130(cluster, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    # 12 s episodes: the other nine take seconds after the first is cached, even on a loaded machine
    args = ["sweep", *FIXED_TARGET,
            "--reference", "energy", "--family", "delay", "--levels", "delay=0,1,2,3,4,5,6,7,8,9",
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
    assert cached_line(capsys.readouterr().out) == (kept, 10 - kept)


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
    # with the sweep's rules read too: the swing score beside the combined one
    from workbench.compare.outputs import load_robustness, sweep_for_controller

    sweep = sweep_for_controller(load_robustness(tmp_path, base, remote.out / "sweep.json")[1], "nominal")
    assert sweep is not None and sweep.scores == found and sweep.target["rule"] == "fixed"
    first = tables_of(SimpleNamespace(robustness=found, sweep=sweep))[0][1]
    assert len(first) == len(TABLES[0][1]) + 2
    assert first[-2].value(m[0]) == sweep.rules["swing"]["energy"] and first[-1].value(m[0]) == found["energy"]


# ------------------------------------------------------------------------------ a sweep beside broken references
@pytest.fixture(scope="module")
def broken(broken_refs, tmp_path_factory):
    """energy beside references that die (in a step, in reset), block, raise and return NaN."""
    out = tmp_path_factory.mktemp("broken-sweep") / "out"
    refs = ["energy", "dies.py:Dies", "segv.py:ResetDies", "blocks.py:Blocks", "raises.py:Raises", "nan.py:Nan"]
    args = [a for r in refs for a in ("--reference", r if r == "energy" else str(broken_refs / r))]
    t0 = time.monotonic()
    r = run_cli("sweep", *FIXED_TARGET,
                *args, "--family", "payload_mass", "--levels", "payload_mass=0,0.005", "--duration", "2",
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
    r = run_cli("sweep", *FIXED_TARGET, "--reference", "hold", "--reference", "energy", "--family", "delay", "--levels",
                "delay=0,2,5", "--duration", "0.5", "--workers", "2", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    for word in ("Traceback", "CommClosedError", "heartbeat", "Error"):
        assert word not in r.stderr, r.stderr


def test_the_controller_is_a_dimension_of_the_sweep_with_its_own_keys_and_rows(tmp_path) -> None:
    out = tmp_path / "sw"
    r = run_cli("sweep", *FIXED_TARGET, "--reference", "energy", "--controller", "nominal", "--controller", "observer",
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
    r = run_cli("sweep", *FIXED_TARGET,
                "--reference", "energy", "--controller", "nominal", "--controller", "nominal", "--out",
                str(tmp_path / "twice"))
    assert r.returncode == 2 and "given twice" in r.stderr


# ------------------------------------------------------------------------------ the shared target
def test_the_optimum_not_swept_still_sets_the_target_and_is_not_scored(tmp_path) -> None:
    """energy alone: the optimum's nominal episode runs for the target (0.8 x its peak), warned about, and
    appears in neither the references, the rows nor the scores; energy's verdicts are against that target."""
    out = tmp_path / "out"
    r = run_cli("sweep", "--reference", "energy", "--family", "payload_mass", "--levels", "payload_mass=0.2",
                "--workers", "2", "--out", str(out), timeout=600)
    assert r.returncode == 0, r.stderr
    assert "trajopt is not swept" in r.stderr
    d = json.loads((out / "sweep.json").read_text())
    t = d["settings"]["target"]
    assert t["rule"] == "optimum" and t["reference"] == "trajopt" and t["added"] and t["fraction"] == 0.8
    assert t["target_rad"]["0.1"] == pytest.approx(0.8 * t["optimum_peak_rad"]["0.1"])
    assert 0.5 < t["optimum_peak_rad"]["0.1"] < 1.5  # the optimum swings up (the paper: about 1 rad in 15 s)
    assert d["references"] == ["energy"] and {e["reference"] for e in d["episodes"]} == {"energy"}
    assert set(d["scores"]) == {"energy"}
    for e in d["episodes"]:
        assert e["target_rad"] == t["target_rad"]["0.1"]
        assert e["checks"]["swing"] == (e["metrics"]["status"] == "ok"
                                        and e["metrics"]["peak_q2_rad"] >= e["target_rad"])
