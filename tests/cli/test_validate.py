"""``workbench validate`` (:mod:`workbench.cli.validate`): a model off its documented values is reported."""

import json
import os
import subprocess
import sys


def test_validate_reports_a_model_off_its_documented_values(tmp_path) -> None:
    """A 10x cable mass: the model loads (its structure is right) but validate says which values disagree, exit 1."""
    from workbench.paths import default_model_path

    model = tmp_path / "heavy.xml"
    model.write_text(default_model_path().read_text().replace('mass="0.3" diaginertia', 'mass="3.0" diaginertia', 1))
    out = tmp_path / "v.json"
    env = {**os.environ, "WORKBENCH_MODEL": str(model)}
    r = subprocess.run([sys.executable, "-m", "workbench", "validate", "--json", str(out)], capture_output=True,
                       text=True, env=env, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    mismatch = [line for line in r.stdout.splitlines() if "MISMATCH" in line]
    assert any("cable mass [cable_mass_kg]: model 3 kg, documented 0.3 kg" in line for line in mismatch), r.stdout
    doc = json.loads(out.read_text())["documented"]
    assert doc["ok"] is False and doc["values"]["cable_mass_kg"]["model"] == [3.0]
    assert doc["values"]["platform_mass_kg"]["ok"] is True
