"""League tests run on a temporary data directory, never on ./data."""

from __future__ import annotations

import pytest

from league.settings import get_settings


@pytest.fixture
def league_env(tmp_path, monkeypatch):
    """VSSS_DATA_DIR in a temporary folder (with the default SQLite database inside)."""
    monkeypatch.setenv("VSSS_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.delenv("VSSS_DATABASE_URL", raising=False)
    get_settings.cache_clear()
    yield tmp_path / "data"
    get_settings.cache_clear()
