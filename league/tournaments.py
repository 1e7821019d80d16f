"""The league's application API: what the command line and the web service both do with
tournaments, in one place, so both take the same path and the same checks.

- `schedule(db, refs, ...)` resolves the participants and stores a pending tournament with
  its planned matches;
- `run(db, id, ...)` plays its pending matches on an executor (the worker daemon does the
  same for every stored tournament);
- `cancel(db, id, user=...)` stops one (the runner stops its batches in flight within
  seconds, their matches not recorded);
- `progress_of(tournament)` is its progress and ETA, read from the stored counters.

Each refuses what a person can fix with a `LeagueError` subclass whose message says how; the
command line prints it, the web service turns it into an HTTP status.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from sqlalchemy.orm import Session

from league.db import Database
from league.models import FINAL_STATUSES, Tournament, User, utcnow
from league.registration import AgentRefError, resolve_participants
from league.runner import Progress, TournamentRunner
from league.schedule import FORMATS, LADDER, ScheduleError, TournamentConfig


class LeagueError(Exception):
    """A request the league refuses; the message says what to change."""


class InvalidRequest(LeagueError):
    """Participants or settings that cannot make a tournament."""


class NotFound(LeagueError):
    """No tournament (or agent) with that id."""


class NotAllowed(LeagueError):
    """The user may not do this to something that is someone else's."""


class Conflict(LeagueError):
    """The request does not fit the current state (a tournament that already ended)."""


class TooManyMatches(InvalidRequest):
    """A tournament that would plan more matches than the caller allows."""

    def __init__(self, planned: int, limit: int) -> None:
        super().__init__(
            f"{planned:,} matches is over the limit of {limit:,}: fewer agents or matches per pair"
        )
        self.planned = planned
        self.limit = limit


class Scheduled(NamedTuple):
    tournament_id: int
    planned: int  # matches planned now (an sprt plans its pairs round by round)


@dataclasses.dataclass(frozen=True, slots=True)
class TournamentProgress:
    """How far a tournament is, from its stored counters (no query of its matches)."""

    tournament_id: int
    status: str
    planned: int
    finished: int  # played or failed
    failed: int
    matches_per_s: float | None  # the running run's recent rate

    @property
    def remaining(self) -> int:
        return max(self.planned - self.finished, 0)

    @property
    def fraction(self) -> float:
        return self.finished / self.planned if self.planned else 0.0

    @property
    def eta_s(self) -> float | None:
        """Seconds until the planned matches are played, while it runs at a known rate."""
        if self.status != "running" or not self.matches_per_s or self.matches_per_s <= 0:
            return None
        return self.remaining / self.matches_per_s


def progress_of(tournament: Tournament) -> TournamentProgress:
    return TournamentProgress(
        tournament_id=tournament.id,
        status=tournament.status,
        planned=tournament.planned,
        finished=tournament.finished,
        failed=tournament.failed,
        matches_per_s=tournament.matches_per_s,
    )


# --- the tournament's life ----------------------------------------------------------------------


def schedule(
    db: Database,
    refs: Sequence[int | str],
    *,
    allow_paths: bool = True,
    format: str = "round-robin",
    name: str | None = None,
    created_by: str | None = None,
    max_matches: int | None = None,
    quota: Callable[[Session, TournamentConfig], None] | None = None,
    **settings: Any,
) -> Scheduled:
    """Store a pending tournament of the agents `refs` name with the `TournamentConfig`
    settings given; `max_matches` caps how many it may plan, and `quota` (a user's quotas:
    `league.quotas.schedule_check`) is asked before anything is stored: it refuses by
    raising a `LeagueError`.

    With `allow_paths` (the command line) a reference may also be a shipped bundle's folder
    or a bundle path, registered on first use; without it (a web request), only ids, names
    and built-ins. An empty list, an agent named twice and a retired agent are refused.
    """
    from league.store import create_tournament

    if format == LADDER:
        raise InvalidRequest(
            "a ladder is the league's standing competition, not a tournament to schedule: "
            f"choose one of {', '.join(FORMATS)}"
        )
    with db.session() as session:
        try:
            entrants = resolve_participants(session, refs, allow_paths=allow_paths)
        except AgentRefError as err:
            raise InvalidRequest(str(err)) from None
        try:
            config = TournamentConfig(
                format=format, agents=tuple(a.id for a in entrants), **settings
            )
            total = config.planned_total()
            if max_matches is not None and total > max_matches:
                raise TooManyMatches(total, max_matches)
            if quota is not None:
                quota(session, config)
            tournament = create_tournament(session, config, name=name, created_by=created_by)
        except (ScheduleError, ValueError) as err:
            raise InvalidRequest(str(err)) from None
        return Scheduled(tournament.id, tournament.planned)


def run(
    db: Database,
    tournament_id: int,
    *,
    data_dir: Path,
    workers: int | None = None,
    executor: str = "local",
    address: str | None = None,
    batch_size: int = 10,
    retry_failed: bool = False,
    on_progress: Callable[[Progress], None] | None = None,
) -> Tournament:
    """Play a tournament's pending matches (its failed ones too with `retry_failed`) on a new
    executor, `executor` "local" or "ray"; returns the tournament as it ended.

    Raises `InvalidRequest` for an executor that cannot be made, and the runner's
    `TournamentError` (nothing to run) and `RunInterrupted` (a result could not be recorded;
    running it again resumes it).
    """
    from league.executors import make_executor

    try:
        pool = make_executor(executor, workers=workers, address=address)
    except (ValueError, ImportError) as err:
        raise InvalidRequest(str(err)) from None
    with pool:
        runner = TournamentRunner(
            db, pool, data_dir=data_dir, batch_size=batch_size, progress=on_progress
        )
        return runner.run(tournament_id, retry_failed=retry_failed)


def cancel(db: Database, tournament_id: int, *, user: User | None) -> str:
    """Cancel a pending or running tournament; returns its new status. `user` None is the
    operator at the command line, who may cancel any; a user, their own (an admin: any).
    Matches already played stay recorded; a runner stops the tournament's batches in flight
    within seconds (nothing of them is recorded) and claims no more."""
    with db.session() as session:
        tournament = session.get(Tournament, tournament_id)
        if tournament is None:
            raise NotFound(f"no tournament with id {tournament_id}")
        if user is not None and not (user.is_admin or tournament.created_by == user.name):
            raise NotAllowed(f"tournament {tournament_id} was created by someone else")
        if tournament.status in FINAL_STATUSES:
            raise Conflict(f"tournament {tournament_id} is already {tournament.status}")
        tournament.status = "cancelled"
        tournament.updated_at = utcnow()
        return tournament.status
