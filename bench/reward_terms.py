"""Per-episode sums of the training reward's terms for some teams driving blue in `rsoccer`
mode against the random team, the diagnosis behind the learning-from-demonstrations option
(agents/bundles/README.md).

    .venv/bin/python bench/reward_terms.py [--episodes 10] [TEAM ...]

TEAM is a built-in name, a bundle path, or `zero` / `uniform` (no team: zero wheel commands,
or uniform random ones). Prints, per team: steps per episode, goals for and against, and the
mean per-robot sum per episode of each reward term (goal, ball_grad, move, energy).
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.base import TeamOpponent
from agents.registry import make_builtin, make_team
from arena.config import ArenaConfig, Mode
from arena.env import VsssParallelEnv

BLUE = ("blue_0", "blue_1", "blue_2")


def run(name: str, episodes: int) -> dict[str, float]:
    # reward_terms_info: the per-term rewards in the infos, which this bench sums
    env = VsssParallelEnv(cfg=ArenaConfig(mode=Mode.RSOCCER), controlled=BLUE,
                          opponent=TeamOpponent(make_builtin("random")),
                          reward_terms_info=True)  # fmt: skip
    rng = np.random.default_rng(0)
    team = None if name in ("zero", "uniform") else TeamOpponent(make_team(name))
    totals: dict[str, float] = {}
    steps = goals_for = goals_against = 0
    for episode in range(episodes):
        observations, _ = env.reset(seed=episode)
        if team is not None:
            team.reset(episode)
        done = False
        while not done:
            obs = np.stack([observations[a] for a in BLUE])
            if name == "zero":
                actions = np.zeros((3, 2), np.float32)
            elif name == "uniform":
                actions = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
            else:
                actions = team("blue", obs, env.match.state)
            observations, _, term, trunc, infos = env.step(dict(zip(BLUE, actions, strict=True)))
            steps += 1
            for key in infos[BLUE[0]]:
                if key.startswith("reward_"):
                    totals[key[7:]] = totals.get(key[7:], 0.0) + float(
                        np.mean([infos[a][key] for a in BLUE])
                    )
            for event in infos[BLUE[0]].get("events", ()):
                if event.kind == "goal":
                    goals_for += event.team == "blue"
                    goals_against += event.team == "yellow"
            done = term[BLUE[0]] or trunc[BLUE[0]]
    return {"steps/episode": steps / episodes, "goals for": goals_for,
            "goals against": goals_against,
            **{k: v / episodes for k, v in totals.items()}}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("teams", nargs="*", default=["zero", "uniform", "scripted"])
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()
    rows = {name: run(name, args.episodes) for name in args.teams}
    keys = list(next(iter(rows.values())))
    print("| team | " + " | ".join(keys) + " |")
    print("| --- |" + " ---: |" * len(keys))
    for name, row in rows.items():
        print(f"| {name} | " + " | ".join(f"{row[k]:.1f}" for k in keys) + " |")


if __name__ == "__main__":
    main()
