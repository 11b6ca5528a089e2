"""``workbench sweep``: bad input is refused before any work, in one line naming the value, exit code 2.

And bad data on disk (a malformed cache record) is taken for missing, with one line naming its file.
The sweeps here are tiny (``hold``, 0.05 s episodes, one worker).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

TINY = ["--reference", "hold", "--family", "delay", "--levels", "delay=0,2", "--duration", "0.05", "--workers", "1"]


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench", "sweep", *args], capture_output=True, text=True,
                          timeout=timeout)


def one_line(r: subprocess.CompletedProcess) -> str:
    """The single line on stderr of a refused run (asserting exit code 2 and that it is one line)."""
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


# ------------------------------------------------------------------------------ row 15: --seeds
@pytest.mark.parametrize("value, allowed", [
    ("0", "1 to 1000"),
    ("1001", "1 to 1000"),
    ("", "expected a count N from 1 to 1000"),
    ("3,", "empty item"),
    ("1,,2", "empty item"),
    ("2,x", "non-negative integer"),
    ("-1", "expected a count N"),
    ("4,4", "given twice"),
])
def test_seeds_are_refused_in_one_line_naming_the_value_and_what_is_allowed(value, allowed, tmp_path) -> None:
    line = one_line(run_cli("--seeds", value, "--out", str(tmp_path / "out")))
    assert f"--seeds {value!r}" in line and allowed in line, line
    assert not (tmp_path / "out").exists()


def test_parse_seeds_keeps_its_range_message_and_takes_lists() -> None:
    from workbench.errors import UsageError
    from workbench.sweep.config import parse_seeds

    assert parse_seeds("3") == (0, 1, 2) and parse_seeds("0,4,7") == (0, 4, 7) and parse_seeds(" 2 ") == (0, 1)
    with pytest.raises(UsageError, match=r"must be 1 to 1000"):  # not swallowed into the generic message
        parse_seeds("0")


# ------------------------------------------------------------------------------ row 10: --cache-dir
def test_a_cache_dir_that_is_a_file_is_refused_before_any_work(tmp_path) -> None:
    f = tmp_path / "cache.txt"
    f.write_text("not a folder")
    line = one_line(run_cli(*TINY, "--cache-dir", str(f), "--out", str(tmp_path / "out")))
    assert "--cache-dir" in line and str(f) in line and "is a file" in line
    assert not (tmp_path / "out").exists() and f.read_text() == "not a folder"


def test_the_default_cache_under_out_that_is_a_file_is_refused(tmp_path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "cache").write_text("x")
    line = one_line(run_cli(*TINY, "--out", str(tmp_path / "out")))
    assert "cache" in line and "is a file" in line
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["cache"]


def test_a_cache_dir_that_cannot_be_written_is_refused_before_any_work(tmp_path) -> None:
    # /proc refuses new files even to root (a chmod'ed folder does not stop root)
    line = one_line(run_cli(*TINY, "--cache-dir", "/proc/workbench-cache", "--out", str(tmp_path / "out")))
    assert "--cache-dir" in line and "/proc" in line and "not writable" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_a_read_only_cache_dir_is_refused_before_any_work(tmp_path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        line = one_line(run_cli(*TINY, "--cache-dir", str(ro), "--out", str(tmp_path / "out")))
    finally:
        ro.chmod(0o755)
    assert "--cache-dir" in line and "not writable" in line


# ------------------------------------------------------------------------------ row 12: outputs at one path
@pytest.mark.parametrize("option, name", [("--json", "sweep.csv"), ("--json", "sweep.pdf"), ("--json", "sweep.json"),
                                          ("--cache-dir", "sweep.pdf")])
def test_an_output_path_equal_to_another_output_is_refused(option, name, tmp_path) -> None:
    out = tmp_path / "out"
    out.mkdir()  # a folder that exists: the path is writable, only the collision is wrong
    line = one_line(run_cli(*TINY, "--out", str(out), option, str(out / name)))
    assert option in line and str(out / name) in line and ("overwrite" in line or "output file" in line), line
    assert list(out.iterdir()) == []  # nothing ran, nothing was written (not even a lock)


def test_json_equal_to_the_out_folder_is_refused(tmp_path) -> None:
    out = tmp_path / "out"  # not made yet: the sweep would make it, then fail to write the copy there
    line = one_line(run_cli(*TINY, "--out", str(out), "--json", str(out)))
    assert "--json" in line and str(out) in line and "folder the sweep writes" in line
    assert not out.exists()


# ------------------------------------------------------------------------------ row 8: not a scheduler
@pytest.fixture
def black_hole():
    """A plain TCP server on 127.0.0.1 that accepts every connection and never answers."""
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = server.accept()
                held.append(conn)
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    stop.set()
    thread.join()
    for conn in held:
        conn.close()
    server.close()


def test_a_scheduler_address_where_something_else_listens_is_one_line_within_the_connect_timeout(
        black_hole, tmp_path) -> None:
    t0 = time.monotonic()
    r = run_cli(*TINY, "--scheduler", black_hole, "--connect-timeout", "3", "--out", str(tmp_path / "out"),
                timeout=90)
    elapsed = time.monotonic() - t0
    line = one_line(r)
    assert black_hole in line and "cannot connect within 3 s" in line, line
    # about the connect timeout: the probe's 3 s, plus starting Python; before any work
    assert elapsed < 3 + 20, elapsed
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------ row 9: malformed cache records
def _records(cache: Path) -> dict[str, Path]:
    return {p.stem: p for p in cache.glob("??/*.json")}


def test_a_malformed_cache_record_is_rerun_and_replaced_with_one_warning_naming_it(tmp_path) -> None:
    out = tmp_path / "out"
    first = run_cli(*TINY, "--out", str(out))
    assert first.returncode == 0, first.stderr
    records = _records(out / "cache")
    assert len(records) == 2
    no_metrics, string_peak = sorted(records.values())
    record = json.loads(no_metrics.read_text())
    del record["metrics"]
    no_metrics.write_text(json.dumps(record))  # valid JSON, no metrics
    record = json.loads(string_peak.read_text())
    record["metrics"]["peak_q2_rad"] = "big"
    string_peak.write_text(json.dumps(record))

    again = run_cli(*TINY, "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert "Traceback" not in again.stderr
    assert "0 cached, 2 to run" in again.stdout, again.stdout
    warnings = [ln for ln in again.stderr.splitlines() if "warning" in ln]
    assert len(warnings) == 2, again.stderr
    assert any(str(no_metrics) in w and "no metrics" in w for w in warnings), warnings
    assert any(str(string_peak) in w and "peak_q2_rad" in w and "'big'" in w for w in warnings), warnings
    # both records are replaced by good ones: the next run takes them from the cache, quietly
    for path in (no_metrics, string_peak):
        m = json.loads(path.read_text())["metrics"]
        assert isinstance(m["peak_q2_rad"], float) and m["status"] == "ok"
    third = run_cli(*TINY, "--out", str(out))
    assert third.returncode == 0 and "2 cached, 0 to run" in third.stdout and "warning" not in third.stderr


def test_record_problem_names_what_is_wrong() -> None:
    from workbench.analysis.metrics import EpisodeMetrics
    from workbench.scenario import Scenario
    from workbench.sweep.cache import CACHE_FORMAT, record_problem

    metrics = EpisodeMetrics.failed("hold", Scenario(), "ok", "").to_dict()
    good = {"format": CACHE_FORMAT, "key": "k", "metrics": metrics}
    assert record_problem(good, "k") is None
    assert record_problem([], "k") and "another key" in record_problem(good, "other")
    assert "no metrics" in record_problem({**good, "metrics": None}, "k")
    assert "format" in record_problem({**good, "format": "old"}, "k")
    for key, value in (("peak_q2_rad", "big"), ("peak_q2_rad", True), ("status", 3), ("wall_s", [1])):
        problem = record_problem({**good, "metrics": {**metrics, key: value}}, "k")
        assert problem and key in problem and repr(value) in problem, problem
    problem = record_problem({**good, "metrics": {**metrics, "task1": {**metrics["task1"], "y_e_max_mm": "x"}}}, "k")
    assert "task1.y_e_max_mm" in problem
    assert record_problem({**good, "metrics": {k: v for k, v in metrics.items() if k != "task1"}}, "k")
