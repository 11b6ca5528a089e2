"""``workbench sweep`` (:mod:`workbench.cli.sweep`): bad input is refused before any work, in one line naming the
value, exit code 2; ``--list``, unreachable schedulers and the ``--out`` lock."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from tests.support.sweep_cli import TINY, run_sweep
from tests.support.sweeps import FIXED_TARGET, run_cli


def one_line(r: subprocess.CompletedProcess) -> str:
    """The single line on stderr of a refused run (asserting exit code 2 and that it is one line)."""
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


# ------------------------------------------------------------------------------ --seeds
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
    line = one_line(run_sweep("--seeds", value, "--out", str(tmp_path / "out")))
    assert f"--seeds {value!r}" in line and allowed in line, line
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------ --cache-dir
def test_a_cache_dir_that_is_a_file_is_refused_before_any_work(tmp_path) -> None:
    f = tmp_path / "cache.txt"
    f.write_text("not a folder")
    line = one_line(run_sweep(*TINY, "--cache-dir", str(f), "--out", str(tmp_path / "out")))
    assert "--cache-dir" in line and str(f) in line and "is a file" in line
    assert not (tmp_path / "out").exists() and f.read_text() == "not a folder"


def test_the_default_cache_under_out_that_is_a_file_is_refused(tmp_path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "cache").write_text("x")
    line = one_line(run_sweep(*TINY, "--out", str(tmp_path / "out")))
    assert "cache" in line and "is a file" in line
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["cache"]


def test_a_cache_dir_that_cannot_be_written_is_refused_before_any_work(tmp_path) -> None:
    # /proc refuses new files even to root (a chmod'ed folder does not stop root)
    line = one_line(run_sweep(*TINY, "--cache-dir", "/proc/workbench-cache", "--out", str(tmp_path / "out")))
    assert "--cache-dir" in line and "/proc" in line and "not writable" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_a_read_only_cache_dir_is_refused_before_any_work(tmp_path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        line = one_line(run_sweep(*TINY, "--cache-dir", str(ro), "--out", str(tmp_path / "out")))
    finally:
        ro.chmod(0o755)
    assert "--cache-dir" in line and "not writable" in line


# ------------------------------------------------------------------------------ outputs at one path
@pytest.mark.parametrize("option, name", [("--json", "sweep.csv"), ("--json", "sweep.pdf"), ("--json", "sweep.json"),
                                          ("--cache-dir", "sweep.pdf")])
def test_an_output_path_equal_to_another_output_is_refused(option, name, tmp_path) -> None:
    out = tmp_path / "out"
    out.mkdir()  # a folder that exists: the path is writable, only the collision is wrong
    line = one_line(run_sweep(*TINY, "--out", str(out), option, str(out / name)))
    assert option in line and str(out / name) in line and ("overwrite" in line or "output file" in line), line
    assert list(out.iterdir()) == []  # nothing ran, nothing was written (not even a lock)


def test_json_equal_to_the_out_folder_is_refused(tmp_path) -> None:
    out = tmp_path / "out"  # not made yet: the sweep would make it, then fail to write the copy there
    line = one_line(run_sweep(*TINY, "--out", str(out), "--json", str(out)))
    assert "--json" in line and str(out) in line and "folder the sweep writes" in line
    assert not out.exists()


# ------------------------------------------------------------------------------ not a scheduler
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
    r = run_sweep(*TINY, "--scheduler", black_hole, "--connect-timeout", "3", "--out", str(tmp_path / "out"),
                timeout=90)
    elapsed = time.monotonic() - t0
    line = one_line(r)
    assert black_hole in line and "cannot connect within 3 s" in line, line
    # about the connect timeout: the probe's 3 s, plus starting Python; before any work
    assert elapsed < 3 + 20, elapsed
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------ a real scheduler and worker
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
    (["--target-rad", "0"], "0"),
    (["--target-rad", "2"], "2"),
    (["--target-rad", "nan"], "nan"),
])
def test_bad_input_is_one_line_and_exit_2(args, word, tmp_path) -> None:
    r = run_cli("sweep", *FIXED_TARGET, *args, "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


def test_a_horizon_the_optimum_has_no_plan_for_needs_a_fixed_target(tmp_path) -> None:
    """The default target comes from the optimum's nominal episodes; where it cannot run them (no plan for a 0.1 s
    horizon), the sweep is refused before any work, naming the way out."""
    r = run_cli("sweep", "--reference", "hold", "--family", "delay", "--levels", "delay=0", "--duration", "0.1",
                "--workers", "1", "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "trajopt" in lines[0] and "--target-rad" in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


def test_a_scheduler_that_does_not_answer_is_one_line_and_exit_2(tmp_path) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    r = run_cli("sweep", *FIXED_TARGET,
                "--scheduler", address, "--connect-timeout", "1", "--reference", "hold", "--family", "delay",
                "--levels", "delay=0", "--duration", "0.1", "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and address in lines[0] and "cannot connect" in lines[0], r.stderr


def test_a_second_sweep_on_the_same_out_is_refused_naming_the_first(broken_refs, tmp_path) -> None:
    import threading

    out = tmp_path / "out"
    first = subprocess.Popen([sys.executable, "-m", "workbench", "sweep", *FIXED_TARGET, "--reference",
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
        second = run_cli("sweep", *FIXED_TARGET,
                         "--reference", "hold", "--family", "delay", "--levels", "delay=0", "--duration",
                         "0.05", "--workers", "1", "--out", str(out))
        assert second.returncode == 2, second.stderr
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and "--out" in lines[0] and f"pid {first.pid}" in lines[0], second.stderr
        assert not (out / "sweep.json").exists()
        # and a run on its cache folder, given as --cache-dir beside another --out
        third = run_cli("sweep", *FIXED_TARGET,
                        "--reference", "hold", "--family", "delay", "--levels", "delay=0", "--duration",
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
    r = run_cli("sweep", *FIXED_TARGET,
                "--reference", "hold", "--family", "delay", "--levels", "delay=0", "--duration", "0.05",
                "--workers", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
