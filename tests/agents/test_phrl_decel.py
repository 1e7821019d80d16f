"""The SPPN mixed with constant deceleration (coach kind "sppn-decel"): the prior, the torch
model against its numpy pass, what training learns, and its bundles."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file, save, save_file

from agents.base import TeamObservation
from agents.bundle import validate_bundle
from agents.manifest import WeightsError
from agents.marl.algo import AlgoConfig, Learner
from agents.phrl.adapt import AdaptConfig, fit_predictor
from agents.phrl.bundle import export_phrl_bundle
from agents.phrl.coach import COND_DIM
from agents.phrl.d2 import PredictionBuffer
from agents.phrl.predict import (
    SPREAD,
    ball_extrapolation,
    decel_prior,
    nearest_zones,
    numpy_gates,
    numpy_probs,
    predictor_shapes,
)
from agents.phrl.sppn import DecelSPPN, new_predictor, predictor_state
from agents.registry import make_team
from arena.config import ArenaConfig
from arena.observe import POS_NORM_M

CFG = ArenaConfig()


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _obs(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 40)).astype(np.float32)


def _decel_zone(obs: np.ndarray, t_p: int = 30) -> np.ndarray:
    return nearest_zones(ball_extrapolation(obs, CFG, t_p=t_p), CFG)[:, 0]


@pytest.mark.parametrize("spread_m", [(0.001, 1e-6), (0.05, 0.13), (0.5, 2.0)])
def test_the_prior_ranks_first_the_zone_deceleration_predicts(spread_m):
    obs = _obs(500, 1)
    logp = decel_prior(obs, np.log(spread_m), CFG, t_p=30)
    assert logp.shape == (500, 36)
    np.testing.assert_allclose(np.exp(logp).sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(logp.argmax(axis=1), _decel_zone(obs))


def test_a_wider_spread_trusts_the_point_less():
    obs = _obs(200, 2)

    def entropy(spread_m):
        p = np.exp(decel_prior(obs, np.log(spread_m), CFG, t_p=30))
        return -(p * np.log(np.maximum(p, 1e-300))).sum(axis=1)

    narrow, wide = entropy((0.01, 0.05)), entropy((0.2, 0.5))
    assert np.all(wide > narrow)
    # the travel part: a ball at rest is as sure of its zone as a ball rolling far is not
    still, rolling = np.zeros((1, 40)), np.zeros((1, 40))
    still[0, 0:2] = rolling[0, 0:2] = (0.1 / POS_NORM_M, 0.05 / POS_NORM_M)
    rolling[0, 2] = 0.9
    top = [np.exp(decel_prior(o, np.log((0.02, 0.3)), CFG, t_p=30)).max() for o in (still, rolling)]
    assert top[0] > 0.9 > top[1]


@pytest.mark.parametrize("t_p", [30, 10])
def test_numpy_forward_matches_torch(tmp_path, t_p):
    model = DecelSPPN(3, t_p=t_p)
    path = tmp_path / "coach.safetensors"
    save_file(predictor_state(model), str(path))
    state = load_file(str(path))
    assert {k: v.shape for k, v in state.items()} == predictor_shapes("sppn-decel")
    obs = _obs(32, 4)
    with torch.no_grad():
        probs = model.probs(torch.from_numpy(obs)).double().numpy()
        gates = model.gates(torch.from_numpy(obs)).double().numpy()
    out = numpy_probs(state, obs, "sppn-decel", t_p=t_p)
    assert out.shape == (32, 36)
    np.testing.assert_allclose(out, probs, atol=1e-6, rtol=0)
    np.testing.assert_allclose(out.sum(axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(numpy_probs(state, obs[5], "sppn-decel", t_p=t_p), probs[5],
                               atol=1e-6, rtol=0)  # fmt: skip
    np.testing.assert_allclose(numpy_gates(state, obs, "sppn-decel"), gates, atol=1e-6, rtol=0)
    # untrained, the SPPN's weight is small and the ranking the baseline's
    np.testing.assert_array_equal(out.argmax(axis=1), _decel_zone(obs, t_p))
    with pytest.raises(ValueError, match="missing"):
        numpy_probs({k: v for k, v in state.items() if k != SPREAD}, obs, "sppn-decel")


def test_new_predictor_builds_each_learned_kind():
    assert isinstance(new_predictor("sppn-decel", 0, t_p=12), DecelSPPN)
    assert new_predictor("sppn-decel", 0, t_p=12).t_p == 12
    assert new_predictor("nn").kind == "nn" and new_predictor("sppn").kind == "sppn"
    with pytest.raises(ValueError, match="unknown predictor kind 'rn'"):
        new_predictor("rn")


def test_training_moves_weight_to_the_sppn_where_the_ball_will_not_roll():
    """Labels follow the rolling ball except when robot 0 stands at x > 0.45 m: then the
    ball ends in zone 35 (a strike). The mixture should learn both."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1.0, 1.0, (6000, 40)).astype(np.float32)
    struck = obs[:, 4] * POS_NORM_M > 0.45
    labels = np.where(struck, 35, _decel_zone(obs))
    data = PredictionBuffer(10_000, holdout_every=5)
    for e in range(10):  # ten episodes of 600 pairs, two held out
        data.add(obs[e * 600 : (e + 1) * 600], labels[e * 600 : (e + 1) * 600], episode=e)
    model = DecelSPPN(0)
    history = fit_predictor(model, data, AdaptConfig(epochs=10, lr=1e-2, patience=3))
    assert history.best_epoch > 0 and min(history.held_losses) < history.held_losses[0]
    test = rng.uniform(-1.0, 1.0, (1000, 40)).astype(np.float32)
    hit_struck = test[:, 4] * POS_NORM_M > 0.45
    with torch.no_grad():
        x = torch.from_numpy(test)
        top = model.probs(x).argmax(dim=1).numpy()
        w = torch.sigmoid(model.mix(x))[:, 0].numpy()
    truth = np.where(hit_struck, 35, _decel_zone(test))
    assert (top == truth)[hit_struck].mean() > 0.9
    assert (top == truth)[~hit_struck].mean() > 0.95
    assert w[hit_struck].mean() > 0.5 > 0.1 > w[~hit_struck].mean()


