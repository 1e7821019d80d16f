"""Leaderboards as stored results: fitted by the tournament worker, read by the web service.

A board (the table of `league.leaderboard`, its intervals and the head-to-head matrices) is
stored per scope, the whole league (`LEAGUE`) or one tournament, with the fingerprint of the
finished matches it reflects (`Fingerprint.version`). The web service reads it and never
fits anything in a request; 50 visitors cost 50 lookups, not 50 fits.

`BoardKeeper` keeps the boards in step, in a thread of the tournament worker (`vsss worker`,
the worker `vsss serve` starts). Every `TICK_S` it compares each scope's matches with its
stored board:

- A board behind its matches is refitted at most every `REFIT_S` seconds, with the analytic
  intervals (a few milliseconds; `league.leaderboard.board_frame`): during a tournament the
  board follows the results a few seconds behind.
- A board whose matches have not changed for `QUIET_S` seconds, or whose tournament has
  ended (for the league board: no tournament is pending or running), is refitted with the
  bootstrap, which is what a final board shows; while matches keep coming, a bootstrap board
  is also fitted every `BOOTSTRAP_EVERY_S`, so a long tournament's board says when its
  bootstrap last ran and it is never long ago.
- A scope whose matches are gone (its tournament deleted) loses its board.
- A ladder (`league.ladder`) keeps its history: each bootstrap board of a ladder that has
  recorded matches since its last one is also stored as a `RatingSnapshot` set (method
  davidson: Elo, its interval and games per agent), which `league.ladder.rating_history`
  reads. A ladder never ends, so its board is refitted as a running tournament's is.

Several keepers (workers on one PostgreSQL database) may write the same board; the last
write wins, and a write that loses a race for a new row is dropped (the other keeper's board
is as new).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging
import math
import threading
import time
from typing import Any

import pandas as pd
from sqlalchemy import delete, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, load_only

from analytics.ratings import head_to_head
from analytics.repeats import distinct_by_pairing
from league.db import Database
from league.leaderboard import board_frame
from league.models import (
    FINAL_STATUSES,
    Agent,
    Match,
    RatingSnapshot,
    StoredBoard,
    Tournament,
    utcnow,
)
from league.queries import games_frame, team_kpi_frame
from league.schedule import LADDER

log = logging.getLogger(__name__)

LEAGUE = "league"
TICK_S = 0.5  # how often the keeper looks at the matches
REFIT_S = 3.0  # a board behind its matches is refitted at most this often
QUIET_S = 10.0  # ... and with the bootstrap once its matches stay unchanged this long
BOOTSTRAP_EVERY_S = 120.0  # the bootstrap at least this often while matches keep coming
TICK_BUDGET_S = 2.0  # a tick stops starting fits past this (the rest wait for the next)
RECORDED = ("finished", "failed")


def scope_of(tournament_id: int | None) -> str:
    return LEAGUE if tournament_id is None else f"tournament:{tournament_id}"


@dataclasses.dataclass(frozen=True, slots=True)
class Fingerprint:
    """The recorded (finished or failed) matches of a scope, as one comparable value: it
    changes whenever a match is recorded or deleted."""

    matches: int
    last_id: int | None
    last_at: str | None

    @property
    def version(self) -> str:
        return f"{self.matches}:{self.last_id}:{self.last_at}"


def fingerprint(session: Session, tournament_id: int | None = None) -> Fingerprint:
    """The recorded matches of the league (or of one tournament), in one query."""
    query = select(func.count(Match.id), func.max(Match.id), func.max(Match.finished_at)).where(
        Match.status.in_(RECORDED)
    )
    if tournament_id is not None:
        query = query.where(Match.tournament_id == tournament_id)
    count, last_id, last_at = session.execute(query).one()
    return Fingerprint(count, last_id, None if last_at is None else str(last_at))


def fingerprints(session: Session) -> dict[int | None, Fingerprint]:
    """Every scope that has recorded matches: tournament id (None: the league) -> its
    fingerprint; one grouped query."""
    rows = session.execute(
        select(
            Match.tournament_id, func.count(Match.id), func.max(Match.id),
            func.max(Match.finished_at),
        )
        .where(Match.status.in_(RECORDED))
        .group_by(Match.tournament_id)
    ).all()  # fmt: skip
    found: dict[int | None, Fingerprint] = {}
    for tid, count, last_id, last_at in rows:
        if tid is not None:
            found[tid] = Fingerprint(count, last_id, None if last_at is None else str(last_at))
    if rows:
        found[None] = Fingerprint(
            sum(r[1] for r in rows),
            max(r[2] for r in rows),
            max((str(r[3]) for r in rows if r[3] is not None), default=None),
        )
    return found


# --- fitting ------------------------------------------------------------------------------------


def _json_value(value: Any) -> Any:
    """A JSON value: numpy scalars as Python numbers, NaN and infinities as None."""
    if value is None or isinstance(value, str | bool):
        return value
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def head_to_head_board(games: pd.DataFrame, order: list[str]) -> dict[str, Any]:
    """Who beat whom, square matrices over the agents in `order` (the board's, best Elo
    first): `points[i][j]` the points agent i took from its games against j (win 1, draw
    0.5, over both colours), `score[i][j]` the same per game, `goal_diff[i][j]` i's goals
    minus j's (all three None where the two never met and on the diagonal), `games[i][j]`
    their games (0 where they never met)."""
    if games.empty:
        return {"agents": [], "points": [], "score": [], "goal_diff": [], "games": []}
    score, goal_diff = (m.reindex(index=order, columns=order) for m in head_to_head(games))
    pairs = pd.concat(
        [games[["blue", "yellow"]], games[["yellow", "blue"]].set_axis(["blue", "yellow"], axis=1)]
    )
    counts = pd.crosstab(pairs["blue"], pairs["yellow"]).reindex(
        index=order, columns=order, fill_value=0
    )
    points = score * counts

    def matrix(frame: pd.DataFrame) -> list[list[Any]]:
        return [[_json_value(v) for v in row] for row in frame.to_numpy(dtype=float).tolist()]

    return {
        "agents": list(order),
        "points": matrix(points),
        "score": matrix(score),
        "goal_diff": matrix(goal_diff),
        "games": counts.astype(int).to_numpy().tolist(),
    }


@dataclasses.dataclass(frozen=True, slots=True)
class BoardContent:
    """What a stored board holds: `rows` (`league.leaderboard.COLUMNS` and the agent's id
    per row, best Elo first), `head_to_head` (`head_to_head_board`) and `pairings` (the
    distinct games per pairing, `league.leaderboard.distinct_games`), JSON values only."""

    rows: list[dict[str, Any]]
    head_to_head: dict[str, Any]
    pairings: list[dict[str, Any]]


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    return [{k: _json_value(v) for k, v in r.items()} for r in frame.to_dict("records")]


def fit_board(
    session: Session, tournament_id: int | None = None, *, intervals: str = "bootstrap"
) -> BoardContent:
    """A scope's board as its matches are now."""
    games = games_frame(session, tournament_id=tournament_id)
    kpis = team_kpi_frame(session, tournament_id=tournament_id)
    frame = board_frame(games, kpis, intervals=intervals)
    ids = {a.label: a.id for a in session.scalars(select(Agent))}
    rows = [{"agent_id": ids.get(r["agent"])} | r for r in _records(frame)]
    return BoardContent(
        rows=rows,
        head_to_head=head_to_head_board(games, [r["agent"] for r in rows]),
        pairings=_records(distinct_by_pairing(games)),
    )


