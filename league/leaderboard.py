"""The leaderboard: results, ratings and KPIs of every agent, from the stored matches.

Bradley–Terry–Davidson Elo with bootstrap intervals is the primary ranking (fitted on all
results at once); OpenSkill's ordinal is shown beside it as a second view; W/D/L carry a
Wilson interval and the soccer KPIs a bootstrap interval of their per-match means.
"""

from __future__ import annotations

import math

import pandas as pd
from sqlalchemy import select
from sqlalchemy.orm import Session

from analytics.kpis import agent_kpi_summary
from analytics.ratings import davidson_analytic, davidson_ratings, openskill_ratings, wdl_table
from analytics.repeats import distinct_by_pairing
from league.models import Agent, RatingSnapshot
from league.queries import games_frame, team_kpi_frame

BOARD_KPIS = ("possession", "passes", "interceptions", "shots")
COLUMNS = [
    "agent",
    "elo",
    "elo_low",
    "elo_high",
    "openskill",
    "games",
    "wins",
    "draws",
    "losses",
    "score",
    "win_low",
    "win_high",
    "goals_for",
    "goals_against",
    *(c for k in BOARD_KPIS for c in (k, f"{k}_low", f"{k}_high")),
]


INTERVALS = ("bootstrap", "analytic")


def leaderboard(
    session: Session,
    *,
    tournament_id: int | None = None,
    n_boot: int = 200,
    seed: int = 0,
    intervals: str = "bootstrap",
) -> pd.DataFrame:
    """One row per agent that played, best Elo first (columns: `COLUMNS`); see
    `board_frame` for `intervals`."""
    return board_frame(
        games_frame(session, tournament_id=tournament_id),
        team_kpi_frame(session, tournament_id=tournament_id),
        n_boot=n_boot,
        seed=seed,
        intervals=intervals,
    )


def board_frame(
    games: pd.DataFrame,
    kpis: pd.DataFrame,
    *,
    n_boot: int = 200,
    seed: int = 0,
    intervals: str = "bootstrap",
) -> pd.DataFrame:
    """The leaderboard of a games frame and a team-KPI frame (`league.queries`).

    `intervals` "bootstrap": Elo and KPI intervals from `n_boot` resamples (the final
    board's); "analytic": from the curvature of the Davidson likelihood (a sandwich over the
    same resampling units) and a normal interval of the KPI means, a few milliseconds instead of a
    fraction of a second (`league.boards` shows it between bootstraps). The point estimates,
    W/D/L and their Wilson intervals are the same either way.
    """
    if intervals not in INTERVALS:
        raise ValueError(f"intervals must be one of {', '.join(INTERVALS)}, got {intervals!r}")
    if games.empty:
        return pd.DataFrame(columns=COLUMNS)
    board = wdl_table(games)
    if intervals == "bootstrap":
        ratings = davidson_ratings(games, n_boot=n_boot, seed=seed)
    else:
        ratings = davidson_analytic(games)
    board = board.join(ratings[["elo", "elo_low", "elo_high"]])
    board = board.join(openskill_ratings(games)["ordinal"].rename("openskill"))
    if not kpis.empty:
        method = "bootstrap" if intervals == "bootstrap" else "normal"
        summary = agent_kpi_summary(
            kpis, kpis=list(BOARD_KPIS), n_boot=n_boot, seed=seed, method=method
        )
        board = board.join(summary.drop(columns=["matches"], errors="ignore"))
    board = board.sort_values("elo", ascending=False, kind="stable")
    board.index.name = "agent"
    return board.reset_index().reindex(columns=COLUMNS)


def snapshot_ratings(session: Session, *, tournament_id: int | None = None) -> int:
    """Store the current Davidson and OpenSkill ratings; returns the rows written."""
    games = games_frame(session, tournament_id=tournament_id)
    if games.empty:
        return 0
    ids = {a.label: a.id for a in session.scalars(select(Agent))}
    davidson = davidson_ratings(games, n_boot=200, seed=0)
    skill = openskill_ratings(games)
    rows = [
        RatingSnapshot(
            tournament_id=tournament_id,
            method="davidson",
            agent_id=ids[agent],
            rating=float(r.elo),
            low=_finite(r.elo_low),
            high=_finite(r.elo_high),
            games=int(r.games),
            matches_seen=len(games),
        )
        for agent, r in davidson.iterrows()
    ] + [
        RatingSnapshot(
            tournament_id=tournament_id,
            method="openskill",
            agent_id=ids[agent],
            rating=float(r.mu),
            low=float(r.mu - 3 * r.sigma),
            high=float(r.mu + 3 * r.sigma),
            games=int(r.games),
            matches_seen=len(games),
        )
        for agent, r in skill.iterrows()
    ]
    session.add_all(rows)
    return len(rows)


def _finite(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def distinct_games(session: Session, *, tournament_id: int | None = None) -> pd.DataFrame:
    """Per pairing (the two agents in label order): finished `games`, `distinct` games among
    them (by trajectory), and `repeated` (games that replayed an earlier one), most repeated
    first. Repeats come from deterministic teams on repeated starts: such a pairing has the
    evidence of its distinct games only (see `analytics.repeats`)."""
    return distinct_by_pairing(games_frame(session, tournament_id=tournament_id))
