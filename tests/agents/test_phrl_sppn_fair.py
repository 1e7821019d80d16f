"""A fair account of the coach's zone predictor: D2 held out by whole episodes, early stopping
on that held-out loss with the best weights kept, Adam's weight decay, and the physics
baselines (persistence, constant deceleration) reported beside its accuracy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from agents.phrl.adapt import (
    AdaptConfig,
    adapt_coach,
    collect_pairs,
    fit_predictor,
    predictor_optimizer,
    train_predictor,
)
from agents.phrl.d2 import PredictionBuffer
from agents.phrl.predict import ball_extrapolation, baseline_accuracies, zone_label
from agents.phrl.sppn import NNPredictor, evaluate_predictor
from arena.config import ArenaConfig
from arena.observe import DEFAULT_MAX_SPEED_MPS, POS_NORM_M
from arena.physics import Physics

CFG = ArenaConfig()
SHORT = ArenaConfig(match_steps=150)


def _rows(n: int, fill: float) -> np.ndarray:
    """`n` observations whose every value is `fill` (the ball's x included: one zone)."""
    return np.full((n, 40), fill, dtype=np.float32)


def _parts(buf: PredictionBuffer) -> tuple[dict[int, int], dict[int, int]]:
    """Episode id -> pairs stored, in the training and in the held-out part."""
    counts = []
    for held in (False, True):
        ids, n = np.unique(buf.episodes(held_out=held), return_counts=True)
        counts.append(dict(zip(ids.tolist(), n.tolist(), strict=True)))
    return counts[0], counts[1]


# --- the episode-level hold-out --------------------------------------------------------------
LENGTHS = [4, 1, 5, 3, 2, 6, 2, 3, 1]  # pairs per episode, 0..8


def test_new_episode_holds_out_whole_episodes():
    buf = PredictionBuffer(100, holdout_every=3)
    for episode, n in enumerate(LENGTHS):
        assert buf.new_episode() == episode
        for _ in range(n):
            buf.add(_rows(1, episode)[0], episode % 36)
    train, held = _parts(buf)
    assert held == {2: 5, 5: 6, 8: 1}  # the 3rd, 6th and 9th episodes, every pair of each
    assert train == {e: n for e, n in enumerate(LENGTHS) if e not in held}
    assert (len(buf), buf.n_held_out) == (sum(LENGTHS) - 12, 12)
    assert [buf.holds_out(e) for e in range(6)] == [False, False, True, False, False, True]
    held_obs, held_labels = buf.held_out()
    np.testing.assert_array_equal(held_obs[:, 0].numpy(), [2] * 5 + [5] * 6 + [8])
    np.testing.assert_array_equal(held_labels.numpy(), [2] * 5 + [5] * 6 + [8])
    drawn = set(buf.sample(500, np.random.default_rng(0))[0][:, 0].tolist())
    assert drawn == {0, 1, 3, 4, 6, 7}  # training draws never see a held-out episode


def test_interleaved_episodes_are_never_split():
    """Matches played in lockstep add their pairs in turn; `episode=` keeps each whole."""
    one_by_one = PredictionBuffer(100, holdout_every=3)
    order = [e for step in range(max(LENGTHS)) for e, n in enumerate(LENGTHS) if step < n]
    for e in order:
        one_by_one.add(_rows(1, e)[0], e, episode=e)
    batched = PredictionBuffer(100, holdout_every=3)
    for e, n in enumerate(LENGTHS):
        batched.add(_rows(n, e), np.full(n, e), episode=e)
    for buf in (one_by_one, batched):
        train, held = _parts(buf)
        assert held == {2: 5, 5: 6, 8: 1}
        assert set(train).isdisjoint(held) and sum(train.values()) == sum(LENGTHS) - 12
        # each pair is filed under the episode it came from
        np.testing.assert_array_equal(buf.training()[0][:, 0].numpy(), buf.episodes())
        # and all_pairs (training, then held out) lines up with all_episodes
        obs, _ = buf.all_pairs()
        np.testing.assert_array_equal(obs[:, 0], buf.all_episodes())


def test_unmarked_pairs_and_bad_episodes():
    buf = PredictionBuffer(10)
    buf.add(_rows(3, 0.0), np.zeros(3, dtype=int))
    assert buf.episodes().tolist() == [-1, -1, -1]  # outside any episode
    with pytest.raises(ValueError, match="episode must be an integer >= 0"):
        buf.add(_rows(1, 0.0)[0], 0, episode=-1)
    with pytest.raises(ValueError, match="held_capacity"):
        PredictionBuffer(10, held_capacity=0)


def test_collected_matches_are_held_out_whole(phrl_bundle):
    data = collect_pairs(phrl_bundle, ["random"], 3, seed=5, cfg=SHORT)
    train, held = _parts(data)
    # three matches, so one in three is held out: the one numbered 2, all of its pairs (the
    # seed's permutation decides which match gets that number)
    assert list(held) == [2] and sorted(train) == [0, 1]
    assert data.n_held_out == held[2] and len(data) == train[0] + train[1]


def test_collected_windows_start_at_every_step_with_stride_1(phrl_bundle):
    # overlapping windows: T_p times the pairs of the default, less the ends cut off
    sparse = collect_pairs(phrl_bundle, ["random"], 2, seed=5, cfg=SHORT)
    dense = collect_pairs(phrl_bundle, ["random"], 2, seed=5, cfg=SHORT, stride=1)
    n_sparse = len(sparse) + sparse.n_held_out
    n_dense = len(dense) + dense.n_held_out
    assert n_sparse > 0 and 20 * n_sparse < n_dense <= 30 * (n_sparse + 2)
    for bad in (0, 31, 1.5):
        with pytest.raises(ValueError, match="stride"):
            collect_pairs(phrl_bundle, ["random"], 1, cfg=SHORT, stride=bad)


# --- early stopping and weight decay -------------------------------------------------------
def _linear() -> nn.Linear:
    """A zero-initialised linear predictor: every zone at 1/36 to start with (skip_init
    leaves torch's global RNG alone)."""
    model = nn.utils.skip_init(nn.Linear, 40, 36)
    nn.init.zeros_(model.weight)
    nn.init.zeros_(model.bias)
    return model


def _one_zone_data(held_labels: list[int]) -> PredictionBuffer:
    """Episode 0 trains: 16 pairs, label 0; episode 1 is held out with `held_labels`. Every
    observation is the same, so training only moves the predictor towards zone 0."""
    buf = PredictionBuffer(64, holdout_every=2)
    row = np.zeros(40, dtype=np.float32)
    row[0] = 1.0
    buf.add(np.tile(row, (16, 1)), np.zeros(16, dtype=int), episode=0)
    buf.add(np.tile(row, (len(held_labels), 1)), np.array(held_labels), episode=1)
    return buf


def test_early_stopping_stops_when_held_out_loss_only_rises():
    data = _one_zone_data([1] * 8)  # held out: zone 1, which training makes less likely
    model = _linear()
    adapt = AdaptConfig(epochs=50, batch=16, lr=0.05, weight_decay=0.0, patience=3)
    history = fit_predictor(model, data, adapt)
    # the first epoch is the best of those trained; three more without a new best end it
    assert (history.epochs_run, history.best_epoch) == (4, 1)
    losses = history.held_losses
    assert len(losses) == 5 and all(b > a for a, b in zip(losses[:-1], losses[1:], strict=True))
    assert losses[0] == pytest.approx(np.log(36))  # the zero init: 1/36 on every zone
    restored = evaluate_predictor(model, *data.held_out())["loss"]
    assert restored == pytest.approx(losses[1], abs=1e-7)


def test_early_stopping_restores_the_best_epoch():
    """Held out: zone 0 and zone 1 half each, so the loss falls while p(zone 0) < 1/2 and
    rises after; training stops `patience` epochs past the best and goes back to it."""
    data = _one_zone_data([0] * 4 + [1] * 4)
    model = _linear()
    adapt = AdaptConfig(epochs=200, batch=16, lr=0.05, weight_decay=0.0, patience=4)
    history = fit_predictor(model, data, adapt)
    losses = history.held_losses
    assert history.best_epoch > 0 and history.epochs_run == history.best_epoch + 4 < 200
    assert losses[history.best_epoch] == min(losses) < losses[0] and losses[-1] > min(losses)
    restored = evaluate_predictor(model, *data.held_out())["loss"]
    assert restored == pytest.approx(losses[history.best_epoch], abs=1e-7)


def test_weight_decay_reaches_the_optimizer():
    adapt = AdaptConfig(lr=2e-3, weight_decay=0.01)
    group = predictor_optimizer(_linear(), adapt).param_groups[0]
    assert (group["lr"], group["weight_decay"]) == (2e-3, 0.01)
    # inputs 1..39 are always 0, so only the decay moves their weights: towards 0
    shrunk = {}
    for decay in (0.0, 0.1):
        model = _linear()
        with torch.no_grad():
            model.weight.fill_(0.5)
        fit_predictor(model, _one_zone_data([0]), AdaptConfig(epochs=5, batch=16, lr=0.01,
                                                               weight_decay=decay))  # fmt: skip
        shrunk[decay] = float(model.weight.detach()[:, 1:].abs().max())
    assert shrunk[0.0] == 0.5 and shrunk[0.1] < 0.5


def test_train_predictor_reports_the_epoch_it_kept():
    data = _one_zone_data([3] * 8)  # nothing in training predicts zone 3: the loss rises
    state, metrics = train_predictor("nn", data, AdaptConfig(epochs=10, batch=16, patience=2))
    assert (metrics["held_out_pairs"], metrics["held_out_episodes"]) == (8, 1)
    assert (metrics["best_epoch"], metrics["epochs_run"]) == (1, 3)
    assert metrics["before_loss"] < metrics["after_loss"]  # reported, not hidden
    model = NNPredictor(0)
    model.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
    assert evaluate_predictor(model, *data.held_out())["loss"] == metrics["after_loss"]


def test_without_held_out_pairs_every_epoch_runs(caplog):
    data = PredictionBuffer(64, holdout_every=2)
    data.add(np.zeros((16, 40), dtype=np.float32), np.zeros(16, dtype=int), episode=0)
    history = fit_predictor(_linear(), data, AdaptConfig(epochs=7, batch=16, patience=1))
    assert (history.epochs_run, history.best_epoch, history.held_losses) == (7, 7, ())
    assert "without early stopping" in caplog.text


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("epochs", -1, "epochs must be an integer >= 0"),
        ("epochs", 2.5, "epochs must be an integer >= 0"),
        ("batch", 0, "batch must be an integer >= 1"),
        ("patience", 0, "patience must be an integer >= 1"),
        ("patience", True, "patience must be an integer >= 1"),
        ("lr", 0.0, "lr must be finite and > 0"),
        ("lr", float("nan"), "lr must be finite and > 0"),
        ("weight_decay", -1e-4, "weight_decay must be finite and >= 0"),
        ("weight_decay", float("inf"), "weight_decay must be finite and >= 0"),
        ("weight_decay", "1e-4", "weight_decay must be a number"),
        ("seed", 1.0, "seed must be an integer"),
    ],
)
def test_bad_adapt_config_values_are_refused(field, value, message):
    with pytest.raises(ValueError, match=f"AdaptConfig.{message}"):
        AdaptConfig(**{field: value})


