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

import collections
import dataclasses
import datetime as dt
import math
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy import ColumnElement, Select, func, or_, select
from sqlalchemy.orm import Session, selectinload

from analytics.kpis import ROBOT_KPIS, TEAM_KPIS
from analytics.ratings import fit_davidson, head_to_head
from arena.variation import Variation, profile_name
from league.leaderboard import distinct_games, leaderboard
from league.models import (
    MATCH_STATUSES,
    TOURNAMENT_STATUSES,
    Agent,
    Event,
    Match,
    RobotKpi,
    TeamKpi,
    Tournament,
    TournamentEntry,
)
from league.queries import games_frame
from web.charts import SvgCache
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


def _plain(value: Any) -> Any:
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
    """A value that changes whenever the agent's page would: its row (retired, owner) and
    each status's count, id sum and last id over its matches (statuses only move on, so a
    match that starts, ends or is released changes one of them). None: no such agent."""
    agent = session.get(Agent, agent_id)
    if agent is None:
        return None
    rows = session.execute(
        select(Match.status, func.count(Match.id), func.sum(Match.id), func.max(Match.id))
        .where(_involves(agent_id))
        .group_by(Match.status)
        .order_by(Match.status)
    ).all()
    row = (agent.name, agent.version, agent.owner, agent.owner_id, iso(agent.retired_at))
    return row, tuple(tuple(r) for r in rows)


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


def get_tournament(session: Session, tournament_id: int) -> dict[str, Any]:
    """One tournament (`tournament_view`) with its distinct games per pairing."""
    tournament = session.get(Tournament, tournament_id)
    if tournament is None:
        raise ServiceError(404, f"no tournament with id {tournament_id}")
    pairings = distinct_games(session, tournament_id=tournament_id)
    rows = [{k: _plain(v) for k, v in r.items()} for r in pairings.to_dict("records")]
    return tournament_view(tournament) | {"pairings": rows}


def _check_status(status: str, allowed: Sequence[str]) -> None:
    if status not in allowed:
        raise ServiceError(422, f"unknown status {status!r}: expected one of {', '.join(allowed)}")


# --- ratings ----------------------------------------------------------------------------------


# The latest leaderboard per (database, tournament), with the finished matches' fingerprint
# it was computed at. The bootstrap intervals cost about 0.3 s even for a small league (more
# under load), and the board only changes when a match is recorded, so most views are a
# lookup. While one thread recomputes a board that a new match made stale, the others are
# served the previous one (stale while revalidating: under 50 clients a new result must not
# set 50 threads refitting the same model); only a board never computed is waited for.
@dataclasses.dataclass
class _Board:
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)
    version: tuple | None = None
    rows: list[dict[str, Any]] = dataclasses.field(default_factory=list)


class BoardCache:
    """The latest leaderboards of one app, the least recently used dropped past `size`."""

    def __init__(self, size: int = 64) -> None:
        self.size = size
        self._boards: collections.OrderedDict[tuple, _Board] = collections.OrderedDict()
        self._lock = threading.Lock()

    def board(self, session: Session, tournament_id: int | None) -> _Board:
        bind = session.get_bind()
        key = (str(bind.url), id(bind), tournament_id)
        with self._lock:
            board = self._boards.get(key)
            if board is None:
                board = self._boards[key] = _Board()
            self._boards.move_to_end(key)
            while len(self._boards) > self.size:
                self._boards.popitem(last=False)
        return board


def board_version(session: Session, tournament_id: int | None = None) -> tuple:
    """A value that changes whenever a match is recorded (in the tournament, if given): a
    cache key for anything drawn from the finished matches."""
    query = select(func.count(Match.id), func.max(Match.id), func.max(Match.finished_at)).where(
        Match.status.in_(("finished", "failed"))
    )
    if tournament_id is not None:
        query = query.where(Match.tournament_id == tournament_id)
    count, last_id, last_at = session.execute(query).one()
    return (count, last_id, None if last_at is None else str(last_at))


def leaderboard_snapshot(
    session: Session, boards: BoardCache, *, tournament_id: int | None = None
) -> tuple[tuple, list[dict[str, Any]]]:
    """(version, rows): the leaderboard and the `board_version` it was computed at, which is
    the current one unless another thread is recomputing it right now (then the previous
    board, at most one recompute behind)."""
    current = board_version(session, tournament_id)
    if not current[0]:  # nothing recorded (or no such tournament): no entry to evict others
        return current, []
    board = boards.board(session, tournament_id)
    if board.version == current:
        return board.version, board.rows
    if board.version is not None and not board.lock.acquire(blocking=False):
        return board.version, board.rows  # someone else is recomputing: serve the last one
    if board.version is None:
        board.lock.acquire()  # the first board of this league: wait for whoever computes it
    try:
        if board.version != current:
            frame = leaderboard(session, tournament_id=tournament_id)
            board.rows = [{k: _plain(v) for k, v in r.items()} for r in frame.to_dict("records")]
            board.version = current
        return board.version, board.rows
    finally:
        board.lock.release()


