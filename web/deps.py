"""Request dependencies, as `Annotated` aliases a route names in its signature:

- `DatabaseDep`: the league database of this app (opened and migrated on first use);
- `SessionDep`: a session on it for the request, committed at its end;
- `SettingsDep`: the runtime settings (`VSSS_*`);
- `CurrentUser`: the user of the request's bearer token (401 without a valid one);
- `CachesDep`: this app's caches of charts, pages and replay files.

All process state lives on `app.state` (see `web.app.create_app`), none in module globals, so
two apps in one process (as tests make them) share nothing. Tests override `get_database`
(FastAPI's dependency_overrides) with a temporary database.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
from collections.abc import Callable, Hashable, Iterator
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from league.db import Database, open_database
from league.models import User
from league.replays import ReplayCache
from league.settings import Settings, get_settings
from league.users import authenticate
from web.charts import SvgCache
from web.viewer import ViewerAssets


class Recent:
    """Values looked up at most once per `ttl_s` seconds per key (the versions that the page
    caches and ETags are keyed by): under 50 clients, a page's version costs one query per
    `ttl_s`, not one per request, and a change shows at most `ttl_s` late (plus the lookup).
    Thread-safe; a lookup runs outside the lock. The oldest entries go first past `size`."""

    def __init__(self, ttl_s: float, size: int = 1024) -> None:
        self.ttl_s = ttl_s
        self.size = size
        self._items: collections.OrderedDict[Hashable, tuple[float, Any]] = (
            collections.OrderedDict()
        )
        self._lock = threading.Lock()
        self._refreshing: set[Hashable] = set()

    def peek(self, key: Hashable, default: Any = None) -> Any:
        """The value of `key` if it is still fresh, else `default` (never looks anything up:
        safe on the event loop)."""
        with self._lock:
            found = self._items.get(key)
        return found[1] if found is not None and found[0] > time.monotonic() else default

    def get(self, key: Hashable, look_up: Callable[[], Any]) -> Any:
        """The fresh value of `key`, else `look_up()`. One thread refreshes an expired key
        at a time; the others get the expired value meanwhile (it is at most one lookup
        old), so a busy page's clients never queue behind each other's queries."""
        if self.ttl_s <= 0:
            return look_up()
        with self._lock:
            found = self._items.get(key)
            if found is not None and (found[0] > time.monotonic() or key in self._refreshing):
                return found[1]
            self._refreshing.add(key)
        try:
            value = look_up()
        except BaseException:
            with self._lock:
                self._refreshing.discard(key)
            raise
        with self._lock:
            self._refreshing.discard(key)
            self._items[key] = (time.monotonic() + self.ttl_s, value)
            self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return value


@dataclasses.dataclass
class Caches:
    """What one app keeps between requests: drawn charts, whole pages whose content their
    key fixes (a recorded match, an agent's or a tournament's version), the leaderboard pages
    apart (a walk over every match page cannot evict them), and the replay files' build locks
    and leases. The boards themselves are stored by the worker (`league.boards`)."""

    charts: SvgCache = dataclasses.field(default_factory=SvgCache)
    pages: SvgCache = dataclasses.field(default_factory=lambda: SvgCache(size=512))
    board_pages: SvgCache = dataclasses.field(default_factory=lambda: SvgCache(size=128))
    replays: ReplayCache = dataclasses.field(default_factory=ReplayCache)
    versions: Recent = dataclasses.field(
        default_factory=lambda: Recent(get_settings().page_version_ttl_s)
    )


def recent(caches: Caches, session: Session, key: tuple, look_up: Callable[[], Any]) -> Any:
    """`caches.versions.get` for the league that `session` reads (as the pages key theirs)."""
    bind = session.get_bind()
    return caches.versions.get((str(bind.url), id(bind), *key), look_up)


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


async def get_database(request: Request) -> Database:
    """The league database of the settings, opened (and migrated) once per app: on the event
    loop once it is open (a page served from the caches hops to no thread), in a thread the
    first time."""
    state = app_state(request)
    if state.database is not None:
        return state.database
    return await run_in_threadpool(_open_database, state)


def _open_database(state: AppState) -> Database:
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
