"""Fixtures shared by every test package: a fresh database on each backend.

`database_url` runs a test twice: on a SQLite file in its temporary folder, and on
PostgreSQL when `VSSS_TEST_POSTGRES_URL` names a database the tests may use
(`.ci/postgres-setup.sh` starts one and prints its URL). There each test gets a schema of
its own, created empty and dropped afterwards: the URL it receives sets `search_path` to that
schema, so the migrations, the code under test and any subprocess given the URL see only it.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest
from sqlalchemy import Engine, create_engine, text

POSTGRES_URL_VARIABLE = "VSSS_TEST_POSTGRES_URL"
BACKENDS = ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)]


@pytest.fixture(scope="session")
def postgres_admin() -> Iterator[Engine]:
    """An engine on the PostgreSQL test database (the schemas' owner); skips when unset."""
    url = os.environ.get(POSTGRES_URL_VARIABLE)
    if not url:
        pytest.skip(f"{POSTGRES_URL_VARIABLE} is not set (.ci/postgres-setup.sh prints one)")
    engine = create_engine(url, isolation_level="AUTOCOMMIT")
    yield engine
    engine.dispose()


@pytest.fixture
def postgres_url(postgres_admin: Engine) -> Iterator[str]:
    """The URL of a fresh, empty schema in the PostgreSQL test database, dropped after the test
    (skips when VSSS_TEST_POSTGRES_URL is unset)."""
    admin = postgres_admin
    schema = f"test_{uuid.uuid4().hex[:16]}"
    tag = f"vsss-{schema}"  # the application_name of every connection to this schema
    url = admin.url.update_query_dict(
        {"options": f"-csearch_path={schema}", "application_name": tag}
    )
    with admin.connect() as conn:
        conn.execute(text(f"CREATE SCHEMA {schema}"))
    yield url.render_as_string(hide_password=False)
    with admin.connect() as conn:
        # a subprocess killed mid-transaction may leave a session holding locks: end it first
        conn.execute(
            text(
                "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE application_name = :t"
            ),
            {"t": tag},
        )
        conn.execute(text(f"DROP SCHEMA {schema} CASCADE"))


@pytest.fixture(params=BACKENDS)
def database_url(request, tmp_path) -> str:
    """The URL of a fresh, empty database, on SQLite and then on PostgreSQL."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'league.db'}"
    return request.getfixturevalue("postgres_url")


@pytest.fixture
def league_env(tmp_path, monkeypatch):
    """VSSS_DATA_DIR in a temporary folder (with the default SQLite database inside), so a
    command or the code under test never touches ./data."""
    from league.settings import get_settings

    monkeypatch.setenv("VSSS_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.delenv("VSSS_DATABASE_URL", raising=False)
    get_settings.cache_clear()
    yield tmp_path / "data"
    get_settings.cache_clear()
