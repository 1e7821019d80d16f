"""The read side of the web service: league records as JSON-able dicts.

The JSON API returns these dicts as they are and the HTML pages render the same ones, so a
page and an API call never disagree about what a record holds. Every function takes an open
Session and raises `ServiceError(404, ...)` for a record that does not exist, or
`ServiceError(422, ...)` for paging or a filter outside the limits below (which keep every
offset inside SQLite's 64-bit integers).

Datetimes are ISO 8601 strings in UTC, numbers that are not finite (an interval the bootstrap could
not bound) are None, and an agent's `source` (a path on the server) is never shown.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy import ColumnElement, Select, func, or_, select
from sqlalchemy.orm import Session, load_only, selectinload

from analytics.kpis import ROBOT_KPIS, TEAM_KPIS
from arena.variation import Variation, profile_name
from league.boards import fingerprint, head_to_head_board, read_board, scope_of
from league.models import (
    MATCH_STATUSES,
    TOURNAMENT_STATUSES,
    Agent,
    Event,
    Match,
    RatingSnapshot,
    RobotKpi,
    StoredBoard,
    TeamKpi,
    Tournament,
    TournamentEntry,
)
from web.services import ServiceError, progress

MAX_PAGE = 1_000_000
MAX_PER_PAGE = 200
MAX_EVENTS_PER_PAGE = 1000
_SIDES = ("blue", "yellow")


def _paging(page: int, per_page: int, *, max_per_page: int = MAX_PER_PAGE) -> tuple[int, int]:
    """(offset, limit) of a page, refusing values that would make a huge or negative offset."""
    if not 1 <= page <= MAX_PAGE:
        raise ServiceError(422, f"page must be between 1 and {MAX_PAGE}, got {page}")
    if not 1 <= per_page <= max_per_page:
        raise ServiceError(422, f"per_page must be between 1 and {max_per_page}, got {per_page}")
    return (page - 1) * per_page, per_page


def _paged(
    session: Session, query: Select, page: int, per_page: int, *, max_per_page: int = MAX_PER_PAGE
) -> tuple[Sequence[Any], int]:
    """(rows of the page, total rows) of a select."""
    offset, limit = _paging(page, per_page, max_per_page=max_per_page)
    total = session.scalar(select(func.count()).select_from(query.order_by(None).subquery()))
    return session.scalars(query.offset(offset).limit(limit)).all(), int(total or 0)


def iso(value: dt.datetime | None) -> str | None:
    """ISO 8601 in UTC. The league stores UTC; SQLite gives it back without the zone, so a
    naive value is UTC too (and a record reads the same before and after a reload)."""
    if value is None:
        return None
    return (value if value.tzinfo else value.replace(tzinfo=dt.UTC)).isoformat()


def plain(value: Any) -> Any:
    """A pandas/numpy cell as a JSON value: numpy scalars unwrapped, NaN and inf as None."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# --- agents -----------------------------------------------------------------------------------


def agent_view(agent: Agent) -> dict[str, Any]:
    """The public fields of an agent (its server-side `source` path left out)."""
    manifest = agent.manifest or {}
    return {
        "id": agent.id,
        "name": agent.name,
        "version": agent.version,
        "label": agent.label,
        "kind": agent.kind,
        "owner": agent.owner,
        "sha256": agent.sha256,
        "description": manifest.get("description"),
        "manifest": manifest,
        "created_at": iso(agent.created_at),
        "retired_at": iso(agent.retired_at),
        "retired": agent.retired_at is not None,
        "ladder": bool(agent.ladder),
    }


def list_agents(session: Session, *, include_retired: bool = False) -> list[dict[str, Any]]:
    """Every agent by name and version; retired ones only when asked for."""
    query = select(Agent).order_by(Agent.name, Agent.version, Agent.id)
    if not include_retired:
        query = query.where(Agent.retired_at.is_(None))
    return [agent_view(a) for a in session.scalars(query)]


def _involves(agent_id: int) -> ColumnElement[bool]:
    """Matches where the agent plays either colour."""
    return or_(Match.blue_id == agent_id, Match.yellow_id == agent_id)


