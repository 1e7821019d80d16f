"""How well an actor of a given width can imitate the scripted team: behaviour cloning alone
(no reinforcement learning), then matches against random and scripted. The measurement behind
the wider actor of the shipped MADDPG / MATD3 bundles (agents/bundles/README.md).

    .venv/bin/python bench/imitation.py [--hidden 64 128 256] [--steps 100000] [--iters 8000]

Collects STEPS transitions of the scripted team driving blue (wheel commands plus N(0, 0.1))
against the mixed opponent in `rsoccer` mode, fits each width's actor (two hidden layers,
ReLU, tanh out) to the commands with MSE (Adam 1e-3, batch 1024), and plays 20 matches
against random and 10 against scripted (2000 steps, `match` mode).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from agents.base import TeamOpponent
from agents.kinds import MlpTeam
from agents.marl.algo import AlgoConfig, Learner
from agents.marl.train import MixedOpponent, evaluate
from agents.registry import make_builtin
from arena.config import ArenaConfig, Mode
from arena.env import VsssParallelEnv

BLUE = ("blue_0", "blue_1", "blue_2")


def collect(n: int) -> tuple[np.ndarray, np.ndarray]:
    env = VsssParallelEnv(cfg=ArenaConfig(mode=Mode.RSOCCER), controlled=BLUE,
                          opponent=MixedOpponent())  # fmt: skip
    guide = TeamOpponent(make_builtin("scripted"))
    rng = np.random.default_rng(0)
    obs_out, act_out = np.zeros((n, 3, 40), np.float32), np.zeros((n, 3, 2), np.float32)
    i = episode = 0
    while i < n:
        observations, _ = env.reset(seed=episode)
        guide.reset(episode)
        episode += 1
        done = False
        while not done and i < n:
            obs = np.stack([observations[a] for a in BLUE])
            action = np.asarray(guide("blue", obs, env.match.state), np.float32)
            obs_out[i], act_out[i] = obs, action
            i += 1
            noisy = np.clip(action + rng.normal(0, 0.1, action.shape), -1, 1)
            observations, _, term, trunc, _ = env.step(dict(zip(BLUE, noisy, strict=True)))
            done = term[BLUE[0]] or trunc[BLUE[0]]
    return obs_out, act_out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hidden", type=int, nargs="+", default=[64, 128, 256])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--iters", type=int, default=8000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.perf_counter()
    obs, actions = collect(args.steps)
    print(f"collected {args.steps} scripted steps in {time.perf_counter() - start:.0f} s")
    o, a = torch.from_numpy(obs).permute(1, 0, 2), torch.from_numpy(actions).permute(1, 0, 2)
    gen = torch.Generator().manual_seed(0)
    print("| actor hidden | final MSE | vs random W/D/L goals | vs scripted W/D/L goals |")
    print("| ---: | ---: | --- | --- |")
    for hidden in args.hidden:
        learner = Learner(AlgoConfig(hidden=hidden), seed=0)
        opt = torch.optim.Adam(learner.actor.parameters(), lr=1e-3)
        for _ in range(args.iters):
            idx = torch.randint(0, args.steps, (1024,), generator=gen)
            loss = ((learner.actor(o[:, idx]) - a[:, idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        team = MlpTeam("bc", learner.actor.numpy_layers(), "relu", shared=False)
        cells = []
        for opponent, matches in (("random", 20), ("scripted", 10)):
            r = evaluate(team, matches=matches, opponent=opponent)
            cells.append(f"{r['wins']}/{r['draws']}/{r['losses']} "
                         f"{r['goals_for']}:{r['goals_against']}")  # fmt: skip
        print(f"| {hidden} | {loss.item():.3f} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
