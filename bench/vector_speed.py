"""Vector env speed on one core: the cost of one match-step (one match advanced 0.025 s) in
`VsssVectorEnv` at several N, against the single env and the physics floors.

    .venv/bin/python bench/vector_speed.py [--mode rsoccer] [--envs 1 8 32 128]
        [--match-steps 20000] [--repeats 3]
    .venv/bin/python bench/vector_speed.py --profile 32   # cProfile of the vector env at N=32

- single env:  `VsssParallelEnv.step`, six agents, rewards included (dict actions prebuilt).
- Match.step:  the match alone (rules, events, both teams' observations), which the vector env
               calls once per match: the floor of this design.
- vector N=k:  `VsssVectorEnv.step` with (k, 6, 2) actions, k matches a step; its time per
               step divided by k.
- raw floor:   five pymunk `Space.step` calls per env step, timed inside the match run
               (bench/arena_speed.py's `raw_floor_rate`), the issue's reference: its target is
               a match-step within 1.5x of it.

Each figure is the same number of match-steps, of Ornstein-Uhlenbeck actions generated before
timing; the runs (the raw floor too) take turns in every round, so that a change in the
machine's load falls on all of them alike, and each figure is the best round.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import time
from collections.abc import Callable

import numpy as np
from arena_speed import ou_actions, raw_floor_rate  # bench/ is on the path of its scripts

from arena.config import ArenaConfig, Mode
from arena.env import AGENTS, VsssParallelEnv
from arena.match import Match
from arena.vector import VsssVectorEnv


def six_agent_actions(actions: np.ndarray) -> np.ndarray:
    """(steps, 6, 2) float32 from arena_speed's (steps, 2, 3, 2) both-team actions."""
    return actions.reshape(len(actions), 6, 2).astype(np.float32)


def run_single(actions: np.ndarray, cfg: ArenaConfig) -> Callable[[], None]:
    dicts = [{a: step[j] for j, a in enumerate(AGENTS)} for step in actions]
    env = VsssParallelEnv(cfg=cfg)

    def run() -> None:
        env.reset(seed=1)
        for k, d in enumerate(dicts):
            env.step(d)
            if not env.agents:
                env.reset(seed=k)

    return run


def run_match(actions: np.ndarray, cfg: ArenaConfig) -> Callable[[], None]:
    match = Match(cfg)
    blue, yellow = actions[:, :3].astype(np.float64), actions[:, 3:].astype(np.float64)

    def run() -> None:
        match.reset(seed=1)
        for k in range(len(actions)):
            if match.step(blue[k], yellow[k]).done:
                match.reset(seed=k)

    return run


def run_vector(actions: np.ndarray, cfg: ArenaConfig, n: int) -> Callable[[], None]:
    steps = len(actions) // n
    batched = actions[: steps * n].reshape(steps, n, 6, 2)  # every match its own actions
    env = VsssVectorEnv(n, cfg=cfg)

    def run() -> None:
        env.reset(seed=1)
        for a in batched:
            env.step(a)

    return run


def profile(actions: np.ndarray, cfg: ArenaConfig, n: int) -> None:
    run = run_vector(actions, cfg, n)
    profiler = cProfile.Profile()
    profiler.runcall(run)
    stats = pstats.Stats(profiler).sort_stats("tottime")
    print(f"VsssVectorEnv at N={n}, {len(actions)} match-steps, by own time:")
    stats.print_stats(18)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mode", default="rsoccer", choices=[m.value for m in Mode])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 8, 32, 128])
    parser.add_argument("--match-steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--profile", type=int, metavar="N", help="profile the vector env at N")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):  # the last core: arena_speed's runs take the first
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    cfg = ArenaConfig(mode=Mode(args.mode))
    both_teams = ou_actions(args.match_steps, seed=0)
    actions = six_agent_actions(both_teams)
    if args.profile:
        profile(actions, cfg, args.profile)
        return
    runs: dict[str, tuple[Callable[[], None], int]] = {
        "single env (VsssParallelEnv.step)": (run_single(actions, cfg), len(actions)),
        "Match.step alone": (run_match(actions, cfg), len(actions)),
    }
    for n in args.envs:
        runs[f"vector N={n}"] = (run_vector(actions, cfg, n), len(actions) // n * n)
    best = dict.fromkeys(runs, float("inf"))
    floor = 0.0
    for _ in range(args.repeats):
        for name, (fn, _) in runs.items():
            started = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - started)
        floor = max(floor, raw_floor_rate(both_teams, cfg, 1))
    print(
        f"python {platform.python_version()}, {platform.machine()}, {args.mode} mode, "
        f"{args.match_steps} match-steps a figure, best of {args.repeats} alternating rounds, "
        "one core"
    )
    rows = [(name, runs[name][1] / best[name]) for name in runs]
    rows.append(("raw floor (5 x Space.step)", floor))
    for name, rate in rows:
        print(
            f"{name:36s} {rate:10,.0f} match-steps/s  {1e6 / rate:6.1f} us/match-step  "
            f"{floor / rate:5.2f}x the raw floor"
        )


if __name__ == "__main__":
    main()
