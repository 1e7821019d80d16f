"""What one user may ask of the league: the quotas of `league.settings` (`VSSS_QUOTA_*`).

- `quota_pending_tournaments`: tournaments of theirs pending or running at once;
- `quota_matches_per_request`: matches one request may plan (an sprt: its most);
- `quota_match_steps`: the length of each match, in steps;
- `quota_uploads_per_day`: agents registered from their uploads in the last 24 hours.

Admins are exempt, and so is the command line (`user` None: the operator). The standing
ladder's matches (`league.ladder`) count against nobody: the ladder is the league's. A refusal is a
`QuotaExceeded` whose message names the quota and its value: `RequestOverQuota` for a
request that asks more than a user may (asking again will not help: HTTP 422), `UsageOverQuota`
for what the user has already used (it passes with time: HTTP 429).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from league.models import Tournament, Upload, User, utcnow
from league.schedule import LADDER, TournamentConfig
from league.settings import Settings
from league.tournaments import InvalidRequest, LeagueError

OPEN_STATUSES = ("pending", "running")
UPLOAD_WINDOW = dt.timedelta(hours=24)

QuotaCheck = Callable[[Session, TournamentConfig], None]
"""Refuses (raises a `QuotaExceeded`) a tournament about to be stored, or returns."""


class QuotaExceeded(LeagueError):
    """A request over one of the user's quotas; `quota` names the setting, `limit` its value."""

    def __init__(self, message: str, *, quota: str, limit: int) -> None:
        super().__init__(message)
        self.quota = quota
        self.limit = limit


class RequestOverQuota(QuotaExceeded, InvalidRequest):
    """The request itself asks more than a user may (matches, steps): change the request."""


class UsageOverQuota(QuotaExceeded):
    """The user has used the quota up (pending tournaments, uploads): wait, or cancel one."""


def exempt(user: User | None) -> bool:
    """The operator (no user) and admins have no quotas."""
    return user is None or user.is_admin


def schedule_check(user: User | None, settings: Settings) -> QuotaCheck | None:
    """The check `league.tournaments.schedule` runs before storing `user`'s tournament, or
    None for someone exempt."""
    if exempt(user):
        return None

    def check(session: Session, config: TournamentConfig) -> None:
        check_schedule_quota(session, user, config, settings)

    return check


def check_schedule_quota(
    session: Session, user: User, config: TournamentConfig, settings: Settings
) -> None:
    """Refuse `user`'s tournament `config` if it is over a quota (admins: never)."""
    if exempt(user):
        return
    planned = config.planned_total()
    if planned > settings.quota_matches_per_request:
        limit = settings.quota_matches_per_request
        raise RequestOverQuota(
            f"quota exceeded: at most {limit:,} matches per request (quota_matches_per_request); "
            f"this one plans {planned:,}: fewer agents or matches per pair",
            quota="quota_matches_per_request",
            limit=limit,
        )
    steps = config.arena_config().steps_per_match
    if steps > settings.quota_match_steps:
        limit = settings.quota_match_steps
        raise RequestOverQuota(
            f"quota exceeded: matches of at most {limit:,} steps (quota_match_steps); "
            f"this one asks for {steps:,}",
            quota="quota_match_steps",
            limit=limit,
        )
    pending = session.scalar(
        select(func.count())
        .select_from(Tournament)
        .where(
            Tournament.created_by == user.name,
            Tournament.status.in_(OPEN_STATUSES),
            Tournament.format != LADDER,
        )
    )
    if pending >= settings.quota_pending_tournaments:
        limit = settings.quota_pending_tournaments
        raise UsageOverQuota(
            f"quota exceeded: at most {limit:,} tournaments pending or running per user "
            f"(quota_pending_tournaments); you have {pending:,}: wait for one to end, or "
            "cancel one",
            quota="quota_pending_tournaments",
            limit=limit,
        )


def check_upload_quota(session: Session, user: User | None, settings: Settings) -> None:
    """Refuse `user`'s upload if they registered `quota_uploads_per_day` agents in the last
    24 hours (admins and the operator: never). Call it before the bundle is validated."""
    if exempt(user):
        return
    since = utcnow() - UPLOAD_WINDOW
    uploaded = list(
        session.scalars(
            select(Upload.created_at)
            .where(Upload.user_id == user.id, Upload.created_at >= since)
            .order_by(Upload.created_at)
        )
    )
    limit = settings.quota_uploads_per_day
    if len(uploaded) < limit:
        return
    # the oldest upload that counts leaves the window first (0 allowed: never again)
    oldest = uploaded[len(uploaded) - limit] if limit else None
    when = ""
    if oldest is not None:
        if oldest.tzinfo is None:
            oldest = oldest.replace(tzinfo=dt.UTC)  # SQLite drops the zone
        free = (oldest + UPLOAD_WINDOW).astimezone(dt.UTC)
        when = f": the next one is possible at {free:%Y-%m-%d %H:%M} UTC"
    raise UsageOverQuota(
        f"quota exceeded: at most {limit:,} uploads per day (quota_uploads_per_day); you "
        f"uploaded {len(uploaded):,} in the last 24 hours{when}",
        quota="quota_uploads_per_day",
        limit=limit,
    )
