"""Reading the league's records as pandas DataFrames, the input of analytics/.

Agents are labelled by `Agent.label` (name, or name@version for a bundle). Only finished
matches count in results and KPIs; failed ones are listed by `matches_frame`.
"""

from __future__ import annotations

import pandas as pd
from sqlalchemy import Select, select
from sqlalchemy.orm import Session, aliased

from league.models import Agent, Event, Match, RobotKpi, TeamKpi

_POINTS = {"blue": 1.0, "yellow": 0.0, None: 0.5}
PAIR_STRIDE = 1_000_000  # pair ids are made unique across tournaments: tid * stride + pair


def _labels(session: Session) -> dict[int, str]:
    return {a.id: a.label for a in session.scalars(select(Agent))}


def _finished(query: Select, tournament_id: int | None) -> Select:
    query = query.where(Match.status == "finished")
    if tournament_id is not None:
        query = query.where(Match.tournament_id == tournament_id)
    return query


def games_frame(session: Session, *, tournament_id: int | None = None) -> pd.DataFrame:
    """One row per finished match: blue, yellow (labels), goals_blue, goals_yellow,
    points_blue (a forfeit loses), pair (colour-swapped pair id), order, match_id, and game
    (the trajectory's sha256: equal for games that played out identically)."""
    labels = _labels(session)
    rows = session.execute(
        _finished(
            select(
                Match.id,
                Match.tournament_id,
                Match.pair,
                Match.blue_id,
                Match.yellow_id,
                Match.score_blue,
                Match.score_yellow,
                Match.winner,
                Match.trajectory_sha256,
            ),
            tournament_id,
        ).order_by(Match.finished_at, Match.id)
    ).all()
    records = [
        {
            "match_id": r.id,
            "blue": labels[r.blue_id],
            "yellow": labels[r.yellow_id],
            "goals_blue": r.score_blue,
            "goals_yellow": r.score_yellow,
            "points_blue": _POINTS[r.winner],
            "pair": None if r.pair is None else (r.tournament_id or 0) * PAIR_STRIDE + r.pair,
            "order": i,
            "game": r.trajectory_sha256,
        }
        for i, r in enumerate(rows)
    ]
    columns = ["match_id", "blue", "yellow", "goals_blue", "goals_yellow", "points_blue"]
    return pd.DataFrame.from_records(records, columns=[*columns, "pair", "order", "game"])


def team_kpi_frame(session: Session, *, tournament_id: int | None = None) -> pd.DataFrame:
    """One row per (finished match, side) with the agent's label and the team KPIs."""
    labels = _labels(session)
    rows = session.scalars(
        _finished(select(TeamKpi).join(Match, Match.id == TeamKpi.match_id), tournament_id)
    ).all()
    columns = [c.key for c in TeamKpi.__table__.columns if c.key != "id"]
    frame = pd.DataFrame.from_records(
        [{c: getattr(r, c) for c in columns} for r in rows], columns=columns
    )
    frame.insert(0, "agent", [labels[a] for a in frame["agent_id"]])
    return frame


def robot_kpi_frame(session: Session, match_id: int) -> pd.DataFrame:
    rows = session.scalars(
        select(RobotKpi).where(RobotKpi.match_id == match_id).order_by(RobotKpi.id)
    ).all()
    columns = ["side", "robot", "touches", "passes", "receptions", "interceptions", "distance_m"]
    return pd.DataFrame.from_records(
        [{c: getattr(r, c) for c in columns} for r in rows], columns=columns
    )


def events_frame(session: Session, match_id: int) -> pd.DataFrame:
    """The events of one match in order, as analytics.kpis expects them."""
    rows = session.scalars(select(Event).where(Event.match_id == match_id).order_by(Event.seq))
    columns = ["step", "sim_time_s", "kind", "team", "robot", "x", "y", "details"]
    return pd.DataFrame.from_records(
        [{c: getattr(r, c) for c in columns} for r in rows], columns=columns
    )


def matches_frame(
    session: Session,
    *,
    tournament_id: int | None = None,
    agent_id: int | None = None,
    limit: int | None = None,
    offset: int = 0,
) -> pd.DataFrame:
    """Matches of any status, newest first, with the agents' labels."""
    blue, yellow = aliased(Agent), aliased(Agent)
    query = (
        select(Match, blue, yellow)
        .join(blue, blue.id == Match.blue_id)
        .join(yellow, yellow.id == Match.yellow_id)
        .order_by(Match.id.desc())
        .offset(offset)
    )
    if tournament_id is not None:
        query = query.where(Match.tournament_id == tournament_id)
    if agent_id is not None:
        query = query.where((Match.blue_id == agent_id) | (Match.yellow_id == agent_id))
    if limit is not None:
        query = query.limit(limit)
    records = [
        {
            "match_id": m.id,
            "tournament_id": m.tournament_id,
            "ordinal": m.ordinal,
            "blue": b.label,
            "yellow": y.label,
            "status": m.status,
            "score_blue": m.score_blue,
            "score_yellow": m.score_yellow,
            "ended": m.ended,
            "winner": m.winner,
            "seed": m.seed,
            "error": m.error,
        }
        for m, b, y in session.execute(query).all()
    ]
    return pd.DataFrame.from_records(
        records,
        columns=[
            "match_id",
            "tournament_id",
            "ordinal",
            "blue",
            "yellow",
            "status",
            "score_blue",
            "score_yellow",
            "ended",
            "winner",
            "seed",
            "error",
        ],
    )