def _bundle(path, state):
    layers = Learner(AlgoConfig(hidden=16, cond_dim=COND_DIM), seed=1).actor.numpy_layers()
    return export_phrl_bundle(path, layers, coach="sppn-decel", predictor_state=state,
                              name="mixed", version="1.0.0", description="test",
                              t_p=20)  # fmt: skip


def test_a_bundle_with_the_mixed_coach_loads_and_plays(tmp_path):
    model = DecelSPPN(2, t_p=20)
    out = _bundle(tmp_path / "mixed", predictor_state(model))
    bundle = validate_bundle(out)
    assert bundle.manifest.architecture["coach"] == "sppn-decel"
    team = make_team(out)
    obs = np.repeat(_obs(1, 5), 3, axis=0)
    obs[:, 4:6] = obs[0, 0:2]  # robot 0 on the ball: an offensive subtask and a prediction
    team.reset(seed=0)
    action = team.act(TeamObservation(obs=obs, side="blue", step=0))
    assert action.shape == (3, 2) and np.all(np.isfinite(action))
    with torch.no_grad():
        expected = model.probs(torch.from_numpy(obs[:1]))[0].double().numpy()
    np.testing.assert_allclose(team.coach_state.zone_probs, expected, atol=1e-6)


def test_a_bundle_with_a_bad_spread_is_refused(tmp_path):
    state = predictor_state(DecelSPPN(0))
    out = _bundle(tmp_path / "mixed", state)
    (out / "coach.safetensors").write_bytes(save({**state, SPREAD: np.zeros(3, np.float32)}))
    with pytest.raises(WeightsError, match="prior.spread"):
        validate_bundle(out)
