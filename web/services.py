"""What the web service does, shared by the JSON API and the HTML pages.

Every write goes through one of these functions, so a page's form and an API call take the
same path and the same checks. Each raises `ServiceError(status, message)` for anything the
client can fix (bad input, not found, not allowed, conflict); routes turn it into a JSON error
or a message on the page. Nothing here plays a match: a tournament is only stored as pending,
and the worker process (`vsss worker`, started by `vsss serve`) runs it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from league import tournaments
from league.db import Database
from league.models import Agent, Match, Tournament, TournamentEntry, User, utcnow
from league.registration import AgentRefError, find_by_sha256, register_validated
from league.schedule import FORMATS
from league.settings import Settings

# the most matches one request may schedule (the scheduler's own cap is far higher, for the
# command line): a client cannot make the service insert a million rows in one call
MAX_WEB_MATCHES = 20_000
MAX_WEB_STEPS = 100_000  # match length a request may ask for (official mode is 15,000)


class ServiceError(Exception):
    """A request the service refuses, with the HTTP status that says why."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def _may_manage(user: User, owner_id: int | None) -> bool:
    """Admins manage everything; a user manages what they uploaded. Agents registered from
    the command line (no owner_id) and built-ins are an admin's."""
    return user.is_admin or (owner_id is not None and owner_id == user.id)


# --- agents -----------------------------------------------------------------------------------


def upload_agent(db: Database, settings: Settings, user: User, data: bytes) -> tuple[Agent, bool]:
    """Store and register an uploaded bundle (.zip bytes); returns (agent, created).

    The bytes are validated in full (archive limits, manifest, weights, a smoke test) before
    anything is kept; a valid bundle is stored as `<bundle dir>/<sha256>.zip`. The same
    contents uploaded again give back the existing agent (created False).
    """
    from agents.bundle import load_bundle, validate_bundle

    if not data:
        raise ServiceError(400, "the uploaded bundle is empty")
    if len(data) > settings.max_upload_bytes:
        raise ServiceError(
            413, f"the upload is {len(data):,} bytes, over the limit of "
            f"{settings.max_upload_bytes:,}"
        )  # fmt: skip
    bundle_dir = settings.bundle_dir
    bundle_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=".upload-", suffix=".zip", dir=bundle_dir)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        try:
            bundle = validate_bundle(tmp)
        except ValueError as err:  # every BundleError: the message says what to fix
            raise ServiceError(422, f"the bundle was rejected: {err}") from None
        final = bundle_dir / f"{bundle.sha256}.zip"
        with db.session() as session:
            existing = find_by_sha256(session, bundle.sha256)
            if existing is not None:
                return existing, False
            placed = not final.exists()
            if placed:
                os.replace(tmp, final)
            # the stored copy (the same bytes, already smoke-tested) is what the league loads
            kept = load_bundle(final)
            try:
                agent = register_validated(session, kept, owner=user.name, owner_id=user.id)
            except AgentRefError as err:
                if placed:  # no agent refers to the file: do not keep it
                    final.unlink(missing_ok=True)
                raise ServiceError(409, str(err)) from None
            return agent, True
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def agent_has_history(session: Session, agent_id: int) -> bool:
    """Whether any match or tournament refers to the agent (then it is retired, not deleted)."""
    played = session.scalar(
        select(func.count())
        .select_from(Match)
        .where(or_(Match.blue_id == agent_id, Match.yellow_id == agent_id))
    )
    entered = session.scalar(
        select(func.count())
        .select_from(TournamentEntry)
        .where(TournamentEntry.agent_id == agent_id)
    )
    return bool(played or entered)


def delete_agent(db: Database, settings: Settings, user: User, agent_id: int) -> str:
    """Delete an agent (owner or admin), or retire it if results refer to it.

    Returns "deleted" or "retired". A retired agent keeps its rows and file, so no recorded
    result is lost; it can no longer enter tournaments.
    """
    with db.session() as session:
        agent = session.get(Agent, agent_id)
        if agent is None:
            raise ServiceError(404, f"no agent with id {agent_id}")
        if not _may_manage(user, agent.owner_id):
            raise ServiceError(403, f"agent {agent.label} belongs to someone else")
        if agent.retired_at is not None:
            return "retired"
        if agent_has_history(session, agent_id):
            agent.retired_at = utcnow()
            return "retired"
        stored = Path(agent.source)
        session.delete(agent)
        session.flush()
    # only files the service itself stored are removed (never a path registered from the CLI)
    if stored.parent.resolve() == settings.bundle_dir.resolve():
        with contextlib.suppress(FileNotFoundError):
            stored.unlink()
    return "deleted"


# --- tournaments ------------------------------------------------------------------------------

# what each refusal of the league's application API is, over HTTP
_STATUS = {
    tournaments.InvalidRequest: 422,
    tournaments.NotFound: 404,
    tournaments.NotAllowed: 403,
    tournaments.Conflict: 409,
}


@contextlib.contextmanager
def _as_service_errors() -> Iterator[None]:
    """The league's refusals as `ServiceError`s with their HTTP status."""
    try:
        yield
    except tournaments.TooManyMatches as err:
        raise ServiceError(
            422, f"{err.planned:,} matches is over the web service's limit of {err.limit:,}: "
            "fewer agents or matches per pair"
        ) from None  # fmt: skip
    except tournaments.LeagueError as err:
        raise ServiceError(_STATUS.get(type(err), 422), str(err)) from None


def schedule_tournament(
    db: Database,
    user: User,
    *,
    agents: Sequence[int | str],
    format: str = "round-robin",
    matches_per_pair: int = 10,
    mode: str = "match",
    steps: int | None = None,
    seed: int = 1,
    name: str | None = None,
    variation: str | None = None,
) -> int:
    """Store a pending tournament for the worker to run; returns its id. Agents are named by
    id, registered name or built-in, never by a path on the server."""
    if name is not None and ("\x00" in name or len(name) > 200):
        raise ServiceError(422, "name must be at most 200 characters, with no NUL character")
    if steps is not None and not 1 <= steps <= MAX_WEB_STEPS:
        raise ServiceError(422, f"steps must be between 1 and {MAX_WEB_STEPS:,}")
    if format not in FORMATS:
        raise ServiceError(422, f"unknown format {format!r}: expected one of {', '.join(FORMATS)}")
    with _as_service_errors():
        scheduled = tournaments.schedule(
            db, agents, allow_paths=False, name=name, created_by=user.name,
            max_matches=MAX_WEB_MATCHES, format=format, matches_per_pair=matches_per_pair,
            seed=seed, mode=mode, match_steps=steps, variation=variation,
        )  # fmt: skip
    return scheduled.tournament_id


def cancel_tournament(db: Database, user: User, tournament_id: int) -> str:
    """Cancel a pending or running tournament (its creator or an admin); returns the status.
    Matches already played stay recorded; the worker stops at its next batch."""
    with _as_service_errors():
        return tournaments.cancel(db, tournament_id, user=user)


def progress(tournament: Tournament) -> dict[str, Any]:
    """Planned, finished and failed matches, the fraction done and an ETA in seconds."""
    p = tournaments.progress_of(tournament)
    return {
        "planned": p.planned,
        "finished": p.finished,
        "failed": p.failed,
        "fraction": round(p.fraction, 4),
        "eta_s": None if p.eta_s is None else round(p.eta_s, 1),
    }
