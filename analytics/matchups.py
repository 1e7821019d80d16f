"""One agent's record against each opponent: W/D/L with Wilson intervals and the goal
difference per match with a bootstrap interval (the evaluation table of a shipped bundle)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from analytics.repeats import (
    clustered_bootstrap_mean,
    distinct_count,
    distinct_share,
    resampling_units,
)
from analytics.stats import validate_games, wilson_interval

COLUMNS = [
    "opponent", "games", "wins", "draws", "losses", "win_rate", "win_low", "win_high",
    "loss_rate", "loss_low", "loss_high", "goals_for", "goals_against", "goal_diff",
    "goal_diff_low", "goal_diff_high",
]  # fmt: skip


def matchup_table(
    games: pd.DataFrame, agent: str, *, n_boot: int = 2000, seed: int = 0
) -> pd.DataFrame:
    """One row per opponent of `agent` (both colours counted), in order of first meeting."""
    validate_games(games)
    mine = games[(games["blue"] == agent) | (games["yellow"] == agent)]
    if mine.empty:
        raise ValueError(f"{agent!r} has no finished games")
    is_blue = (mine["blue"] == agent).to_numpy()
    opponent = np.where(is_blue, mine["yellow"], mine["blue"])
    points = np.where(is_blue, mine["points_blue"], 1.0 - mine["points_blue"])
    goals_for = np.where(is_blue, mine["goals_blue"], mine["goals_yellow"]).astype(float)
    goals_against = np.where(is_blue, mine["goals_yellow"], mine["goals_blue"]).astype(float)
    rng = np.random.default_rng(seed)
    units = resampling_units(mine.drop(columns="pair", errors="ignore"))  # games, not pairs
    rows = []
    for name in dict.fromkeys(opponent):
        sel = opponent == name
        n = int(sel.sum())
        wins, losses = int((points[sel] == 1.0).sum()), int((points[sel] == 0.0).sum())
        # the distinct games are the evidence: copies of one game are resampled together
        k = distinct_count(mine[sel])
        diff, diff_low, diff_high = clustered_bootstrap_mean(
            goals_for[sel] - goals_against[sel], units[sel], rng=rng, n_boot=n_boot
        )
        rows.append(
            [
                name,
                n,
                wins,
                n - wins - losses,
                losses,
                wins / n,
                *wilson_interval(*distinct_share(wins, n, k)),
                losses / n,
                *wilson_interval(*distinct_share(losses, n, k)),
                int(goals_for[sel].sum()),
                int(goals_against[sel].sum()),
                diff,
                diff_low,
                diff_high,
            ]  # fmt: skip
        )
    return pd.DataFrame(rows, columns=COLUMNS)
