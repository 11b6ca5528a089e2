"""The SAC presets (:mod:`baselines.sac.config`): each shipped policy is what its preset trains."""

import hashlib
import json

import pytest

from baselines.sac.training import (
    SACConfig,
)
from tests.support.sac_runs import SHIPPED, shipped_dir
from workbench.paper import INITIAL_ANGLES


@pytest.mark.parametrize("name", SHIPPED)
def test_each_shipped_policy_is_what_its_preset_trains(name: str) -> None:
    """`workbench train sac --preset NAME` (for sac: the defaults) trains what models/NAME ships."""
    d = shipped_dir(name)
    if name == "sac-dr" and not (d / "metadata.json").is_file():
        pytest.skip("the randomised policy is shipped only where it kept 95 % of the nominal peak")
    meta = json.loads((d / "metadata.json").read_text())
    # a setting added after a set was trained is absent from its record and takes its default, which is
    # what the code that trained the set did (from_dict: what `--config models/NAME/metadata.json` reads)
    assert set(meta["config"]) <= set(SACConfig().to_dict())
    assert SACConfig.from_dict(meta["config"]).to_dict() == SACConfig.preset(name).to_dict()
    assert meta["policy"]["sha256"] == hashlib.sha256((d / "policy.zip").read_bytes()).hexdigest()
    eff = meta["sample_efficiency"]["first_reached"]
    assert [e["q2_0"] for e in eff] == list(INITIAL_ANGLES)