def refit(
    db: Database, tournament_id: int | None = None, *, intervals: str = "bootstrap"
) -> StoredBoard | None:
    """Fit one scope's board now and store it; returns it (None when the scope has no
    recorded match, whose board, if any, is removed)."""
    start = time.perf_counter()
    scope = scope_of(tournament_id)
    with db.session() as session:
        current = fingerprint(session, tournament_id)
        if not current.matches:
            session.execute(delete(StoredBoard).where(StoredBoard.scope == scope))
            return None
        content = fit_board(session, tournament_id, intervals=intervals)
        now = utcnow()
        board = session.get(StoredBoard, scope)
        if board is None:
            board = StoredBoard(scope=scope, tournament_id=tournament_id)
            session.add(board)
        board.version = current.version
        board.matches = current.matches
        board.intervals = intervals
        board.rows = content.rows
        board.head_to_head = content.head_to_head
        board.pairings = content.pairings
        board.fitted_at = now
        board.fit_s = time.perf_counter() - start
        if intervals == "bootstrap":
            board.bootstrap_at = now
            if tournament_id is not None:
                _ladder_history(session, tournament_id, content.rows)
        try:
            session.flush()
        except IntegrityError:  # another keeper stored this scope's first board just now
            session.rollback()
            log.debug("board %s: another keeper stored it first", scope)
            return None
        session.expunge(board)
        return board


