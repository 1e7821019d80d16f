"""ScriptedTeam against ChaseTeam (three ball chasers) and RandomTeam, in colour-swapped pairs.

    .venv/bin/python bench/scripted_vs_chase.py                  # 20 pairs, standard profile
    .venv/bin/python bench/scripted_vs_chase.py -n 50 --profile deterministic
    .venv/bin/python bench/scripted_vs_chase.py --opponents chase -v

For each seed s in 0..n-1 two matches are played with seed s: scripted blue against the
opponent yellow, and the opponent blue against scripted yellow (with a perturbing profile both
start from the same perturbed kickoff, colours exchanged). All the matches against an opponent
are played in one lockstep batch. Prints W/D/L, goals for and against, own goals by scripted,
and the mean goal difference per match with its 95 % percentile-bootstrap interval.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agents.play import Fixture, MatchReport, play_matches
from agents.registry import make_builtin
from analytics.kpis import bootstrap_mean
from arena.config import ArenaConfig, Mode
from arena.events import Goal
from arena.variation import PROFILES

BOOT_SEED = 0  # the bootstrap's resampling generator: fixed, so a run prints the same figures


def play_pairs(opponent: str, pairs: int, profile: str) -> list[tuple[int, int, int]]:
    """(scripted goals, opponent goals, own goals by scripted) for each of the 2 * `pairs`
    matches, in the order seed 0 (scripted blue), seed 0 (scripted yellow), seed 1, ..."""
    cfg = ArenaConfig(mode=Mode.MATCH, variation=PROFILES[profile])
    teams = [make_builtin("scripted"), make_builtin(opponent)]
    fixtures = [Fixture(b, 1 - b, seed) for seed in range(pairs) for b in (0, 1)]
    reports = play_matches(teams, fixtures, cfg=cfg)
    return [
        _scripted_view(r, "blue" if f.blue == 0 else "yellow")
        for f, r in zip(fixtures, reports, strict=True)
    ]


def _scripted_view(report: MatchReport, side: str) -> tuple[int, int, int]:
    blue, yellow = report.score
    ours, theirs = (blue, yellow) if side == "blue" else (yellow, blue)
    # an own goal by scripted is scored for its opponent
    own = sum(isinstance(e, Goal) and e.own_goal and e.team != side for e in report.events)
    return ours, theirs, own


def summary(opponent: str, rows: list[tuple[int, int, int]], profile: str, wall_s: float) -> str:
    diffs = np.array([ours - theirs for ours, theirs, _ in rows], dtype=np.float64)
    mean, low, high = bootstrap_mean(diffs, rng=np.random.default_rng(BOOT_SEED), n_boot=10_000)
    wins, draws = int((diffs > 0).sum()), int((diffs == 0).sum())
    goals_for, goals_against = sum(r[0] for r in rows), sum(r[1] for r in rows)
    n = len(rows)
    return "\n".join(
        [
            f"scripted vs {opponent}: {n} matches ({n // 2} colour-swapped pairs, seeds "
            f"0..{n // 2 - 1}), match mode, profile {profile}",
            f"  W/D/L {wins}/{draws}/{n - wins - draws}   goals {goals_for}:{goals_against}   "
            f"own goals by scripted {sum(r[2] for r in rows)}",
            f"  goal difference per match {mean:+.2f}  (95% bootstrap CI {low:+.2f} .. "
            f"{high:+.2f})",
            f"  wall time {wall_s:.1f} s",
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("-n", "--pairs", type=int, default=20, help="colour-swapped pairs")
    parser.add_argument("--profile", choices=sorted(PROFILES), default="standard")
    parser.add_argument("--opponents", nargs="+", default=["chase", "random"])
    parser.add_argument("-v", "--verbose", action="store_true", help="print every match")
    args = parser.parse_args()
    for opponent in args.opponents:
        start = time.perf_counter()
        rows = play_pairs(opponent, args.pairs, args.profile)
        wall = time.perf_counter() - start
        if args.verbose:
            for k, (ours, theirs, own) in enumerate(rows):
                side = "blue" if k % 2 == 0 else "yellow"
                print(f"  seed {k // 2:3d} scripted {side:6s} {ours}-{theirs}  own goals {own}")
        print(summary(opponent, rows, args.profile, wall))


if __name__ == "__main__":
    main()
