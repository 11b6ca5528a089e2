"""The references a comparison runs (:mod:`workbench.compare.references`): their declared roles."""

from __future__ import annotations

# ------------------------------------------------------------------------------ roles, settings, layering
ROLE_REFERENCES = '''
from pathlib import Path


class Planner:
    """Declares itself the optimum; its name says nothing of the kind."""

    is_optimum = True

    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        return 0.0, 0.0


class Learner:
    """Declares a training curve (a classmethod returning the CSV beside this file)."""

    @classmethod
    def training_curve(cls):
        return Path(__file__).with_name("curve.csv")

    def reset(self, scenario):
        pass

    def __call__(self, t, q, qdot):
        return 0.0, 0.0
'''


def test_references_declare_their_roles(tmp_path) -> None:
    from workbench.compare import resolve_references

    f = tmp_path / "roles.py"
    f.write_text(ROLE_REFERENCES)
    (tmp_path / "curve.csv").write_text("timesteps,episodes,wall_s,mean_episode_reward\n10,1,0.5,-3\n20,2,1.0,-1\n")
    (tmp_path / "metadata.json").write_text('{"algorithm": "mine", "steps": 20}')
    planner, learner, hold = resolve_references([f"{f}:Planner", f"{f}:Learner", "hold"])
    assert planner.is_optimum and not learner.is_optimum and not hold.is_optimum
    assert planner.training_curve is None and hold.training_curve is None
    curve = learner.training_curve
    assert curve is not None and curve.error is None and not curve.missing
    assert list(curve.columns["mean_episode_reward"]) == [-3.0, -1.0]
    assert curve.metadata == {"algorithm": "mine", "steps": 20}


def test_the_shipped_baselines_declare_their_roles() -> None:
    from workbench.compare import resolve_references

    sac, trajopt, energy = resolve_references(["sac", "trajopt", "energy"])
    assert trajopt.is_optimum and not sac.is_optimum and not energy.is_optimum
    assert sac.training_curve is not None and sac.training_curve.source == "models/sac/reward_curve.csv"
    assert len(sac.training_curve.columns["timesteps"]) > 10
    assert trajopt.training_curve is None and energy.training_curve is None
