"""Running a command that must refuse its input: exit code 2 and one line."""

import pytest

from workbench.cli import main


def one_line_exit_2(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err