def test_adapt_config_defaults():
    adapt = AdaptConfig()
    assert (adapt.weight_decay, adapt.patience, adapt.epochs) == (1e-4, 5, 30)


# --- the baselines -----------------------------------------------------------------------------
def _ball(x_m: float, y_m: float, vx_mps: float = 0.0, vy_mps: float = 0.0) -> np.ndarray:
    """An observation row with the ball at (x, y) moving at (vx, vy), normalised as the
    arena's observations are; the robots' values are left at 0."""
    row = np.zeros(40, dtype=np.float32)
    row[:4] = [x_m / POS_NORM_M, y_m / POS_NORM_M, vx_mps / DEFAULT_MAX_SPEED_MPS,
               vy_mps / DEFAULT_MAX_SPEED_MPS]  # fmt: skip
    return row


def _zone(x_m: float, y_m: float) -> int:
    return int(zone_label(np.array([x_m, y_m]), CFG))


def test_a_ball_at_rest_stays_in_its_zone_for_both_baselines():
    rows = np.stack([_ball(-0.1, 0.12), _ball(0.6, -0.5)])
    labels = np.array([_zone(-0.1, 0.12), _zone(0.6, -0.5)])
    assert labels.tolist() == [15, 30]  # columns 2 and 5, rows 3 and 0
    np.testing.assert_allclose(ball_extrapolation(rows, CFG, t_p=30), [[-0.1, 0.12], [0.6, -0.5]],
                               atol=1e-7)  # fmt: skip
    assert baseline_accuracies(rows, labels, cfg=CFG, t_p=30) == {
        "persistence_top1": 1.0, "persistence_top2": 1.0, "decel_top1": 1.0, "decel_top2": 1.0,
    }  # fmt: skip


