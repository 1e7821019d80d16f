"""ScriptedTeam against RandomTeam (rSoccer's Ornstein-Uhlenbeck noise) in `match` mode.

    .venv/bin/python bench/scripted_vs_random.py            # 100 matches, seeds 0..99
    .venv/bin/python bench/scripted_vs_random.py -n 20 --variation deterministic

Scripted plays blue in even-seeded matches and yellow in odd ones, so both frames are used.
Prints W/D/L, the win rate with a Wilson 95 % interval, the mean goal difference per match
with a 95 % interval, the scripted team's own goals, and the wall time.
"""

from __future__ import annotations

import argparse
import math
import time

from agents.base import RandomTeam, Team, observe_team
from agents.scripted import ScriptedTeam
from arena.config import ArenaConfig, Mode
from arena.events import Goal
from arena.match import Match
from arena.variation import PROFILES

Z95 = 1.96


def play(seed: int, scripted_side: str, variation: str) -> tuple[int, int, int]:
    """One match: (scripted goals, random goals, own goals by the scripted team)."""
    match = Match(ArenaConfig(mode=Mode.MATCH, variation=PROFILES[variation]))
    scripted, random = ScriptedTeam(), RandomTeam()
    blue: Team = scripted if scripted_side == "blue" else random
    yellow: Team = random if scripted_side == "blue" else scripted
    result = match.reset(seed=seed)
    blue.reset(seed)
    yellow.reset(seed)
    own_goals = 0
    while not result.done:
        result = match.step(
            blue.act(observe_team(result, "blue", privileged=blue.privileged)),
            yellow.act(observe_team(result, "yellow", privileged=yellow.privileged)),
        )
        for event in result.events:
            # an own goal by the scripted team is scored for its opponent
            if isinstance(event, Goal) and event.own_goal and event.team != scripted_side:
                own_goals += 1
    blue_goals, yellow_goals = result.score
    if scripted_side == "blue":
        return blue_goals, yellow_goals, own_goals
    return yellow_goals, blue_goals, own_goals


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return centre - half, centre + half


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("-n", "--matches", type=int, default=100)
    parser.add_argument("-v", "--verbose", action="store_true", help="print every match")
    parser.add_argument("--variation", choices=list(PROFILES), default="standard")
    args = parser.parse_args()
    n = args.matches
    start = time.perf_counter()
    wins = draws = losses = own_goals = 0
    diffs: list[int] = []
    for seed in range(n):
        side = "blue" if seed % 2 == 0 else "yellow"
        ours, theirs, own = play(seed, side, args.variation)
        own_goals += own
        diffs.append(ours - theirs)
        wins += ours > theirs
        draws += ours == theirs
        losses += ours < theirs
        if args.verbose:
            print(f"seed {seed:3d} ({side:6s}): {ours}-{theirs}  own goals {own}")
    wall = time.perf_counter() - start
    mean = sum(diffs) / n
    sd = math.sqrt(sum((d - mean) ** 2 for d in diffs) / (n - 1)) if n > 1 else 0.0
    half = Z95 * sd / math.sqrt(n)
    low, high = wilson(wins, n)
    print(
        f"scripted vs random, {n} matches of 2000 steps (match mode, {args.variation} "
        f"variation), seeds 0..{n - 1}"
    )
    print(f"W/D/L: {wins}/{draws}/{losses}")
    print(f"win rate: {wins / n:.1%} (Wilson 95% CI {low:.1%} .. {high:.1%})")
    print(f"goal difference per match: {mean:+.2f} ± {half:.2f} (95% CI, sd {sd:.2f})")
    print(f"own goals by scripted: {own_goals}")
    print(f"wall time: {wall:.1f} s ({wall / n:.2f} s per match)")


if __name__ == "__main__":
    main()
