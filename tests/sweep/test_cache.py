"""The sweep's result cache (:mod:`workbench.sweep.cache`): what its key holds, and malformed records."""

from __future__ import annotations

import json
from pathlib import Path

from tests.support.sweep_cli import TINY, run_sweep
from tests.support.sweeps import FIXED_TARGET, cached_line
from workbench.cli.main import main
from workbench.scenario import Scenario


# ------------------------------------------------------------------------------ malformed cache records
def _records(cache: Path) -> dict[str, Path]:
    return {p.stem: p for p in cache.glob("??/*.json")}


def test_a_malformed_cache_record_is_rerun_and_replaced_with_one_warning_naming_it(tmp_path) -> None:
    out = tmp_path / "out"
    first = run_sweep(*TINY, "--out", str(out))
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

    again = run_sweep(*TINY, "--out", str(out))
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
    third = run_sweep(*TINY, "--out", str(out))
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
                         base=sc or Scenario(duration_s=1.0), cache=False, target_rad=0.05)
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
    args = ["sweep", *FIXED_TARGET,
            "--reference", f"{here / 'helped.py'}:Helped", "--family", "delay", "--levels", "delay=0,2",
            "--duration", "0.05", "--workers", "1", "--out", str(here / "out")]
    assert main(args) == 0
    assert cached_line(capsys.readouterr().out) == (0, 2)
    assert main(args) == 0
    assert cached_line(capsys.readouterr().out) == (2, 0)
    (here / "helper.py").write_text("def gain():\n    return 0.2\n")
    assert main(args) == 0
    assert cached_line(capsys.readouterr().out) == (0, 2)
