"""``workbench lab`` (:mod:`workbench.cli.lab`): ``list``, ``start`` (never overwrites) and ``check`` without a
notebook."""

from __future__ import annotations

import json

import pytest

from tests.support.labs import LAB_NUMBERS
from workbench.cli.main import main
from workbench.errors import UsageError
from workbench.labs import LABS
from workbench.labs.notebook import start


# --------------------------------------------------------------------------- lab start
def test_list_prints_one_line_per_lab(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lab", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [int(line.split()[0]) for line in lines] == LAB_NUMBERS


def test_start_refuses_to_overwrite(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "student"
    assert main(["lab", "start", "3", str(d)]) == 0
    nb = d / LABS[3].notebook_name
    assert nb.is_file() and (d / "my_reference.py").is_file()
    json.loads(nb.read_text())  # a notebook, generated from the starter
    nb.write_text(nb.read_text().replace("Lab 3", "Lab 3 (my edits)"))
    before = nb.read_text()
    capsys.readouterr()
    assert main(["lab", "start", "3", str(d)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "already exists" in err and "never overwrites" in err
    assert nb.read_text() == before
    other = tmp_path / "other"  # one of the starter files there is enough to refuse, and nothing is written
    other.mkdir()
    (other / "my_reference.py").write_text("# mine\n")
    with pytest.raises(UsageError, match="my_reference.py already exists"):
        start(LABS[3], other)
    assert sorted(p.name for p in other.iterdir()) == ["my_reference.py"]
    assert main(["lab", "start", "9", str(tmp_path / "x")]) == 2
    assert "the labs are 1, 2, 3, 4" in capsys.readouterr().err


def test_check_without_a_notebook_is_one_line(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lab", "check", "1", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "does not exist" in err and "lab start 1" in err
