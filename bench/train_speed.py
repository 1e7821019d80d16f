"""Training speed of MADDPG and MATD3 on CPU with the paper's configuration.

    .venv/bin/python bench/train_speed.py [--threads 1]

Prints, for each algorithm:
- env steps per second as the trainer takes them (rsoccer mode, the scripted team driving
  yellow, the actors plus exploration noise acting, the transition stored), no updates;
- gradient updates per second (batch 1024, hidden 64, three robots in one batched pass);
- the projected wall time of the paper's 1,000,000-step budget with one update every
  `--update-every` env steps (the `vsss train` default is 4): steps/env_rate + updates/update_rate.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from agents.marl.algo import AlgoConfig
from agents.marl.train import TrainConfig, Trainer


def env_rate(trainer: Trainer, steps: int) -> float:
    obs = trainer._reset()
    start = time.perf_counter()
    for _ in range(steps):
        actions = trainer.learner.act(obs, noise=0.1, rng=trainer.rng)
        next_obs, rewards, done, terminal, _ = trainer._env_step(actions)
        trainer.buffer.add(obs, actions, rewards, next_obs, terminal)
        obs = trainer._reset() if done else next_obs
    return steps / (time.perf_counter() - start)


def update_rate(trainer: Trainer, updates: int) -> float:
    batch_size = trainer.cfg.algo.batch_size
    for _ in range(5):
        trainer.learner.update(trainer.buffer.sample(batch_size, trainer.rng))
    start = time.perf_counter()
    for _ in range(updates):
        trainer.learner.update(trainer.buffer.sample(batch_size, trainer.rng))
    return updates / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--update-every", type=int, default=4)
    parser.add_argument("--env-steps", type=int, default=5000)
    parser.add_argument("--updates", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), batch 1024, hidden 64")
    for algo in ("maddpg", "matd3"):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = TrainConfig(algo=AlgoConfig(algo=algo), steps=10_000, threads=args.threads)
            trainer = Trainer(cfg, Path(tmp), name="bench")
            env = env_rate(trainer, args.env_steps)
            upd = update_rate(trainer, args.updates)
        total = 1_000_000 / env + 1_000_000 / args.update_every / upd
        print(
            f"{algo}: {env:,.0f} env steps/s, {upd:,.1f} updates/s; 1,000,000 steps with an "
            f"update every {args.update_every}: {total / 60:.1f} min"
        )


if __name__ == "__main__":
    main()
