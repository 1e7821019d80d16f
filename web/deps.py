"""Request dependencies: the settings and the database, opened once per process.

Tests override `get_database` (FastAPI's dependency_overrides) with a temporary database.
"""

from __future__ import annotations

import functools

from league.db import Database, open_database
from league.settings import Settings, get_settings


@functools.cache
def _database(url: str) -> Database:
    return open_database(url)


def get_database() -> Database:
    """The league database of the settings (migrated on first use)."""
    return _database(get_settings().database)


def settings() -> Settings:
    return get_settings()
