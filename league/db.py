"""The database: engine, sessions and migrations.

`open_database(url)` creates the engine, brings the schema to the newest Alembic revision
(every start, so an upgraded install migrates itself), registers the built-in teams not yet
registered and returns a `Database` holding the engine and a session factory. There is no
module-level engine: each process opens its own.

SQLite (the embedded default) runs in WAL mode, so readers (the web pages) never block the
writer (the runner), with foreign keys enforced and a busy timeout so that two writers queue
rather than fail.

PostgreSQL (`postgresql+psycopg://...`, the `postgres` extra) runs every session in UTC, so
timestamps read back are in UTC whatever the server's time zone.
"""

from __future__ import annotations

import dataclasses
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from league.settings import get_settings

MIGRATIONS = Path(__file__).parent / "migrations"
SQLITE_BUSY_TIMEOUT_MS = 30_000
MIGRATION_LOCK = 0x7653_5353_4D49_4752  # PostgreSQL advisory lock key: "vSSSMIGR"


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
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    # switching a new file to WAL needs it alone, and SQLite may answer "locked" at once
    # rather than wait (seen when two processes create one database together): retry
    deadline = time.monotonic() + SQLITE_BUSY_TIMEOUT_MS / 1000
    while True:
        try:
            cursor.execute("PRAGMA journal_mode=WAL")
            break
        except sqlite3.OperationalError as err:
            if "locked" not in str(err) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute("PRAGMA synchronous=NORMAL")  # durable at every WAL checkpoint
    cursor.close()


def _postgres_utc(dbapi_connection, _record) -> None:
    with dbapi_connection.cursor() as cursor:
        cursor.execute("SET TIME ZONE 'UTC'")
    dbapi_connection.commit()  # a SET inside a transaction that rolls back is undone


def make_engine(url: str) -> Engine:
    """An engine for `url`; for SQLite, creates the file's folder and sets the pragmas."""
    try:
        parsed = make_url(url)
    except Exception as err:
        raise DatabaseError(f"bad database URL {url!r}: {err}") from None
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
        # no pre-ping: a file's connection does not drop as a server's may, and the ping was
        # a query on every checkout (one per web request)
        engine = create_engine(parsed, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})
        event.listen(engine, "connect", _sqlite_pragmas)
        return engine
    try:
        engine = create_engine(parsed, pool_pre_ping=True)
    except Exception as err:  # e.g. the driver is not installed
        raise DatabaseError(f"cannot create an engine for {parsed!r}: {err}") from None
    if parsed.get_backend_name() == "postgresql":
        event.listen(engine, "connect", _postgres_utc)
    return engine


def alembic_config() -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    return config


def migrate(engine: Engine, revision: str = "head") -> None:
    """Upgrade the schema to `revision` inside one transaction, holding the database's
    migration lock, so that processes opening a new database at once (a web service and its
    worker, two runners) migrate it one after the other: the first builds, the others find it
    built. At the newest revision, the built-in teams not registered yet are registered in the
    same transaction, so a league has them, and their names, from its creation on."""
    from league.registration import register_builtins

    config = alembic_config()
    try:
        with engine.connect() as connection:
            sqlite = connection.dialect.name == "sqlite"
            if sqlite:
                _sqlite_foreign_keys(connection, on=False)
            try:
                with connection.begin():
                    _lock_for_migration(connection)
                    config.attributes["connection"] = connection
                    command.upgrade(config, revision)
                    if sqlite:
                        _check_foreign_keys(connection)
                    if revision == "head":
                        with Session(bind=connection) as session:  # joins the transaction
                            register_builtins(session)
                            session.flush()
            finally:
                if sqlite:
                    _sqlite_foreign_keys(connection, on=True)
    except Exception as err:
        url = engine.url.render_as_string(hide_password=True)
        raise DatabaseError(f"cannot open or migrate the database at {url}: {err}") from err


def _sqlite_foreign_keys(connection: Connection, *, on: bool) -> None:
    """Batch mode rebuilds a table (copy, drop, rename); with enforcement on, dropping one that
    others refer to fails. SQLite's own recipe for such changes: enforcement off (outside any
    transaction: it cannot change inside one), the change, a foreign_key_check, back on."""
    connection.exec_driver_sql(f"PRAGMA foreign_keys={'ON' if on else 'OFF'}")
    connection.commit()


def _check_foreign_keys(connection: Connection) -> None:
    broken = connection.exec_driver_sql("PRAGMA foreign_key_check").all()
    if broken:
        raise DatabaseError(f"the migration left rows whose foreign keys are broken: {broken[:5]}")


def _lock_for_migration(connection: Connection) -> None:
    backend = connection.dialect.name
    if backend == "sqlite":
        # the driver would run the DDL outside any transaction: take the write lock first (it
        # waits out the busy timeout), so the migration is one transaction, alone
        connection.exec_driver_sql("BEGIN IMMEDIATE")
    elif backend == "postgresql":
        # released when the transaction ends; DDL is transactional there
        connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK})


def open_database(url: str | None = None, *, migrate_schema: bool = True) -> Database:
    """The database at `url` (default: the settings'), migrated to the newest schema."""
    engine = make_engine(url or get_settings().database)
    if migrate_schema:
        migrate(engine)
    return Database(engine, sessionmaker(engine, expire_on_commit=False))