def leaderboard_rows(
    session: Session, boards: BoardCache, *, tournament_id: int | None = None
) -> list[dict[str, Any]]:
    """The leaderboard (league.leaderboard.COLUMNS per row, best Elo first) with agent ids.

    Over every finished match, or one tournament's; a tournament with no finished match yet
    (or one that does not exist) has an empty board. See `leaderboard_snapshot`.
    """
    return versioned_leaderboard(session, boards, tournament_id=tournament_id)[1]


def versioned_leaderboard(
    session: Session, boards: BoardCache, *, tournament_id: int | None = None
) -> tuple[tuple, list[dict[str, Any]]]:
    """(version, rows): `leaderboard_rows` and the `board_version` those rows are at (a
    page cached under that version holds exactly that board)."""
    version, rows = leaderboard_snapshot(session, boards, tournament_id=tournament_id)
    ids = {a.label: a.id for a in session.scalars(select(Agent))}
    return version, [{"agent_id": ids.get(r["agent"])} | dict(r) for r in rows]


def database_key(session: Session) -> tuple[str, int]:
    """Which league a cached value belongs to (one process may serve several, as tests do)."""
    bind = session.get_bind()
    return (str(bind.url), id(bind))


def cached_head_to_head(
    session: Session, cache: SvgCache, tournament_id: int | None = None
) -> dict[str, Any]:
    """`head_to_head_view`, kept in `cache` by league (or tournament) `board_version`: a new
    result computes it again, other views are a lookup. An empty result (no finished match,
    an unknown tournament) costs one query and is not kept, so made-up tournament ids take
    no room from real ones. The dict is shared: callers must not change it."""
    version = board_version(session, tournament_id)
    if not version[0]:
        return head_to_head_view(session, tournament_id)
    key = ("head-to-head", database_key(session), tournament_id, version)
    return cache.get(key, lambda: head_to_head_view(session, tournament_id))


def head_to_head_view(session: Session, tournament_id: int | None = None) -> dict[str, Any]:
    """Who beat whom: square matrices over the agents, in Elo order (the leaderboard's).

    `points[i][j]` is the points agent i took from its games against agent j (win 1, draw
    0.5, over both colours), `score[i][j]` the same per game and `goal_diff[i][j]` i's goals
    minus j's; all three are None where the two never met and on the diagonal. `games[i][j]`
    counts their games (0 where they never met).
    """
    games = games_frame(session, tournament_id=tournament_id)
    if games.empty:
        return {"agents": [], "points": [], "score": [], "goal_diff": [], "games": []}
    # the leaderboard sorts the Davidson point estimates; its bootstrap does not move them
    order = list(fit_davidson(games).elo.sort_index().sort_values(ascending=False).index)
    score, goal_diff = (m.reindex(index=order, columns=order) for m in head_to_head(games))
    pairs = pd.concat(
        [games[["blue", "yellow"]], games[["yellow", "blue"]].set_axis(["blue", "yellow"], axis=1)]
    )
    counts = pd.crosstab(pairs["blue"], pairs["yellow"]).reindex(
        index=order, columns=order, fill_value=0
    )
    points = score * counts

    def matrix(frame: pd.DataFrame) -> list[list[Any]]:
        return [[_plain(v) for v in row] for row in frame.to_numpy(dtype=float).tolist()]

    return {
        "agents": order,
        "points": matrix(points),
        "score": matrix(score),
        "goal_diff": matrix(goal_diff),
        "games": counts.astype(int).to_numpy().tolist(),
    }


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
        "wall_s": _plain(match.wall_s),
        "created_at": iso(match.created_at),
        "has_replay": match.trajectory_path is not None,
        "team_kpis": [
            {"agent_id": k.agent_id} | {c: _plain(getattr(k, c)) for c in TEAM_KPIS}
            for k in sorted(teams, key=lambda k: _SIDES.index(k.side))
        ],
        "robot_kpis": [
            {"agent_id": k.agent_id} | {c: _plain(getattr(k, c)) for c in ROBOT_KPIS}
            for k in sorted(robots, key=lambda k: (_SIDES.index(k.side), k.robot))
        ],
        "events": {
            "items": [_event_item(e) for e in events],
            "total": total,
            "page": events_page,
            "per_page": events_per_page,
        },
    }


def _event_item(event: Event) -> dict[str, Any]:
    return {
        "seq": event.seq,
        "step": event.step,
        "sim_time_s": _plain(event.sim_time_s),
        "kind": event.kind,
        "team": event.team,
        "robot": event.robot,
        "x": _plain(event.x),
        "y": _plain(event.y),
        "details": event.details,
    }
