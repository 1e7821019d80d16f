"""Evaluating a learning team the way users will see it: perturbed `match`-mode games.

A checkpoint is judged by full 2000-step matches in `match` mode under an opening variation
(`standard` by default: every kickoff and restart perturbed, `arena.variation`), played as
colour-swapped pairs that share a seed, against built-in teams. Two deterministic teams under
the nominal kickoffs play only a handful of distinct games, so selecting a checkpoint on them
selects on noise; under `standard` every pair starts from its own opening.

The seeds are fixed (`EVAL_SEED` onwards), so the evaluations along a run are comparable,
and differ from the tournament seeds `vsss evaluate` draws its openings from, so a final
evaluation does not replay the games a checkpoint was selected on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from agents.base import Team
from agents.play import Fixture, play_matches
from agents.registry import make_team
from arena.config import ArenaConfig
from arena.variation import profile

EVAL_FIELDS = ("step", "opponent", "matches", "wins", "draws", "losses", "goals_for",
               "goals_against")  # fmt: skip
EVAL_OPPONENTS = ("scripted", "chase", "random")
EVAL_SEED = 10_000


def eval_arena(variation: str = "standard", match_steps: int | None = None) -> ArenaConfig:
    """The arena of an evaluation: `match` mode, 2000 steps (or `match_steps`: tests shorten
    the games), the named opening variation."""
    cfg = ArenaConfig(variation=profile(variation))
    return cfg if match_steps is None else dataclasses.replace(cfg, match_steps=match_steps)


def evaluate(
    team: Team,
    *,
    matches: int,
    opponent: str = "scripted",
    variation: str = "standard",
    match_steps: int | None = None,
) -> dict[str, int]:
    """`matches` games of `team` against `opponent` (a built-in team or a bundle), colours
    alternating, each pair of games on one seed: {matches, wins, draws, losses, goals_for,
    goals_against} from `team`'s side."""
    fixtures = [Fixture(i % 2, 1 - i % 2, EVAL_SEED + i // 2) for i in range(matches)]
    cfg = eval_arena(variation, match_steps)
    reports = play_matches([team, make_team(opponent)], fixtures, cfg=cfg)
    out = dict.fromkeys(EVAL_FIELDS[2:], 0)
    for f, r in zip(fixtures, reports, strict=True):
        ours = 0 if f.blue == 0 else 1
        out["matches"] += 1
        out["goals_for"] += r.score[ours]
        out["goals_against"] += r.score[1 - ours]
        winner = r.winner
        if winner is None:
            out["draws"] += 1
        else:
            out["wins" if winner == ("blue", "yellow")[ours] else "losses"] += 1
    return out


def goal_difference(result: dict[str, int]) -> float:
    """Mean goals for minus against per match of an `evaluate` result."""
    return (result["goals_for"] - result["goals_against"]) / max(result["matches"], 1)


def selection_score(results: dict[str, dict[str, int]], order: Sequence[str]) -> tuple:
    """What the best checkpoint maximises: the mean over the opponents in `order` of the
    goal difference a match, then the goal difference against each in `order` (ties).

    The mean, not the first opponent alone: over 40 matches a goal difference has a standard
    error of about 0.2, and a run of MATD3 fine-tuning (agents/bundles/README.md) had one
    checkpoint 0.05 better against scripted than the next and 0.55 worse against chase."""
    diffs = [goal_difference(results[name]) for name in order if name in results]
    return (sum(diffs) / len(diffs) if diffs else 0.0, *diffs)
