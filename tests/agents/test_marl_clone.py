"""DAgger cloning (agents.marl.imitate), and the trainer starting from a clone in the
evaluated game (`--arena match`, `--init`, the critic warm-up, TD3+BC)."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
import torch

from agents.bundle import validate_bundle
from agents.marl.algo import AlgoConfig, Learner
from agents.marl.imitate import DATA_KEYS, CloneConfig, Cloner, data_path, load_data
from agents.marl.opponents import VectorOpponent
from agents.marl.train import TrainConfig, Trainer, init_layers
from agents.registry import make_team
from arena.config import ArenaConfig, Mode
from arena.variation import profile
from arena.vector import VsssVectorEnv

TINY = CloneConfig(expert="chase", opponents=("random", "still"), iterations=2, matches=2,
                   match_steps=120, eval_matches=2, hidden=16, epochs=1.0)  # fmt: skip


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    out = tmp_path_factory.mktemp("clone") / "tiny"
    cloner = Cloner(TINY, out, name="tiny")
    cloner.run()
    return out, cloner


def test_a_clone_run_writes_a_valid_bundle_its_curve_and_its_data(clone):
    out, cloner = clone
    manifest = validate_bundle(out).manifest
    assert manifest.kind == "mlp" and manifest.training["method"] == "dagger"
    assert manifest.training["command"].startswith("vsss train clone --expert chase --seed 0")
    with (out / "training" / "clone.csv").open() as f:
        rows = list(csv.DictReader(f))
    # two iterations, each evaluated against the three default evaluation opponents
    assert [(r["iteration"], r["opponent"]) for r in rows] == [
        (str(i), name) for i in range(2) for name in ("scripted", "chase", "random")
    ]
    assert [r["driver"] for r in rows[::3]] == ["expert", "student"]
    assert rows[0]["holdout_mse"] == "nan" and float(rows[3]["holdout_mse"]) >= 0
    # two rounds of 2 matches x 120 steps, every transition kept
    data = load_data(data_path(out))
    assert data_path(out) == out.parent / "tiny.data.npz"
    assert set(data) == set(DATA_KEYS) and len(data["obs"]) == 2 * 2 * 120 == len(cloner.data)
    assert data["obs"].shape[1:] == (3, 40) and data["labels"].shape[1:] == (3, 2)


def test_the_expert_drives_the_first_round_and_the_student_the_next(clone):
    _, cloner = clone
    data = cloner.data.arrays
    first, second = slice(0, 240), slice(240, 480)
    # noise 0.1 on the expert's own commands in round 0: the applied actions are the labels
    # plus clipped noise; in round 1 the student drove, and its actions are not the expert's
    noise = data["actions"][first] - data["labels"][first]
    assert 0.05 < noise.std() < 0.15
    assert np.abs(data["actions"][second] - data["labels"][second]).mean() > noise.std()
    # the chase expert labels every state with its own commands: full speed toward the ball
    assert np.abs(data["labels"]).max() <= 1.0 and np.abs(data["labels"]).mean() > 0.3


def test_the_command_names_only_options_the_cli_has(tmp_path):
    cfg = dataclasses.replace(TINY, lr=3e-4, batch_size=64, eval_opponents=("random",))
    command = Cloner(cfg, tmp_path / "c", name="c").command()
    assert command == (
        "vsss train clone --expert chase --seed 0 --opponents random,still --iterations 2 "
        "--matches 2 --hidden 16 --epochs 1.0 --eval-matches 2 --out c"
    )


def test_clone_config_refuses_bad_values():
    for bad in ({"iterations": 0}, {"beta": 1.5}, {"epochs": 0.0}, {"noise": -1.0},
                {"opponents": ()}, {"variation": "wild"}, {"features": "polar"}):  # fmt: skip
        with pytest.raises(ValueError):
            CloneConfig(**bad)


def test_vector_opponent_plays_a_pool_and_either_side():
    n = 4
    env = VsssVectorEnv(num_envs=n, cfg=ArenaConfig(match_steps=50))
    obs, _ = env.reset(seed=3)
    blue = VectorOpponent("", n, pool=("chase", "still"), side="blue")
    blue.start([11, 12, 13, 14])
    states = [env.state(i) for i in range(n)]
    actions = blue.act(obs[:, :3], states)
    for i in range(n):
        team = ("chase", "still")[int(blue.playing[i])]
        if team == "still":
            assert not actions[i].any()
        else:  # chase, in blue's frame: as the team itself acts for blue
            from agents.base import TeamObservation

            seen = states[i].in_frame("blue")
            expected = make_team("chase").act(
                TeamObservation(side="blue", step=0, obs=obs[i, :3], state=seen)
            )
            np.testing.assert_array_equal(actions[i], expected)


def test_init_starts_the_learner_from_the_clone_and_its_data_are_the_demonstrations(clone):
    out, cloner = clone
    cfg = TrainConfig(algo=AlgoConfig(algo="matd3", batch_size=64, actor_hidden=16,
                                      features="egocentric", bc_weight=1.0, q_filter=False,
                                      td3bc_alpha=2.5),
                      steps=300, warmup_steps=0, eval_every=0, opponent="random",
                      init=str(out), critic_warmup=20, envs=2, arena="match",
                      update_every=1)  # fmt: skip
    trainer = ShortMatchTrainer(cfg, out.parent / "ft", name="ft")
    layers = init_layers(out, "egocentric")
    actor = trainer.learner.actor
    assert actor.features == "egocentric" and layers[0][0].shape[1] == 40 + 23
    for (w, b), pw, pb in zip(layers, actor.weights, actor.biases, strict=True):
        np.testing.assert_array_equal(pw.detach().numpy(), w.astype(np.float32))
        np.testing.assert_array_equal(pb.detach().numpy(), b.astype(np.float32))
    before = [p.detach().clone() for p in trainer.learner.actor.parameters()]
    trainer.cfg = dataclasses.replace(cfg, steps=64 + 19)  # the critic warm-up only
    trainer.run()
    assert len(trainer.demos) == len(cloner.data)
    assert trainer.learner.updates == 20
    for b, p in zip(before, trainer.learner.actor.parameters(), strict=True):
        assert torch.equal(b, p)  # the actors waited for the critic
    trainer.cfg = cfg
    trainer.run()
    assert trainer.learner.updates > 20
    moved = any(not torch.equal(b, p) for b, p in
                zip(before, trainer.learner.actor.parameters(), strict=True))  # fmt: skip
    assert moved


def test_init_refuses_what_it_cannot_start_from(tmp_path, clone):
    out, _ = clone
    with pytest.raises(ValueError, match="not a bundle directory"):
        TrainConfig(init=str(tmp_path))
    ego = AlgoConfig(features="egocentric")
    with pytest.raises(ValueError, match="16"):  # a 64-wide learner for 16-wide actors
        Trainer(TrainConfig(algo=ego, init=str(out)), tmp_path / "x", name="x")
    with pytest.raises(ValueError, match="egocentric features, the learner's rsoccer"):
        Trainer(TrainConfig(algo=AlgoConfig(actor_hidden=16), init=str(out)), tmp_path / "z",
                name="z")  # fmt: skip
    with pytest.raises(ValueError, match="drop --demo-steps"):
        Trainer(TrainConfig(algo=dataclasses.replace(ego, actor_hidden=16), init=str(out),
                            demo_steps=10), tmp_path / "y", name="y")  # fmt: skip
    with pytest.raises(ValueError, match="arena"):
        TrainConfig(arena="moon")


class ShortMatchTrainer(Trainer):
    """Match mode with short matches, so a tiny run sees whole episodes."""

    train_arena = ArenaConfig(mode=Mode.RSOCCER, match_steps=60)
    match_arena = ArenaConfig(match_steps=80, variation=profile("standard"))


def test_the_match_arena_mixes_rsoccer_matches_and_keeps_goals_terminal_not_done(tmp_path):
    cfg = TrainConfig(algo=AlgoConfig(batch_size=64), steps=8 * 200, warmup_steps=8 * 200,
                      eval_every=0, opponent="still", envs=8, arena="match",
                      rsoccer_share=0.25)  # fmt: skip
    assert cfg.rsoccer_envs() == 2
    trainer = ShortMatchTrainer(cfg, tmp_path, name="mix")
    from agents.marl.collect import vector_transitions

    seen = []
    for t in vector_transitions(trainer):  # the trainer's loop counts the steps
        seen.append(t)
        trainer.step += 1
    matches = {t.match for t in seen}
    assert matches == set(range(8))
    # matches 0..5 play 80-step match-mode games, 6 and 7 rsoccer episodes of up to 60 steps
    ends = {m: [k for k, t in enumerate(t for t in seen if t.match == m) if t.done]
            for m in matches}  # fmt: skip
    for m in range(6):
        assert ends[m][0] == 79
    for m in (6, 7):
        assert ends[m][0] <= 59
    for t in seen:
        if t.goal is not None:
            assert t.terminal  # no bootstrapping across a goal
        assert t.terminal == (t.goal is not None)


def test_the_critic_alone_learns_in_the_warm_up_and_labels_steer_the_cloning():
    learner = Learner(AlgoConfig(batch_size=8, bc_weight=1.0, q_filter=False), seed=0)
    rng = np.random.default_rng(0)

    def batch(n):
        return {"obs": torch.from_numpy(rng.normal(size=(n, 3, 40)).astype(np.float32)),
                "actions": torch.zeros(n, 3, 2), "rewards": torch.ones(n, 3),
                "next_obs": torch.from_numpy(rng.normal(size=(n, 3, 40)).astype(np.float32)),
                "done": torch.zeros(n)}  # fmt: skip

    actor = [p.detach().clone() for p in learner.actor.parameters()]
    critic = [p.detach().clone() for p in learner.critic.parameters()]
    learner.update(batch(8), actor=False)
    assert all(torch.equal(a, p) for a, p in zip(actor, learner.actor.parameters(), strict=True))
    assert not all(torch.equal(c, p) for c, p in
                   zip(critic, learner.critic.parameters(), strict=True))  # fmt: skip
    # cloning toward labels of +1 pulls the actors' outputs up
    demo = batch(64) | {"labels": torch.ones(64, 3, 2)}
    obs = demo["obs"].permute(1, 0, 2)
    start = learner.actor(obs).mean().item()
    for _ in range(30):
        learner.update(batch(8), demo)
    assert learner.actor(obs).mean().item() > start + 0.05


def test_the_training_curve_draws_every_evaluation_opponent(tmp_path):
    from agents.marl.curves import plot_training
    from agents.marl.evaluation import EVAL_FIELDS

    records = tmp_path / "run" / "training"
    records.mkdir(parents=True)
    (records / "metrics.csv").write_text(
        "step,episodes,return,goals_for,goals_against\n100,1,-1.0,0,1\n200,2,0.5,1,0\n"
    )
    rows = [",".join(EVAL_FIELDS)] + [f"{s},{o},4,1,2,1,3,2" for s in (100, 200)
                                      for o in ("scripted", "chase", "random")]  # fmt: skip
    (records / "eval.csv").write_text("\n".join(rows) + "\n")
    (records / "state.json").write_text('{"config": {"arena": "match"}}')
    path = plot_training(tmp_path / "run")
    assert path == records / "curve.png" and path.stat().st_size > 10_000


def test_the_best_checkpoint_is_the_best_on_average_over_the_opponents():
    from agents.marl.evaluation import selection_score

    def result(gf, ga):
        return {"matches": 40, "goals_for": gf, "goals_against": ga}

    order = ("scripted", "chase", "random")
    # the 50k and 75k evaluations of a fine-tuning run (agents/bundles/README.md)
    at_50k = {"scripted": result(1, 76), "chase": result(8, 44), "random": result(37, 1)}
    at_75k = {"scripted": result(3, 80), "chase": result(9, 23), "random": result(48, 4)}
    assert selection_score(at_75k, order) > selection_score(at_50k, order)
    assert selection_score(at_50k, order)[1] > selection_score(at_75k, order)[1]  # scripted
    assert selection_score(at_50k, order)[0] == pytest.approx((-75 - 36 + 36) / 3 / 40)


def test_without_evaluations_the_bundle_is_the_latest_student(tmp_path):
    cfg = dataclasses.replace(TINY, eval_matches=0)
    Cloner(cfg, tmp_path / "c", name="c").run()
    assert validate_bundle(tmp_path / "c").manifest.training["iteration"] == 1