def get_agent(session: Session, agent_id: int) -> dict[str, Any]:
    """One agent, with the number of finished matches it played."""
    agent = session.get(Agent, agent_id)
    if agent is None:
        raise ServiceError(404, f"no agent with id {agent_id}")
    played = session.scalar(
        select(func.count())
        .select_from(Match)
        .where(Match.status == "finished", _involves(agent_id))
    )
    return agent_view(agent) | {"matches": int(played or 0)}


def agent_version(session: Session, agent_id: int) -> tuple | None:
    """A value that changes whenever the agent's page would: its row (retired, owner, on the
    ladder or not), each status's count, id sum and last id over its matches (statuses only
    move on, so a match that starts, ends or is released changes one of them), its rating
    snapshots' count and last id (its ladder history), and the ladders there are. None: no
    such agent."""
    agent = session.get(Agent, agent_id)
    if agent is None:
        return None
    rows = session.execute(
        select(Match.status, func.count(Match.id), func.sum(Match.id), func.max(Match.id))
        .where(_involves(agent_id))
        .group_by(Match.status)
        .order_by(Match.status)
    ).all()
    snapshots = session.execute(
        select(func.count(RatingSnapshot.id), func.max(RatingSnapshot.id)).where(
            RatingSnapshot.agent_id == agent_id
        )
    ).one()
    ladders = tuple(session.scalars(select(Tournament.id).where(Tournament.format == "ladder")))
    row = (agent.name, agent.version, agent.owner, agent.owner_id, iso(agent.retired_at),
           agent.ladder)  # fmt: skip
    return row, tuple(tuple(r) for r in rows), tuple(snapshots), ladders


def agent_trend(session: Session, agent_id: int, *, last: int) -> dict[str, list]:
    """The agent's goals for and against and possession in its `last` finished matches, in
    the order played (by match id): the agent page's KPI chart."""
    rows = session.execute(
        select(TeamKpi.goals, TeamKpi.goals_against, TeamKpi.possession)
        .join(Match, Match.id == TeamKpi.match_id)
        .where(TeamKpi.agent_id == agent_id, Match.status == "finished")
        .order_by(Match.id.desc(), TeamKpi.side.desc())
        .limit(last)
    ).all()[::-1]
    return {
        "goals": [int(r.goals) for r in rows],
        "goals_against": [int(r.goals_against) for r in rows],
        "possession": [float(r.possession) for r in rows],
    }


def variation_label(arena: dict[str, Any]) -> str:
    """The variation profile a match was played under: a profile's name, "custom" for other
    scales; a match stored before variation existed was deterministic."""
    try:
        variation = Variation.from_dict(arena.get("variation") or {})
    except (TypeError, ValueError):
        return "unknown"
    return profile_name(variation) or "custom"


# --- tournaments ------------------------------------------------------------------------------


def tournament_view(tournament: Tournament) -> dict[str, Any]:
    """A tournament with its progress and its entrants in seat order."""
    return {
        "id": tournament.id,
        "name": tournament.name,
        "format": tournament.format,
        "status": tournament.status,
        "seed": tournament.seed,
        "config": tournament.config,
        "created_by": tournament.created_by,
        "created_at": iso(tournament.created_at),
        "started_at": iso(tournament.started_at),
        "finished_at": iso(tournament.finished_at),
        "result": tournament.result,
        "progress": progress(tournament),
        "entries": [{"id": e.agent.id, "label": e.agent.label} for e in tournament.entries],
    }


def list_tournaments(
    session: Session, *, status: str | None = None, page: int = 1, per_page: int = 50
) -> dict[str, Any]:
    """A page of tournaments, newest first, optionally of one status."""
    query = (
        select(Tournament)
        .options(selectinload(Tournament.entries).selectinload(TournamentEntry.agent))
        .order_by(Tournament.created_at.desc(), Tournament.id.desc())
    )
    if status is not None:
        _check_status(status, TOURNAMENT_STATUSES)
        query = query.where(Tournament.status == status)
    rows, total = _paged(session, query, page, per_page)
    items = [tournament_view(t) for t in rows]
    return {"items": items, "total": total, "page": page, "per_page": per_page}


def require_tournament(session: Session, tournament_id: int) -> Tournament:
    """The tournament, or a 404."""
    tournament = session.get(Tournament, tournament_id)
    if tournament is None:
        raise ServiceError(404, f"no tournament with id {tournament_id}")
    return tournament


