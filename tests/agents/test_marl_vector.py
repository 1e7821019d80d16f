"""Training with `--envs N` (the vector env): the trainers' bookkeeping per match.

The env's own step-for-step equality with the single env is tests/arena/test_vector.py's;
here each match's transitions, as the trainer collects them, are replayed in the single env
with the same actions: the same observations, rewards, flags and episode boundaries (no
transition across an autoreset, the opponent restarted with the single env's seed).
"""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

from agents.bundle import validate_bundle
from agents.marl.algo import AlgoConfig
from agents.marl.collect import Transition, vector_transitions
from agents.marl.opponents import EpisodeSeeds
from agents.marl.train import BLUE, TrainConfig, Trainer
from agents.phrl.d2 import PredictionBuffer
from agents.phrl.train import PhrlConfig, PhrlTrainer
from arena.config import ArenaConfig, Mode
from arena.env import VsssParallelEnv

SHORT = ArenaConfig(mode=Mode.RSOCCER, match_steps=60)  # episodes of at most 60 steps


class ShortTrainer(Trainer):
    train_arena = SHORT


class ShortPhrlTrainer(PhrlTrainer):
    train_arena = SHORT


def _collect(trainer: Trainer) -> tuple[int, list[Transition]]:
    """The vector env's seed and every transition until `cfg.steps`, counted as `run` does."""
    seed = int(np.random.default_rng(trainer.cfg.seed).integers(2**31))  # the run's first draw
    out = []
    for t in vector_transitions(trainer):
        out.append(t)
        trainer.step += 1
    return seed, out


def _replay(single: Trainer, seed: int, transitions: list[Transition]) -> int:
    """Play one match's transitions' actions in the single env from reset(seed) (then
    reset() at each episode end, as the vector env's stream goes on); asserts each
    transition is the single env's. Returns the episodes that ended."""
    env = single.env

    def first(reset_seed: int | None) -> np.ndarray:
        observations, _ = env.reset(seed=reset_seed)
        obs = np.stack([observations[a] for a in BLUE])
        single.begin_episode(obs)
        return obs

    obs, episodes = first(seed), 0
    for t in transitions:
        np.testing.assert_array_equal(t.obs, obs)
        next_obs, rewards, done, terminal, goal, restart = single._env_step(t.actions)
        np.testing.assert_array_equal(t.next_obs, next_obs)
        np.testing.assert_array_equal(t.rewards, rewards)
        assert (t.terminal, t.done, t.goal) == (terminal, done, goal)
        extras = single.extras(next_obs, done, demo=False, restart=restart)
        assert extras.keys() == t.extras.keys()
        for key, value in extras.items():
            np.testing.assert_array_equal(t.extras[key], value)
        if done:
            episodes += 1
            obs = first(None)
        else:
            obs = next_obs
    return episodes


def test_episode_seeds_are_the_opponent_seeds_the_single_env_gives():
    seen: list[int] = []

    class Spy:
        def reset(self, seed: int) -> None:
            seen.append(seed)

        def __call__(self, team, obs, state):
            return np.zeros((3, 2))

    seeds = EpisodeSeeds(41, 3)
    for i in range(3):
        env = VsssParallelEnv(controlled=BLUE, opponent=Spy())
        seen.clear()
        env.reset(seed=41 + i)
        for _ in range(3):
            env.reset()
        assert seen == [seeds.next(i) for _ in range(4)]


@pytest.mark.parametrize("opponent", ["random", "scripted", "mixed"])
def test_each_match_collects_the_single_env_s_episodes(tmp_path, opponent):
    # warm-up actions throughout: random, and recorded in the transitions to replay them
    cfg = TrainConfig(steps=3 * 130 + 1, warmup_steps=10_000, opponent=opponent, envs=3, seed=5)
    trainer = ShortTrainer(cfg, tmp_path / "v", name="v")
    seed, transitions = _collect(trainer)
    assert len(transitions) == cfg.steps  # the last vector step gives only what was wanted
    by_match = [[t for t in transitions if t.match == i] for i in range(3)]
    assert [len(m) for m in by_match] == [131, 130, 130]
    for i, match in enumerate(by_match):
        single = ShortTrainer(dataclasses.replace(cfg, envs=1), tmp_path / f"s{i}", name="s")
        # at least two episode ends in 130 steps of 60-step episodes: no transition is lost or
        # made up across the autoresets, and the opponent restarts as the single env's does
        assert _replay(single, seed + i, match) >= 2
    if opponent == "scripted":  # goals: terminal transitions, as well as the clock's ends
        assert any(t.terminal for t in transitions)
    assert any(t.done and not t.terminal for t in transitions)


