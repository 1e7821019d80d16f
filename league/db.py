"""The database: engine, sessions and migrations.

`open_database(url)` creates the engine, brings the schema to the newest Alembic revision
(every start, so an upgraded install migrates itself) and returns a `Database` holding the
engine and a session factory. There is no module-level engine: each process opens its own.

SQLite (the embedded default) runs in WAL mode, so readers (the web pages) never block the
writer (the runner), with foreign keys enforced and a busy timeout so that two writers queue
rather than fail.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from league.settings import get_settings

MIGRATIONS = Path(__file__).parent / "migrations"
SQLITE_BUSY_TIMEOUT_MS = 30_000


class DatabaseError(RuntimeError):
    """The database cannot be opened or migrated; the message says why."""


@dataclasses.dataclass(frozen=True)
class Database:
    engine: Engine
    sessions: sessionmaker[Session]

    @contextmanager
    def session(self) -> Iterator[Session]:
        """A session whose transaction commits on success and rolls back on any error."""
        with self.sessions.begin() as session:
            yield session

    def dispose(self) -> None:
        self.engine.dispose()


def _sqlite_pragmas(dbapi_connection, _record) -> None:
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    cursor.execute("PRAGMA synchronous=NORMAL")  # durable at every WAL checkpoint
    cursor.close()


def make_engine(url: str) -> Engine:
    """An engine for `url`; for SQLite, creates the file's folder and sets the pragmas."""
    try:
        parsed = make_url(url)
    except Exception as err:
        raise DatabaseError(f"bad database URL {url!r}: {err}") from None
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(
            parsed, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000}, pool_pre_ping=True
        )
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    try:
        return create_engine(parsed, pool_pre_ping=True)
    except Exception as err:  # e.g. the driver is not installed
        raise DatabaseError(f"cannot create an engine for {parsed!r}: {err}") from None


def alembic_config() -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    return config


def migrate(engine: Engine, revision: str = "head") -> None:
    """Upgrade the schema to `revision` inside one transaction."""
    config = alembic_config()
    try:
        with engine.begin() as connection:
            config.attributes["connection"] = connection
            command.upgrade(config, revision)
    except Exception as err:
        url = engine.url.render_as_string(hide_password=True)
        raise DatabaseError(f"cannot open or migrate the database at {url}: {err}") from err


def open_database(url: str | None = None, *, migrate_schema: bool = True) -> Database:
    """The database at `url` (default: the settings'), migrated to the newest schema."""
    engine = make_engine(url or get_settings().database)
    if migrate_schema:
        migrate(engine)
    return Database(engine, sessionmaker(engine, expire_on_commit=False))