def tournament_version(session: Session, tournament_id: int) -> tuple | None:
    """A value that changes whenever the tournament's page would: its row and, per match
    status, the count, id sum and last id of its matches (see `agent_version`); None: no
    such tournament. Its board is versioned apart (`board_view`)."""
    t = session.get(Tournament, tournament_id)
    if t is None:
        return None
    rows = session.execute(
        select(Match.status, func.count(Match.id), func.sum(Match.id), func.max(Match.id))
        .where(Match.tournament_id == tournament_id)
        .group_by(Match.status)
        .order_by(Match.status)
    ).all()
    row = (t.status, t.planned, t.finished, t.failed, t.matches_per_s, iso(t.updated_at),
           iso(t.finished_at), t.result)  # fmt: skip
    return repr(row), tuple(tuple(r) for r in rows)


def get_tournament(session: Session, tournament_id: int) -> dict[str, Any]:
    """One tournament (`tournament_view`) with its distinct games per pairing (as of its
    stored board: none before the worker fits it)."""
    tournament = require_tournament(session, tournament_id)
    board = read_board(session, tournament_id)  # the stored board's, like its standings
    view = tournament_view(tournament) | {"pairings": [] if board is None else board.pairings}
    playing = session.scalar(
        select(func.count(Match.id)).where(
            Match.tournament_id == tournament_id, Match.status == "running"
        )
    )
    view["progress"] = view["progress"] | {"playing": int(playing or 0)}
    return view


def _check_status(status: str, allowed: Sequence[str]) -> None:
    if status not in allowed:
        raise ServiceError(422, f"unknown status {status!r}: expected one of {', '.join(allowed)}")


# --- ratings ----------------------------------------------------------------------------------


# The boards are stored results (`league.boards`): the tournament worker refits them while
# matches are recorded, and a request reads the stored one, never fitting anything. A view
# also says how many matches were recorded since the board was fitted (the worker is at most
# a few seconds behind; with no worker running, the page says so).


@dataclasses.dataclass(frozen=True, slots=True)
class BoardView:
    """A stored board as a page or the API shows it. `rows`: league.leaderboard.COLUMNS and
    `agent_id` per row, best Elo first; `head_to_head`: `league.boards.head_to_head_board`;
    `intervals`: "bootstrap" or "analytic" (None: no board stored yet); `matches`: the
    recorded matches it reflects, `recorded`: those recorded now."""

    scope: str
    intervals: str | None
    matches: int
    recorded: int
    fitted_at: str | None
    bootstrap_at: str | None
    fit_s: float | None
    version: str  # the board and the matches it is compared with: a cache key, an ETag

    @property
    def behind(self) -> int:
        """Matches recorded since the board was fitted (they are not in it yet)."""
        return max(0, self.recorded - self.matches)


def board_view(session: Session, tournament_id: int | None = None) -> BoardView:
    """What the stored board of the league (or of one tournament) is, without its rows:
    two small queries (`board_content` reads the rows)."""
    current = fingerprint(session, tournament_id)
    scope = scope_of(tournament_id)
    board = session.scalars(
        select(StoredBoard)
        .where(StoredBoard.scope == scope)
        .options(
            load_only(
                StoredBoard.version, StoredBoard.matches, StoredBoard.intervals,
                StoredBoard.fitted_at, StoredBoard.bootstrap_at, StoredBoard.fit_s,
            )
        )
    ).one_or_none()  # fmt: skip
    if board is None:
        return BoardView(scope, None, 0, current.matches, None, None, None,
                         f"{scope}|none|{current.version}")  # fmt: skip
    fitted = iso(board.fitted_at)
    return BoardView(
        scope, board.intervals, board.matches, current.matches, fitted, iso(board.bootstrap_at),
        board.fit_s, f"{scope}|{board.version}|{board.intervals}|{fitted}|{current.version}",
    )  # fmt: skip


