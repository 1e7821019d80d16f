"""The phrl bundle kind: export, load, play, and clear errors on bad bundles."""

from __future__ import annotations

import numpy as np
import pytest

from agents.base import TeamObservation
from agents.bundle import validate_bundle
from agents.manifest import ManifestError, WeightsError
from agents.marl.algo import AlgoConfig, Learner
from agents.phrl.bundle import export_phrl_bundle
from agents.phrl.coach import COND_DIM, DEFENSE
from agents.phrl.predict import numpy_probs
from agents.phrl.sppn import SPPN, NNPredictor, predictor_state
from agents.phrl.team import PhrlTeam, controller_actions
from agents.play import play_match
from agents.registry import make_team
from arena.config import ArenaConfig
from arena.match import Match


def _controllers(seed: int = 0):
    return Learner(AlgoConfig(hidden=16, cond_dim=COND_DIM), seed=seed).actor.numpy_layers()


def _export(tmp_path, coach: str, **kw):
    state = {"sppn": predictor_state(SPPN(1)), "nn": predictor_state(NNPredictor(1))}.get(coach)
    return export_phrl_bundle(tmp_path / coach, _controllers(), coach=coach,
                              predictor_state=state, name=f"p-{coach}", version="1.0.0",
                              description="test", **kw)  # fmt: skip


@pytest.mark.parametrize("coach", ["sppn", "nn", "rn"])
def test_each_coach_exports_validates_and_plays(tmp_path, coach):
    out = _export(tmp_path, coach)
    bundle = validate_bundle(out)
    assert bundle.manifest.kind == "phrl" and bundle.manifest.architecture["coach"] == coach
    assert (out / "coach.safetensors").exists() is (coach != "rn")
    report = play_match(make_team(out), make_team("random"), cfg=ArenaConfig(match_steps=200))
    assert report.steps == 200 and report.faults == {"blue": 0, "yellow": 0}


def test_the_loaded_team_acts_like_its_weights(tmp_path):
    sppn = SPPN(1)
    layers = _controllers(3)
    out = export_phrl_bundle(tmp_path / "p", layers, coach="sppn",
                             predictor_state=predictor_state(sppn), name="p", version="1.0.0",
                             description="test")  # fmt: skip
    team = make_team(out)
    assert isinstance(team, PhrlTeam)
    result = Match(ArenaConfig()).reset(seed=5)
    obs = result.obs("blue")
    team.reset(0)
    actions = team.act(TeamObservation(side="blue", step=0, obs=obs))
    state = team.coach_state
    assert state is not None and state.cond.shape == (3, COND_DIM)
    expected = controller_actions(layers, obs.astype(np.float64), state.cond)
    np.testing.assert_allclose(actions, expected, atol=1e-6)  # float32 round trip of weights
    if state.subtask != DEFENSE:
        np.testing.assert_allclose(
            state.zone_probs, numpy_probs(predictor_state(sppn), obs[0], "sppn"), atol=1e-6
        )


def test_bad_phrl_bundles_say_what_is_wrong(tmp_path):
    out = _export(tmp_path, "sppn")
    toml = (out / "agent.toml").read_text()
    (out / "agent.toml").write_text(toml.replace('coach = "sppn"', 'coach = "oracle"'))
    with pytest.raises(ManifestError, match="architecture.coach must be one of sppn, nn, rn"):
        validate_bundle(out)
    (out / "agent.toml").write_text(toml.replace("t_p = 30", "t_p = 0"))
    with pytest.raises(ManifestError, match="t_p must be an integer"):
        validate_bundle(out)
    (out / "agent.toml").write_text(toml)
    (out / "coach.safetensors").unlink()
    with pytest.raises(WeightsError, match="sppn predictor file 'coach.safetensors' is not in"):
        validate_bundle(out)
    nn_weights = (_export(tmp_path, "nn") / "coach.safetensors").read_bytes()
    (out / "coach.safetensors").write_bytes(nn_weights)  # an NN's weights under an SPPN coach
    with pytest.raises(WeightsError, match="tensor names disagree"):
        validate_bundle(out)
    with pytest.raises(ValueError, match="needs its predictor"):
        export_phrl_bundle(tmp_path / "x", _controllers(), coach="nn", predictor_state=None,
                           name="x", version="1.0.0", description="test")  # fmt: skip


def test_lockstep_play_is_the_same_as_alone(tmp_path):
    from agents.play import Fixture, play_matches

    out = _export(tmp_path, "rn")  # RN: the seeded randomness must follow each match too
    team = make_team(out)
    fixtures = [Fixture(0, 1, seed) for seed in (3, 4)]
    batch = play_matches([team, make_team("random")], fixtures, cfg=ArenaConfig(match_steps=150))
    for f, report in zip(fixtures, batch, strict=True):
        alone = play_match(make_team(out), make_team("random"), cfg=ArenaConfig(match_steps=150),
                           seed=f.seed)  # fmt: skip
        assert report.events == alone.events and report.score == alone.score
    assert len(team.coach_states) == 2 and all(s is not None for s in team.coach_states)