def _ladder_history(session: Session, tournament_id: int, rows: list[dict[str, Any]]) -> int:
    """Store a ladder's bootstrap board as a davidson `RatingSnapshot` set, unless it is not
    a ladder's or the ladder's last set saw as many matches; returns the rows written."""
    if session.scalar(select(Tournament.format).where(Tournament.id == tournament_id)) != LADDER:
        return 0
    seen = sum(int(r["games"] or 0) for r in rows) // 2  # each game counts for two agents
    last = session.scalar(
        select(func.max(RatingSnapshot.matches_seen)).where(
            RatingSnapshot.tournament_id == tournament_id, RatingSnapshot.method == "davidson"
        )
    )
    if last == seen:
        return 0
    snapshots = [
        RatingSnapshot(
            tournament_id=tournament_id,
            method="davidson",
            agent_id=r["agent_id"],
            rating=r["elo"],
            low=r["elo_low"],
            high=r["elo_high"],
            games=int(r["games"]),
            matches_seen=seen,
        )
        for r in rows
        if r.get("agent_id") is not None and r.get("elo") is not None
    ]
    session.add_all(snapshots)
    return len(snapshots)


def read_board(session: Session, tournament_id: int | None = None) -> StoredBoard | None:
    """The stored board of the league (or of one tournament), None if none is stored yet."""
    return session.get(StoredBoard, scope_of(tournament_id))


# --- keeping them in step ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, slots=True)
class _Stored:
    version: str
    intervals: str
    fitted_at: dt.datetime
    bootstrap_at: dt.datetime | None


def _aware(value: dt.datetime | None) -> dt.datetime | None:
    if value is not None and value.tzinfo is None:
        return value.replace(tzinfo=dt.UTC)  # SQLite drops the zone
    return value