def test_phrl_s_coach_and_subtask_reward_run_per_match(tmp_path):
    cfg = TrainConfig(algo=AlgoConfig(batch_size=10_000), steps=2 * 100, warmup_steps=10_000,
                      opponent="scripted", envs=2, seed=2)  # fmt: skip
    trainer = ShortPhrlTrainer(cfg, tmp_path / "v", name="v", phrl=PhrlConfig(t_p=10))
    seed, transitions = _collect(trainer)
    assert len(trainer.coaches) == 2
    for i in range(2):
        single = ShortPhrlTrainer(dataclasses.replace(cfg, envs=1), tmp_path / f"s{i}",
                                  name="s", phrl=PhrlConfig(t_p=10))  # fmt: skip
        # r + r^g, g and g' of every transition: the single env's with its own coach
        assert _replay(single, seed + i, [t for t in transitions if t.match == i]) >= 1
    # D2 pairs come from every match: about one per 10 steps of each, less one per episode
    assert len(trainer.d2) + trainer.d2.n_held_out >= 12


def test_updates_logs_and_checkpoints_fall_on_the_same_transitions(tmp_path):
    cfg = TrainConfig(algo=AlgoConfig(batch_size=8), steps=101, warmup_steps=10,
                      log_every=25, update_every=4, eval_every=0, checkpoint_every=50,
                      opponent="still")  # fmt: skip
    counts = []
    for envs in (1, 3):
        trainer = ShortTrainer(dataclasses.replace(cfg, envs=envs), tmp_path / f"e{envs}", name="e")
        saved, checkpoint = [], trainer.checkpoint
        trainer.checkpoint = lambda t=trainer, c=checkpoint, s=saved: (s.append(t.step), c())[1]
        trainer.run()
        rows = (tmp_path / f"e{envs}" / "training" / "metrics.csv").read_text().splitlines()
        logged = [r.split(",")[0] for r in rows[1:]]
        counts.append((trainer.step, trainer.learner.updates, logged, saved))
    # one update per 4 transitions from step 12 (the first multiple of 4 past the warm-up with
    # a batch in the buffer): 23 updates; 3 transitions a vector step change nothing
    assert counts[0] == counts[1] == (101, 23, ["25", "50", "75", "100", "101"], [50, 100, 101])


def test_a_vector_run_checkpoints_resumes_and_exports_a_valid_bundle(tmp_path):
    cfg = TrainConfig(algo=AlgoConfig(algo="matd3", batch_size=64), steps=600, warmup_steps=200,
                      log_every=100, eval_every=0, checkpoint_every=300, opponent="mixed",
                      envs=4)  # fmt: skip
    out = tmp_path / "vec"
    Trainer(cfg, out, name="vec").run()
    training = validate_bundle(out).manifest.training
    assert training["env_steps"] == 600 and training["envs"] == 4
    assert training["command"] == (
        "vsss train matd3 --steps 600 --seed 0 --opponent mixed --warmup 200 --envs 4 "
        "--eval-every 0 --out vec"
    )
    resumed = Trainer.resume(out, steps=800)
    assert resumed.cfg == dataclasses.replace(cfg, steps=800) and resumed.step == 600
    resumed.run()
    # another --envs on resume is a new stage of the run, on record with its command
    Trainer.resume(out, steps=900, envs=2).run()
    training = validate_bundle(out).manifest.training
    assert training["env_steps"] == 900 and training["envs"] == 2
    stages = [(s["from_step"], s["to_step"], s["envs"]) for s in training["stages"]]
    assert stages == [(0, 600, 4), (600, 800, 4), (800, 900, 2)]
    assert training["stages"][2]["command"].endswith("--envs 2 --eval-every 0 --out vec --resume")


@pytest.mark.slow
def test_a_vector_phrl_run_trains_its_coach_and_resumes(tmp_path):
    cfg = TrainConfig(algo=AlgoConfig(batch_size=64), steps=600, warmup_steps=200, log_every=300,
                      eval_every=600, eval_matches=2, checkpoint_every=300, opponent="mixed",
                      demo_steps=100, demo_batch=16, envs=4)  # fmt: skip
    out = tmp_path / "phrl"
    # the SPPN refitted every 100 steps; every second episode held out (the first four
    # matches are episodes 0-3), as the run is too short for ten
    trainer = PhrlTrainer(cfg, out, name="phrl", phrl=PhrlConfig(sppn_batch=8, sppn_fit_every=100))
    trainer.d2 = PredictionBuffer(10_000, holdout_every=2)
    trainer.run()
    manifest = validate_bundle(out).manifest
    assert manifest.kind == "phrl" and manifest.training["envs"] == 4
    with (out / "training" / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and rows[-1]["sppn_loss"] != "nan"  # the SPPN trained
    resumed = PhrlTrainer.resume(out, steps=700)
    assert len(resumed.coaches) == 4
    resumed.run()
    assert validate_bundle(out).manifest.training["env_steps"] == 700