def board_content(
    session: Session, tournament_id: int | None = None
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """(rows, head_to_head) of the stored board, empty where none is stored. They are the
    stored JSON's: callers copy before changing them."""
    board = read_board(session, tournament_id)
    if board is None:
        return [], head_to_head_board(pd.DataFrame(), [])
    return board.rows, board.head_to_head


def leaderboard_rows(session: Session, *, tournament_id: int | None = None) -> list[dict[str, Any]]:
    """The stored leaderboard's rows (league.leaderboard.COLUMNS and `agent_id`, best Elo
    first): over every finished match, or one tournament's (empty for one with no board)."""
    return board_content(session, tournament_id)[0]


def head_to_head_view(session: Session, tournament_id: int | None = None) -> dict[str, Any]:
    """Who beat whom (`league.boards.head_to_head_board`), from the stored board: square
    matrices over the agents in Elo order."""
    return board_content(session, tournament_id)[1]


# --- matches ----------------------------------------------------------------------------------


def _match_item(match: Match) -> dict[str, Any]:
    return {
        "id": match.id,
        "tournament_id": match.tournament_id,
        "ordinal": match.ordinal,
        "blue": {"id": match.blue.id, "label": match.blue.label},
        "yellow": {"id": match.yellow.id, "label": match.yellow.label},
        "score": [match.score_blue, match.score_yellow],
        "winner": match.winner,
        "status": match.status,
        "ended": match.ended,
        "steps": match.steps,
        "seed": match.seed,
        "finished_at": iso(match.finished_at),
    }


def list_matches(
    session: Session,
    *,
    agent_id: int | None = None,
    tournament_id: int | None = None,
    status: str | None = None,
    page: int = 1,
    per_page: int = 50,
) -> dict[str, Any]:
    """A page of matches of any status, newest first, filtered by agent, tournament, status."""
    query = (
        select(Match)
        .options(selectinload(Match.blue), selectinload(Match.yellow))
        .order_by(Match.id.desc())
    )
    if agent_id is not None:
        query = query.where(_involves(agent_id))
    if tournament_id is not None:
        query = query.where(Match.tournament_id == tournament_id)
    if status is not None:
        _check_status(status, MATCH_STATUSES)
        query = query.where(Match.status == status)
    rows, total = _paged(session, query, page, per_page)
    items = [_match_item(m) for m in rows]
    return {"items": items, "total": total, "page": page, "per_page": per_page}


def get_match(
    session: Session, match_id: int, *, events_page: int = 1, events_per_page: int = 100
) -> dict[str, Any]:
    """One match: the list fields, its arena config, KPIs per team and robot, and a page of
    its events in order."""
    match = session.get(Match, match_id)
    if match is None:
        raise ServiceError(404, f"no match with id {match_id}")
    teams = session.scalars(select(TeamKpi).where(TeamKpi.match_id == match_id)).all()
    robots = session.scalars(select(RobotKpi).where(RobotKpi.match_id == match_id)).all()
    events, total = _paged(
        session,
        select(Event).where(Event.match_id == match_id).order_by(Event.seq),
        events_page,
        events_per_page,
        max_per_page=MAX_EVENTS_PER_PAGE,
    )
    return _match_item(match) | {
        "arena": match.arena,
        "variation": variation_label(match.arena),
        "error": match.error,
        "forfeited": match.forfeited,
        "faults": [match.faults_blue, match.faults_yellow],
        "wall_s": plain(match.wall_s),
        "created_at": iso(match.created_at),
        "has_replay": match.trajectory_path is not None,
        "team_kpis": [
            {"agent_id": k.agent_id} | {c: plain(getattr(k, c)) for c in TEAM_KPIS}
            for k in sorted(teams, key=lambda k: _SIDES.index(k.side))
        ],
        "robot_kpis": [
            {"agent_id": k.agent_id} | {c: plain(getattr(k, c)) for c in ROBOT_KPIS}
            for k in sorted(robots, key=lambda k: (_SIDES.index(k.side), k.robot))
        ],
        "events": {
            "items": [_event_item(e) for e in events],
            "total": total,
            "page": events_page,
            "per_page": events_per_page,
        },
    }


def match_version(session: Session, match_id: int) -> tuple | None:
    """A value that changes whenever the match's page would (its status and result; a
    recorded match never changes again); None: no such match."""
    row = session.execute(
        select(Match.status, Match.claimed_by, Match.finished_at, Match.trajectory_sha256).where(
            Match.id == match_id
        )
    ).one_or_none()
    return None if row is None else (row[0], row[1], iso(row[2]), row[3])


def _event_item(event: Event) -> dict[str, Any]:
    return {
        "seq": event.seq,
        "step": event.step,
        "sim_time_s": plain(event.sim_time_s),
        "kind": event.kind,
        "team": event.team,
        "robot": event.robot,
        "x": plain(event.x),
        "y": plain(event.y),
        "details": event.details,
    }
