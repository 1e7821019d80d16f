"""MADDPG / MATD3: the update's arithmetic on tiny tensors with exact values, and training."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from agents.bundle import validate_bundle
from agents.marl.algo import (
    AlgoConfig,
    Learner,
    bc_loss,
    noise_std,
    smooth_target_actions,
    soft_update,
    td_target,
)
from agents.marl.buffer import ReplayBuffer
from agents.marl.networks import BatchedMLP
from agents.marl.train import TrainConfig, Trainer
from agents.play import play_match
from agents.registry import make_team
from arena.config import ArenaConfig


def test_noise_decays_linearly_to_its_floor():
    kw = {"start": 0.2, "decay": 5e-7, "minimum": 0.05}
    assert noise_std(0, **kw) == 0.2
    assert noise_std(100_000, **kw) == pytest.approx(0.15, abs=1e-15)
    assert noise_std(290_000, **kw) == pytest.approx(0.055, abs=1e-15)
    assert noise_std(300_000, **kw) == pytest.approx(0.05, abs=1e-15)
    assert noise_std(300_001, **kw) == 0.05 == noise_std(10**7, **kw)


def test_td_target_bootstraps_except_from_terminal_states():
    out = td_target(
        torch.tensor([1.0, -2.0]), torch.tensor([3.0, 4.0]), torch.tensor([0.0, 1.0]), 0.95
    )
    torch.testing.assert_close(out, torch.tensor([1.0 + 0.95 * 3.0, -2.0]))


def test_target_smoothing_clips_the_noise_then_the_action():
    out = smooth_target_actions(
        torch.tensor([0.9, -0.2, 0.0, 0.3]), torch.tensor([0.7, -0.1, -0.6, 0.1]), clip=0.5
    )
    torch.testing.assert_close(out, torch.tensor([1.0, -0.3, -0.5, 0.4]))


def test_soft_update_moves_targets_by_tau():
    gen = torch.Generator().manual_seed(0)
    target, source = (BatchedMLP(2, [3, 4, 1], tanh_out=False, generator=gen) for _ in range(2))
    with torch.no_grad():
        for p in target.parameters():
            p.fill_(0.0)
        for p in source.parameters():
            p.fill_(1.0)
    soft_update(target, source, 0.01)
    soft_update(target, source, 0.01)
    for p in target.parameters():
        torch.testing.assert_close(p, torch.full_like(p, 0.01 + 0.99 * 0.01))


def _constant_critics(learner: Learner, online: float, targets: list[float]) -> None:
    """Every critic outputs its last bias: weights and hidden biases zeroed."""
    with torch.no_grad():
        for net in (learner.critic, learner.critic_target):
            for w in net.weights:
                w.zero_()
            for b in net.biases:
                b.zero_()
        learner.critic.biases[-1].fill_(online)
        for k, value in enumerate(targets):
            learner.critic_target.biases[-1][k].fill_(value)


def _batch(n: int = 4, *, reward: float = 1.0, done: float = 0.0) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(1)
    return {
        "obs": torch.rand(n, 3, 40, generator=gen),
        "actions": torch.rand(n, 3, 2, generator=gen) * 2 - 1,
        "rewards": torch.full((n, 3), reward),
        "next_obs": torch.rand(n, 3, 40, generator=gen),
        "done": torch.full((n,), done),
    }


def test_maddpg_critic_loss_is_the_td_error_of_its_own_target():
    learner = Learner(AlgoConfig(algo="maddpg"), seed=0)
    _constant_critics(learner, 0.0, [2.0, 2.0, 2.0])
    loss = learner.update(_batch())["critic_loss"]
    assert loss == pytest.approx((1.0 + 0.95 * 2.0) ** 2, rel=1e-6)  # (r + gamma Q' - Q)^2
    learner = Learner(AlgoConfig(algo="maddpg"), seed=0)
    _constant_critics(learner, 0.0, [2.0, 2.0, 2.0])
    assert learner.update(_batch(done=1.0))["critic_loss"] == pytest.approx(1.0, rel=1e-6)


def test_matd3_bootstraps_from_the_smaller_twin():
    learner = Learner(AlgoConfig(algo="matd3"), seed=0)
    assert learner.n_critics == 6
    # Q1 targets 2, Q2 targets 1 for every robot: the minimum, 1, is used by both twins
    _constant_critics(learner, 0.0, [2.0, 2.0, 2.0, 1.0, 1.0, 1.0])
    loss = learner.update(_batch())["critic_loss"]
    assert loss == pytest.approx((1.0 + 0.95 * 1.0) ** 2, rel=1e-6)


def _params(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in net.parameters()]


def _same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_matd3_delays_the_actor_and_target_updates():
    learner = Learner(AlgoConfig(algo="matd3", policy_delay=2), seed=0)
    seen = []
    for _ in range(4):
        actor, target = _params(learner.actor), _params(learner.critic_target)
        out = learner.update(_batch())
        seen.append((not _same(actor, _params(learner.actor)), "actor_loss" in out,
                     not _same(target, _params(learner.critic_target))))  # fmt: skip
    assert seen == [(True, True, True), (False, False, False)] * 2
    maddpg = Learner(AlgoConfig(algo="maddpg"), seed=0)
    assert all("actor_loss" in maddpg.update(_batch()) for _ in range(3))  # every update


def test_the_actor_step_ascends_each_robot_s_own_critic():
    learner = Learner(AlgoConfig(algo="maddpg", actor_lr=1e-2), seed=3)
    batch = _batch(64)
    obs = batch["obs"].permute(1, 0, 2)
    before = learner._critic_q1(_own_actions(learner, obs, batch)).mean().item()
    for _ in range(20):
        learner._actor_step(obs, batch["actions"].permute(1, 0, 2))
    after = learner._critic_q1(_own_actions(learner, obs, batch)).mean().item()
    assert after > before


def _own_actions(learner: Learner, obs: torch.Tensor, batch: dict) -> torch.Tensor:
    with torch.no_grad():
        mine = learner.actor(obs)
        joint = batch["actions"].permute(1, 0, 2).unsqueeze(0).repeat(3, 1, 1, 1)
        for k in range(3):
            joint[k, k] = mine[k]
        flat_obs = obs.permute(1, 0, 2).reshape(1, obs.shape[1], -1).expand(3, -1, -1)
        flat_act = joint.permute(0, 2, 1, 3).reshape(3, obs.shape[1], -1)
        return torch.cat([flat_obs, flat_act], dim=-1)


def test_the_buffer_is_a_ring_and_samples_what_was_stored():
    buffer = ReplayBuffer(3)
    for i in range(5):
        buffer.add(np.full((3, 40), i), np.zeros((3, 2)), np.full(3, i), np.zeros((3, 40)), i == 4)
    assert len(buffer) == 3
    assert sorted(buffer.rewards[:, 0].tolist()) == [2.0, 3.0, 4.0]  # the oldest two gone
    batch = buffer.sample(50, np.random.default_rng(0))
    assert batch["obs"].shape == (50, 3, 40) and batch["done"].shape == (50,)
    assert set(batch["rewards"][:, 0].tolist()) <= {2.0, 3.0, 4.0}
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(2).sample(1, np.random.default_rng(0))


def test_a_learner_restored_from_its_state_continues_identically():
    rng = np.random.default_rng(0)
    a = Learner(AlgoConfig(algo="matd3", batch_size=8), seed=5)
    a.update(_batch(8))
    tensors, meta = a.state()
    b = Learner(AlgoConfig(algo="matd3", batch_size=8), seed=99)
    b.load_state(tensors, meta)
    out_a, out_b = a.update(_batch(8)), b.update(_batch(8))
    assert out_a == out_b
    obs = rng.standard_normal((3, 40)).astype(np.float32)
    np.testing.assert_array_equal(a.act(obs, noise=0.0, rng=rng), b.act(obs, noise=0.0, rng=rng))


def test_bad_settings_are_clear_errors():
    with pytest.raises(ValueError, match="unknown algorithm"):
        AlgoConfig(algo="ppo")
    with pytest.raises(ValueError, match="gamma and tau"):
        AlgoConfig(gamma=1.5)
    with pytest.raises(ValueError, match="unknown opponent"):
        TrainConfig(opponent="champion")


@pytest.mark.slow
def test_a_short_run_writes_a_bundle_that_validates_plays_and_resumes(tmp_path):
    cfg = TrainConfig(
        algo=AlgoConfig(algo="matd3", batch_size=64),
        steps=600,
        warmup_steps=200,
        log_every=100,
        eval_every=300,
        eval_matches=2,
        checkpoint_every=300,
        opponent="mixed",
    )
    out = tmp_path / "smoke"
    Trainer(cfg, out, name="smoke").run()
    bundle = validate_bundle(out)
    assert bundle.manifest.kind == "mlp" and bundle.manifest.training["env_steps"] == 600
    assert bundle.manifest.version == "1.0.0"
    report = play_match(make_team(out), make_team("random"), cfg=ArenaConfig(match_steps=300))
    assert report.steps == 300 and report.faults == {"blue": 0, "yellow": 0}
    metrics = (out / "training" / "metrics.csv").read_text().splitlines()
    assert metrics[0].startswith("step,") and len(metrics) == 1 + 6
    evals = (out / "training" / "eval.csv").read_text().splitlines()
    # two evaluations (at 300 and at the end), each against scripted, chase and random
    assert evals[0].startswith("step,opponent,matches,")
    assert [row.split(",")[:3] for row in evals[1:]] == [
        ["300", "scripted", "2"], ["300", "chase", "2"], ["300", "random", "2"],
        ["600", "scripted", "2"], ["600", "chase", "2"], ["600", "random", "2"],
    ]  # fmt: skip
    # the best evaluated policy is a bundle of its own, with the evaluation that chose it
    best = validate_bundle(out / "training" / "best").manifest.training
    assert best["selected_step"] in (300, 600) and best["env_steps"] == best["selected_step"]
    assert set(best["evaluation"]) == {"scripted", "chase", "random"}
    resumed = Trainer.resume(out, steps=800, opponent="random")
    assert resumed.step == 600 and resumed.learner.updates > 0
    resumed.run()
    training = validate_bundle(out).manifest.training
    assert training["env_steps"] == 800 and training["opponent"] == "random"
    assert dataclasses.replace(cfg, steps=800, opponent="random") == resumed.cfg
    # the curriculum is on record: each stage with its range, opponent and command
    stages = [(s["from_step"], s["to_step"], s["opponent"]) for s in training["stages"]]
    assert stages == [(0, 600, "mixed"), (600, 800, "random")]
    assert training["stages"][1]["command"] == (
        "vsss train matd3 --steps 800 --seed 0 --opponent random --warmup 200 --eval-every 300 "
        "--eval-matches 2 --out smoke --resume"
    )
    assert training["command"] == training["stages"][0]["command"]
    assert "--resume" not in training["command"]
    assert validate_bundle(out).manifest.version == "1.1.0"  # new weights, new version
    with pytest.raises(ValueError, match="already at step 800"):
        Trainer.resume(out, steps=700)


def test_an_eval_record_from_before_the_opponent_column_is_upgraded_in_place(tmp_path):
    from agents.marl.train import EVAL_FIELDS, upgrade_record_header

    path = tmp_path / "eval.csv"
    path.write_text("step,matches,wins,draws,losses,goals_for,goals_against\n100,20,0,1,19,0,90\n")
    upgrade_record_header(path, EVAL_FIELDS)
    lines = path.read_text().splitlines()
    assert lines == [",".join(EVAL_FIELDS), "100,scripted,20,0,1,19,0,90"]


def test_the_action_regulariser_alone_pulls_the_actor_out_of_saturation():
    batch = _batch(32)
    obs = batch["obs"].permute(1, 0, 2)
    actions = batch["actions"].permute(1, 0, 2)
    for reg, shrinks in ((0.0, False), (1e-3, True)):
        learner = Learner(AlgoConfig(algo="maddpg", actor_lr=1e-2, action_reg=reg), seed=4)
        _constant_critics(learner, 0.0, [0.0, 0.0, 0.0])  # Q ignores the actions entirely
        with torch.no_grad():
            learner.actor.biases[-1].fill_(5.0)  # deep in tanh saturation
        before = learner.actor.pre_activation(obs).abs().mean().item()
        params = _params(learner.actor)
        for _ in range(5):
            learner._actor_step(obs, actions)
        after = learner.actor.pre_activation(obs).abs().mean().item()
        assert (after < before) is shrinks
        assert _same(params, _params(learner.actor)) is not shrinks  # no gradient without it


def test_behaviour_cloning_counts_only_demonstrations_the_critic_prefers():
    actions = torch.tensor([[[0.5, 0.0], [0.0, 0.0]]])  # one robot, two samples
    demo = torch.tensor([[[0.0, 0.0], [1.0, -1.0]]])
    q_demo = torch.tensor([[[2.0], [0.0]]])
    q_actor = torch.tensor([[[1.0], [1.0]]])
    # without the filter: mean of 0.25 and 2.0
    torch.testing.assert_close(bc_loss(actions, demo, q_demo, q_actor, q_filter=False),
                               torch.tensor([1.125]))  # fmt: skip
    # with it, only the first sample (Q 2 > 1) counts, over both samples: 0.25 / 2
    torch.testing.assert_close(bc_loss(actions, demo, q_demo, q_actor, q_filter=True),
                               torch.tensor([0.125]))  # fmt: skip


def test_demonstrations_join_the_critic_batch_and_pull_the_actor_toward_them():
    cfg = AlgoConfig(algo="maddpg", actor_lr=1e-2, bc_weight=1.0, q_filter=False)
    learner = Learner(cfg, seed=5)
    _constant_critics(learner, 0.0, [2.0, 2.0, 2.0])
    demo = _batch(8, reward=3.0)
    demo["actions"] = torch.full((8, 3, 2), 0.5)
    out = learner.update(_batch(8), demo)
    # half the samples have r = 1, half r = 3, all with target Q' = 2 and Q = 0
    expected = ((1.0 + 0.95 * 2.0) ** 2 + (3.0 + 0.95 * 2.0) ** 2) / 2
    assert out["critic_loss"] == pytest.approx(expected, rel=1e-6)
    assert out["bc_loss"] > 0
    obs = demo["obs"].permute(1, 0, 2)
    gap = lambda: (learner.actor(obs) - 0.5).pow(2).mean().item()  # noqa: E731
    before = gap()
    for _ in range(30):
        learner.update(_batch(8), demo)
    assert gap() < before / 2
    # without demonstrations there is no bc term at all
    assert "bc_loss" not in Learner(cfg, seed=5).update(_batch(8))


def test_the_actor_may_be_wider_than_the_critic():
    learner = Learner(AlgoConfig(hidden=16, actor_hidden=32), seed=0)
    assert learner.actor.sizes == [40, 32, 32, 2] and learner.critic.sizes == [126, 16, 16, 1]
    with pytest.raises(ValueError, match="must not be negative"):
        AlgoConfig(bc_weight=-1.0)
    with pytest.raises(ValueError, match="demo_batch"):
        TrainConfig(demo_steps=10, demo_batch=0)


def test_demonstrations_are_the_scripted_team_and_the_same_on_every_collection(tmp_path):
    cfg = TrainConfig(steps=100, seed=3, demo_steps=150, demo_noise=0.0, opponent="random")
    first = Trainer(cfg, tmp_path / "a", name="a")
    rng_state = first.rng.bit_generator.state
    demos = first._collect_demos()
    assert len(demos) == 150 and first.rng.bit_generator.state == rng_state
    again = Trainer(cfg, tmp_path / "b", name="b")._collect_demos()
    assert np.array_equal(demos.obs, again.obs) and np.array_equal(demos.actions, again.actions)
    # with no noise the stored actions are the scripted team's own commands
    from agents.base import TeamOpponent
    from agents.registry import make_builtin

    rng = np.random.default_rng([3, 1])
    observations, _ = first.env.reset(seed=int(rng.integers(2**31)))
    guide = TeamOpponent(make_builtin("scripted"))
    guide.reset(int(rng.integers(2**31)))
    obs = np.stack([observations[a] for a in ("blue_0", "blue_1", "blue_2")])
    assert np.array_equal(demos.obs[0], obs)
    expected = np.clip(guide("blue", obs, first.env.match.state), -1, 1).astype(np.float32)
    assert np.array_equal(demos.actions[0], expected) and np.abs(expected).max() > 0.1
    # the run's command names every option that differs from its default
    assert first.command() == (
        "vsss train maddpg --steps 100 --seed 3 --opponent random --demo-steps 150 "
        "--demo-noise 0.0 --out a"
    )