class BoardKeeper:
    """Keeps every stored board in step with its matches (the module docstring says how
    often and with which intervals). `tick()` does one round; `start()` runs rounds every
    `tick_s` in a thread until `stop()`."""

    def __init__(
        self,
        db: Database,
        *,
        refit_s: float = REFIT_S,
        quiet_s: float = QUIET_S,
        bootstrap_every_s: float = BOOTSTRAP_EVERY_S,
        tick_s: float = TICK_S,
        budget_s: float = TICK_BUDGET_S,
    ) -> None:
        self.db = db
        self.refit_s = refit_s
        self.quiet_s = quiet_s
        self.bootstrap_every_s = bootstrap_every_s
        self.tick_s = tick_s
        self.budget_s = budget_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # scope -> when this keeper first fitted it with no bootstrap since (monotonic s)
        self._unbooted: dict[str, float] = {}

    def tick(self, *, final: bool = False) -> list[tuple[str, str]]:
        """One round: refit what is due; with `final`, every board that is behind or
        analytic gets the bootstrap now (what a run that ends leaves). Returns the
        (scope, intervals) refitted, in order."""
        started = time.monotonic()
        with self.db.session() as session:
            current = fingerprints(session)
            stored = {
                b.scope: _Stored(
                    b.version, b.intervals, _aware(b.fitted_at), _aware(b.bootstrap_at)
                )
                for b in session.scalars(
                    select(StoredBoard).options(
                        load_only(
                            StoredBoard.scope, StoredBoard.version, StoredBoard.intervals,
                            StoredBoard.fitted_at, StoredBoard.bootstrap_at,
                        )
                    )
                )
            }  # fmt: skip
            settled = self._settled(session)
            gone = set(stored) - {scope_of(t) for t in current}
            if gone:
                session.execute(delete(StoredBoard).where(StoredBoard.scope.in_(gone)))
        done = []
        # the league first, then the tournaments that recorded a match last
        order = sorted(current, key=lambda t: (t is not None, -(current[t].last_id or 0)))
        for tid in order:
            if not final and time.monotonic() - started > self.budget_s:
                break
            scope = scope_of(tid)
            intervals = self._due(scope, current[tid], stored.get(scope), final or settled(tid))
            if intervals is None:
                continue
            if refit(self.db, tid, intervals=intervals) is not None:
                done.append((scope, intervals))
                if intervals == "bootstrap":
                    self._unbooted.pop(scope, None)
                else:
                    self._unbooted.setdefault(scope, time.monotonic())
        return done

    def _settled(self, session: Session):
        """tournament id -> whether its board is final: its tournament ended (the league's:
        no tournament is pending or running)."""
        statuses = dict(
            session.execute(
                select(Tournament.id, Tournament.status).where(
                    Tournament.status.not_in(FINAL_STATUSES)
                )
            ).all()
        )

        def settled(tid: int | None) -> bool:
            return not statuses if tid is None else tid not in statuses

        return settled

    def _due(
        self, scope: str, current: Fingerprint, board: _Stored | None, settled: bool
    ) -> str | None:
        """The intervals to refit `scope` with now, or None if its board may stay."""
        now = utcnow()
        if board is None:
            return "bootstrap" if settled else "analytic"
        age = (now - board.fitted_at).total_seconds()
        if board.version != current.version:
            if settled:
                return "bootstrap"
            if age < self.refit_s:
                return None
            since = self._unbooted.get(scope)
            booted = board.bootstrap_at
            if booted is not None:
                stale = (now - booted).total_seconds() >= self.bootstrap_every_s
            else:
                stale = since is not None and time.monotonic() - since >= self.bootstrap_every_s
            return "bootstrap" if stale else "analytic"
        if board.intervals == "analytic" and (settled or age >= self.quiet_s):
            return "bootstrap"
        return None

    # --- the thread ---------------------------------------------------------------------
    def start(self) -> BoardKeeper:
        """Run `tick` every `tick_s` in a daemon thread (errors are logged, the next tick
        tries again)."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="vsss-board-keeper", daemon=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.wait(self.tick_s):
            try:
                self.tick()
            except Exception:  # the database busy or gone: the next tick tries again
                log.exception("board keeper: the boards could not be refreshed")

    def stop(self, *, final: bool = False) -> None:
        """Stop the thread (after the round in progress); with `final`, one last round
        that leaves every board on the bootstrap."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if final:
            try:
                self.tick(final=True)
            except Exception:
                log.exception("board keeper: the final boards could not be stored")


def refresh_boards(db: Database) -> list[tuple[str, str]]:
    """Bring every stored board up to date with bootstrap intervals, at once (what the
    worker's keeper leaves at the end of a run; the tests' and scripts' way to do it)."""
    return BoardKeeper(db).tick(final=True)
