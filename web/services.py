"""What the web service does, shared by the JSON API and the HTML pages.

Every write goes through one of these functions, so a page's form and an API call take the
same path and the same checks. Each raises `ServiceError(status, message)` for anything the
client can fix (bad input, not found, not allowed, conflict); routes turn it into a JSON error
or a message on the page. Nothing here plays a match: a tournament is only stored as pending,
and the worker process (`vsss worker`, started by `vsss serve`) runs it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from league import tournaments
from league.db import Database
from league.models import Agent, Match, Tournament, TournamentEntry, Upload, User, utcnow
from league.quotas import QuotaExceeded, check_upload_quota
from league.registration import AgentRefError, find_by_sha256, register_validated
from league.schedule import FORMATS
from league.settings import Settings

# the most matches one request may schedule, admins included (the scheduler's own cap is far
# higher, for the command line): a client cannot make the service insert a million rows in
# one call. A user's quotas (league.quotas, VSSS_QUOTA_*) are lower still.
MAX_WEB_MATCHES = 20_000
MAX_WEB_STEPS = 100_000  # match length a request may ask for (official mode is 24,000)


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


def upload_agent(
    db: Database, settings: Settings, user: User, data: bytes, *, ladder: bool = True
) -> tuple[Agent, bool]:
    """Store and register an uploaded bundle (.zip bytes); returns (agent, created). A new
    agent joins the ladder (`league.ladder`) unless `ladder` is False; an agent uploaded
    before keeps its own setting.

    The bytes are validated in full (archive limits, manifest, weights, a smoke test) in a
    sandboxed child process (`agents.sandbox`, under the settings' CPU, memory and wall-clock
    limits) before anything is written; a valid bundle is stored as
    `<bundle dir>/<sha256>.zip` in one step (`_store_new`). The same contents uploaded again
    give back the existing agent (created False).
    """
    from agents.manifest import BundleError
    from agents.sandbox import SandboxLimits, SandboxUnavailable, scrub_paths, validate_in_sandbox
    from league.registration import NameNotAllowed

    if not data:
        raise ServiceError(400, "the uploaded bundle is empty")
    if len(data) > settings.max_upload_bytes:
        raise ServiceError(
            413, f"the upload is {len(data):,} bytes, over the limit of "
            f"{settings.max_upload_bytes:,}"
        )  # fmt: skip
    with db.session() as session:  # before the costly part: a quota used up is told at once
        try:
            check_upload_quota(session, user, settings)
        except QuotaExceeded as err:
            raise ServiceError(429, str(err)) from None
    limits = SandboxLimits(cpu_s=settings.sandbox_cpu_s, wall_s=settings.sandbox_wall_s,
                           memory_mib=settings.sandbox_memory_mib)  # fmt: skip
    try:
        bundle = validate_in_sandbox(data, limits=limits, label="upload.zip")
    except BundleError as err:  # the message says what to fix, and names no server path
        raise ServiceError(422, f"the bundle was rejected: {scrub_paths(str(err))}") from None
    except SandboxUnavailable as err:
        raise ServiceError(503, str(err)) from None
    bundle_dir = settings.bundle_dir
    bundle_dir.mkdir(parents=True, exist_ok=True)
    final = bundle_dir / f"{bundle.sha256}.zip"
    with db.session() as session:
        existing = find_by_sha256(session, bundle.sha256)
        if existing is not None:
            return existing, False
        placed = _store_new(final, data)
        # the stored bytes are the validated ones: the league loads them from `final`
        kept = dataclasses.replace(bundle, source=final.absolute())
        try:
            agent = register_validated(
                session, kept, owner=user.name, owner_id=user.id, ladder=ladder
            )
        except AgentRefError as err:
            if placed:  # no agent refers to the file: do not keep it
                final.unlink(missing_ok=True)
            status = 403 if isinstance(err, NameNotAllowed) else 409
            raise ServiceError(status, str(err)) from None
        session.add(Upload(user_id=user.id, sha256=bundle.sha256))  # the quota counts these
        return agent, True


UPLOAD_PREFIX = ".upload-"  # a partly written upload, where no unnamed file could be used


def _store_new(final: Path, data: bytes) -> bool:
    """Write `data` as `final` unless that file exists; True if this call wrote it.

    The bytes go to an unnamed file in the bundle directory (O_TMPFILE), linked into place
    once complete: a process killed on the way leaves nothing behind. Where the system has no
    O_TMPFILE, a `.upload-*` file is renamed into place instead, and a kill can leave it:
    `remove_orphaned_uploads` clears those at start-up.
    """
    if final.exists():
        return False
    with contextlib.suppress(AttributeError, OSError):  # no O_TMPFILE: the named way below
        fd = os.open(final.parent, os.O_TMPFILE | os.O_WRONLY, 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
            try:
                os.link(f"/proc/self/fd/{f.fileno()}", final)  # follows the fd to the file
                return True
            except FileExistsError:  # the same contents, stored at the same moment
                return False
    fd, tmp_name = tempfile.mkstemp(prefix=UPLOAD_PREFIX, suffix=".zip", dir=final.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp_name, 0o644)
        os.replace(tmp_name, final)
        return True
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)


def remove_orphaned_uploads(settings: Settings, *, older_than_s: float = 0.0) -> int:
    """Delete the `.upload-*` files an upload killed half-way left in the bundle directory
    (for start-up: any such file then is no running upload's); returns how many. With
    `older_than_s`, only files last modified longer ago than that (another process of the
    same service may be writing one now)."""
    bundle_dir = settings.bundle_dir
    if not bundle_dir.is_dir():
        return 0
    cutoff = time.time() - older_than_s
    removed = 0
    for path in bundle_dir.glob(UPLOAD_PREFIX + "*"):
        with contextlib.suppress(FileNotFoundError):
            if path.is_symlink() or (path.is_file() and path.stat().st_mtime <= cutoff):
                path.unlink()
                removed += 1
    return removed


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
        agent = _managed_agent(session, user, agent_id)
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


def _managed_agent(session: Session, user: User, agent_id: int) -> Agent:
    """The agent `user` may manage (its owner or an admin): 404 when there is none, 403 when
    it is someone else's."""
    agent = session.get(Agent, agent_id)
    if agent is None:
        raise ServiceError(404, f"no agent with id {agent_id}")
    if not _may_manage(user, agent.owner_id):
        raise ServiceError(403, f"agent {agent.label} belongs to someone else")
    return agent


def set_ladder(db: Database, user: User, agent_id: int, ladder: bool) -> Agent:
    """Put an agent on the standing ladder or take it off (owner or admin); returns it. Its
    ladder games stay on the board either way. A retired agent has left the ladder for good:
    asking to put it back is a 409."""
    with db.session() as session:
        agent = _managed_agent(session, user, agent_id)
        if ladder and agent.retired_at is not None:
            raise ServiceError(409, f"agent {agent.label} is retired: it cannot join the ladder")
        agent.ladder = ladder
        session.flush()
        return agent


def transfer_name(db: Database, user: User, name: str, to: str | None) -> dict[str, Any]:
    """Give the agent name `name` to the user called `to` (None: the league's operator), an
    admin's decision; returns the name's record. The name's agents keep their uploaders; new
    versions under it are the new owner's to upload, no one else's."""
    from league.registration import NameNotAllowed, transfer_name

    if not user.is_admin:
        raise ServiceError(403, "only an admin can transfer an agent name")
    with db.session() as session:
        target = None
        if to is not None:
            target = session.scalars(select(User).where(User.name == to)).first()
            if target is None:
                raise ServiceError(404, f"no user named {to[:64]!r}")
        try:
            row = transfer_name(session, name, target)
        except NameNotAllowed as err:
            raise ServiceError(403, str(err)) from None
        except AgentRefError as err:
            raise ServiceError(422, str(err)) from None
        return {
            "name": row.name,
            "owner": None if target is None else target.name,
            "builtin": row.builtin,
            "transferred_at": row.transferred_at.isoformat(),
        }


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
    id, registered name or built-in, never by a path on the server. A user's quotas apply
    (admins are exempt): a request over one is 422 (matches, steps: asking again will not
    help), a user over theirs is 429 (pending tournaments: it passes once one ends)."""
    if name is not None and ("\x00" in name or len(name) > 200):
        raise ServiceError(422, "name must be at most 200 characters, with no NUL character")
    if steps is not None and not 1 <= steps <= MAX_WEB_STEPS:
        raise ServiceError(422, f"steps must be between 1 and {MAX_WEB_STEPS:,}")
    if format not in FORMATS:
        raise ServiceError(422, f"unknown format {format!r}: expected one of {', '.join(FORMATS)}")
    from league import quotas
    from league.settings import get_settings

    with _as_service_errors():
        try:
            scheduled = tournaments.schedule(
                db, agents, allow_paths=False, name=name, created_by=user.name,
                max_matches=MAX_WEB_MATCHES, quota=quotas.schedule_check(user, get_settings()),
                format=format, matches_per_pair=matches_per_pair, seed=seed, mode=mode,
                match_steps=steps, variation=variation,
            )  # fmt: skip
        except quotas.QuotaExceeded as err:
            status = 429 if isinstance(err, quotas.UsageOverQuota) else 422
            raise ServiceError(status, str(err)) from None
    return scheduled.tournament_id


def cancel_tournament(db: Database, user: User, tournament_id: int) -> str:
    """Cancel a pending or running tournament (its creator or an admin); returns the status.
    Matches already played stay recorded; the worker stops its batches in flight within
    seconds (their matches are not recorded)."""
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
