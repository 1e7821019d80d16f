"""How much Eq. 1's subtask reward adds to a P-HRL team's training reward, the measurement
behind the tuned weight of agents/bundles/README.md.

    .venv/bin/python bench/subtask_reward_size.py [--steps 6000] [--seed 3]

Collects `steps` scripted demonstration steps in the evaluated game (`--arena match`, against
the mixed opponent) at subtask weight 0 and at weight 1: the same seed, so the same
demonstrations, and the difference is r^g alone. Prints, per weight, the mean reward per
robot and step, its mean absolute value and its standard deviation.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from agents.marl.algo import AlgoConfig
from agents.marl.train import TrainConfig
from agents.phrl.train import PhrlConfig, PhrlTrainer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    cfg = TrainConfig(algo=AlgoConfig(batch_size=10_000), steps=1, warmup_steps=1, eval_every=0,
                      checkpoint_every=0, opponent="mixed", arena="match",
                      demo_steps=args.steps, seed=args.seed)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        for weight in (0.0, 1.0):
            trainer = PhrlTrainer(cfg, f"{tmp}/w{weight}", name="probe",
                                  phrl=PhrlConfig(subtask_weight=weight))  # fmt: skip
            demos = trainer._collect_demos()  # what a run collects before it trains
            r = demos.rewards[: len(demos)]
            print(f"weight {weight:g}: mean {r.mean():.3f}  mean |r| {np.abs(r).mean():.3f}"
                  f"  std {r.std():.3f}  ({len(demos)} steps)")  # fmt: skip


if __name__ == "__main__":
    main()
