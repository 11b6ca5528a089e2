"""Lab 5, robustness (:mod:`workbench.labs.lab5`): the solution passes the quick check, the starter's exercises are
open, and a wrong prediction fails without a measured value in its line (nor in 5.2's, while 5.1 fails)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from tests.labs.solutions import needs_solutions
from workbench.cli.main import main
from workbench.labs import lab5
from workbench.labs.types import Context


@pytest.fixture(scope="module")
def cache() -> dict[Any, Any]:
    """The checker's memo, shared by the tests' contexts: the quick episodes are run once."""
    return {}


@pytest.fixture(scope="module")
def measured(cache: dict[Any, Any]) -> dict[str, Any]:
    return lab5._measured(Context({}, Path("."), quick=True, cache=cache))


def _truth(measured: dict[str, Any]) -> dict[str, str]:
    return dict(zip(lab5.PREDICTION, lab5._truth(measured), strict=True))


def _measured_answers(measured: dict[str, Any]) -> dict[str, Any]:
    """5.2's answers, right: the workbench's own numbers."""
    p, n = measured["payload"]["rms"], measured["noise"]["rms"]
    return {"payload_rms": p, "noise_rms": n, "payload_cut": p["nominal"][1] / p["observer"][1],
            "noise_cut": n["nominal"][2] / n["robust"][2], "noise_amplification": n["observer"][2] / n["nominal"][2]}


def _shown(measured: dict[str, Any]) -> set[str]:
    """Every measured number, as a check might format it."""
    values = [measured[k][s] for k in ("payload", "noise") for s in ("mean", "spread")]
    values += [v for k in ("payload", "noise") for triple in measured[k]["rms"].values() for v in triple]
    values += list(_measured_answers(measured).values())[2:]
    return {f"{v:{f}}" for v in values for f in (".2g", ".3g", ".4g", ".2f", ".3f")} - {"0", "0.0", "0.00"}


def test_the_physics_the_lab_is_built_on(measured: dict[str, Any]) -> None:
    """Under the payload the nominal orientation error is a steady offset the observer removes; under the noise the
    yaw grows, the observer amplifies it and the estimate filters it."""
    assert _truth(measured) == {"payload_component": "orientation", "payload_kind": "offset",
                                "payload_fix": "observer", "noise_component": "yaw", "noise_fix": "estimator"}
    p, n = measured["payload"]["rms"], measured["noise"]["rms"]
    assert p["nominal"][1] > 5 * p["observer"][1] and p["estimator"][1] > p["nominal"][1]
    assert n["observer"][2] > n["nominal"][2] > 5 * n["robust"][2]


def test_a_wrong_prediction_fails_without_a_measured_value(measured: dict[str, Any], cache) -> None:
    truth = _truth(measured)
    allowed = {"payload_component": lab5.COMPONENTS, "payload_kind": lab5.KINDS, "payload_fix": lab5.FIXES,
               "noise_component": lab5.COMPONENTS, "noise_fix": lab5.FIXES}
    wrongs = [dict(truth, **{k: next(a for a in allowed[k] if a != truth[k])}) for k in truth]  # one part off
    wrongs.append({k: next(a for a in allowed[k] if a != truth[k]) for k in truth})  # all five off
    shown, lines = _shown(measured), set()
    for said in wrongs:
        ctx = Context(dict(said), Path("."), quick=True, cache=cache)
        out = lab5.check_prediction(ctx)
        assert out.status == "fail"
        assert not re.search(r"\d", out.text), out.text  # no number at all: no value, no distance
        assert "not what the simulation shows" in out.text and "bar" in out.text
        lines.add(re.sub(r"\(payload: [^)]*\)", "(...)", out.text))  # the echo aside, one line whatever is wrong
        # 5.2 with the right numbers, and with wrong ones: neither shows the workbench's values while 5.1 fails
        for scale in (1.0, 1.5):
            ctx.answers.update({k: _scaled(v, scale) for k, v in _measured_answers(measured).items()})
            line = lab5.check_measured(ctx)
            assert line.status == ("pass" if scale == 1.0 else "fail")
            assert not shown & set(re.findall(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?", line.text)), line.text
            bars = (rf"^\d+ of your 27 numbers|all 27 numbers|within {100 * lab5.BAR_MEASURED:g} %"
                    rf"|\(or {lab5.ABS_FLOOR:g}\)|5\.1")
            assert not re.search(r"\d", re.sub(bars, "", line.text)), line.text  # the bar's numbers only
    assert len(lines) == 1, lines


def _scaled(value: Any, scale: float) -> Any:
    if isinstance(value, dict):
        return {k: [x * scale for x in v] for k, v in value.items()}
    return value * scale


def test_a_right_prediction_is_shown_the_measurement(measured: dict[str, Any], cache) -> None:
    ctx = Context({**_truth(measured), **_measured_answers(measured)}, Path("."), quick=True, cache=cache)
    out = lab5.check_prediction(ctx)
    nominal = measured["payload"]["rms"]["nominal"][1]
    assert out.status == "pass" and f"{nominal:.3g}" in out.text, out.text
    line = lab5.check_measured(ctx)
    assert line.status == "pass" and f"{nominal:.3g}" in line.text, line.text
    ctx.answers["noise_cut"] *= 1.1  # now that 5.1 is right, 5.2's line names what is off
    line = lab5.check_measured(ctx)
    assert line.status == "fail" and "noise_cut" in line.text, line.text


def test_an_unusable_prediction_says_what_is_allowed(cache) -> None:
    ctx = Context({"payload_component": "the wrist", "payload_kind": "offset", "payload_fix": "observer",
                   "noise_component": "yaw", "noise_fix": "estimator"}, Path("."), quick=True, cache=cache)
    with pytest.raises(lab5.Wrong, match="expected one of 'y_e', 'orientation', 'yaw'"):
        lab5.check_prediction(ctx)


@needs_solutions
def test_the_solution_passes_the_quick_check(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lab", "start", "5", str(tmp_path), "--solution"]) == 0
    capsys.readouterr()
    assert main(["lab", "check", "5", str(tmp_path), "--quick"]) == 0
    out = capsys.readouterr().out
    assert "PASS  5.1" in out and "PASS  5.2" in out, out


def test_the_starters_exercises_are_open(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lab", "start", "5", str(tmp_path)]) == 0
    capsys.readouterr()
    assert main(["lab", "check", "5", str(tmp_path), "--quick"]) == 1
    out = capsys.readouterr().out
    assert "OPEN  5.1" in out and "OPEN  5.2" in out and "does not run" not in out, out