def test_a_fast_ball_across_a_border_is_found_by_deceleration_only():
    # 0.6 m/s along +x for 30 steps (0.75 s) at 0.14 m/s^2: 0.6 * 0.75 - 0.07 * 0.75^2 m
    travel = 0.6 * 0.75 - 0.5 * 0.14 * 0.75**2
    assert travel == pytest.approx(0.410625)
    row = _ball(-0.1, 0.12, vx_mps=0.6)
    end = ball_extrapolation(row, CFG, t_p=30)
    np.testing.assert_allclose(end, [-0.1 + travel, 0.12], atol=1e-6)
    label = np.array([_zone(-0.1 + travel, 0.12)])
    assert label.tolist() == [27]  # column 4 (it started in column 2), row 3
    # persistence ranks zone 15, then 16 (the border at y = 0.217 m is the closest)
    assert baseline_accuracies(row[None], label, cfg=CFG, t_p=30) == {
        "persistence_top1": 0.0, "persistence_top2": 0.0, "decel_top1": 1.0, "decel_top2": 1.0,
    }  # fmt: skip


def test_top2_is_the_zone_across_the_nearest_border():
    # at rest 1 cm left of the x = 0 border (columns 2 | 3); a robot then moves it across
    # that border (zone 21), or a row down (zone 14), which neither ranks
    rows = np.stack([_ball(-0.01, 0.12), _ball(-0.01, 0.12)])
    labels = np.array([_zone(0.01, 0.12), _zone(-0.01, 0.12 - 0.2)])
    assert labels.tolist() == [21, 14]
    assert baseline_accuracies(rows, labels, cfg=CFG, t_p=30) == {
        "persistence_top1": 0.0, "persistence_top2": 0.5, "decel_top1": 0.0, "decel_top2": 0.5,
    }  # fmt: skip


