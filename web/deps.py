"""Request dependencies, as `Annotated` aliases a route names in its signature:

- `DatabaseDep`: the league database of this app (opened and migrated on first use);
- `SessionDep`: a session on it for the request, committed at its end;
- `SettingsDep`: the runtime settings (`VSSS_*`);
- `CurrentUser`: the user of the request's bearer token (401 without a valid one);
- `CachesDep`: this app's caches of boards, charts and pages.

All process state lives on `app.state` (see `web.app.create_app`), none in module globals, so
two apps in one process (as tests make them) share nothing. Tests override `get_database`
(FastAPI's dependency_overrides) with a temporary database.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from league.db import Database, open_database
from league.models import User
from league.replays import ReplayCache
from league.settings import Settings, get_settings
from league.users import authenticate
from web.charts import SvgCache
from web.viewer import ViewerAssets
from web.views import BoardCache


@dataclasses.dataclass
class Caches:
    """What one app keeps between requests: leaderboards by league version, drawn charts,
    whole pages whose content their key fixes (a recorded match, an agent's version), the
    leaderboard pages apart (a walk over every match page cannot evict them), head-to-head
    results by league version, and the replay files' build locks and leases."""

    boards: BoardCache = dataclasses.field(default_factory=BoardCache)
    charts: SvgCache = dataclasses.field(default_factory=SvgCache)
    pages: SvgCache = dataclasses.field(default_factory=lambda: SvgCache(size=512))
    board_pages: SvgCache = dataclasses.field(default_factory=lambda: SvgCache(size=128))
    h2h: SvgCache = dataclasses.field(default_factory=lambda: SvgCache(size=64))
    replays: ReplayCache = dataclasses.field(default_factory=ReplayCache)


@dataclasses.dataclass
class AppState:
    """The process state of one app, at `app.state.web`."""

    viewer_url: str | None = None
    # the Rerun web viewer's files, when this app serves the viewer (web.viewer)
    viewer_assets: ViewerAssets | None = None
    caches: Caches = dataclasses.field(default_factory=Caches)
    database: Database | None = None
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)


def app_state(request: Request) -> AppState:
    return request.app.state.web


def get_database(request: Request) -> Database:
    """The league database of the settings, opened (and migrated) once per app."""
    state = app_state(request)
    with state.lock:
        if state.database is None:
            state.database = open_database(get_settings().database)
        return state.database


DatabaseDep = Annotated[Database, Depends(get_database)]


def get_session(db: DatabaseDep) -> Iterator[Session]:
    """A session for the request: committed when the route returns, rolled back if it raises."""
    with db.session() as session:
        yield session


def settings() -> Settings:
    return get_settings()


def get_caches(request: Request) -> Caches:
    return app_state(request).caches


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(settings)]
CachesDep = Annotated[Caches, Depends(get_caches)]


# --- who is asking ------------------------------------------------------------------------------

bearer = HTTPBearer(auto_error=False, description="an API token from `vsss users create`")


def user_for_token(db: Database, token: str | None) -> User | None:
    """The user of a token (None if missing, unknown or revoked)."""
    if not token:
        return None
    with db.session() as session:
        user = authenticate(session, token.strip())
        if user is not None:
            session.expunge(user)
        return user


def require_user(
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
    db: DatabaseDep,
) -> User:
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise HTTPException(
            401, "this needs an API token: send 'Authorization: Bearer <token>'",
            headers={"WWW-Authenticate": "Bearer"},
        )  # fmt: skip
    user = user_for_token(db, credentials.credentials)
    if user is None:
        raise HTTPException(
            401, "the API token is not valid (unknown or revoked)",
            headers={"WWW-Authenticate": "Bearer"},
        )  # fmt: skip
    return user


CurrentUser = Annotated[User, Depends(require_user)]