def test_a_slow_ball_stops_and_a_fast_one_is_held_at_the_wall():
    # 0.1 m/s stops after (0.1 - 0.01) / 0.14 s, before T_p is up
    stop_s = 0.09 / 0.14
    slow = ball_extrapolation(_ball(0.0, 0.0, vy_mps=0.1), CFG, t_p=30)
    np.testing.assert_allclose(slow, [0.0, 0.1 * stop_s - 0.07 * stop_s**2], atol=1e-6)
    # 1.4 m/s towards the opponent's goal line from x = 0.6 m would go 1 m: it stops at 0.75
    fast = ball_extrapolation(_ball(0.6, 0.3, vx_mps=1.4), CFG, t_p=30)
    np.testing.assert_allclose(fast, [0.75, 0.3], atol=1e-6)
    assert _zone(*fast) == 5 * 6 + 4


@pytest.mark.parametrize("speed_mps", [0.3, 0.8, 1.2])
def test_deceleration_follows_a_ball_rolling_in_the_arena(speed_mps):
    """The arena's ball rolls at a constant deceleration: released, left to roll for 10
    steps, then extrapolated 30 steps from its (finite-difference) velocity, it lands within
    1.5 mm of where the physics puts it (the difference's half step: 0.14 x 0.0125 x 0.75 m)."""
    physics = Physics(CFG)
    robots = np.array([[-0.6, -0.55, 0], [-0.6, 0.55, 0], [-0.65, 0, 0], [0.6, -0.55, 0],
                       [0.6, 0.55, 0], [0.65, 0, 0]])  # fmt: skip
    physics.place(np.array([-0.5, -0.3]), robots, np.array([0.8, 0.6]) * speed_mps)
    track = [physics.read()[0, :2].copy()]
    for _ in range(40):
        physics.step(np.zeros((6, 2)))
        track.append(physics.read()[0, :2].copy())
    velocity = (track[10] - track[9]) / CFG.dt_s
    row = _ball(*track[10], *velocity)
    error_m = np.linalg.norm(ball_extrapolation(row, CFG, t_p=30) - track[40])
    assert error_m < 1.5e-3


def test_adapt_coach_reports_the_baselines_beside_the_predictor(phrl_bundle, tmp_path):
    _, record = adapt_coach(phrl_bundle, tmp_path / "nn", opponents=["random"], matches=2,
                            coach="nn", adapt=AdaptConfig(epochs=2), cfg=SHORT)  # fmt: skip
    assert record["held_out_episodes"] == 1 and record["held_out_pairs"] > 0
    for name in ("persistence", "decel", "after"):
        assert 0 <= record[f"{name}_top1"] <= record[f"{name}_top2"] <= 1
    assert record["after_loss"] <= record["before_loss"]
    assert (record["weight_decay"], record["patience"]) == (1e-4, 5)
