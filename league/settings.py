"""Runtime settings, from the environment (`VSSS_` prefix) and nothing else.

- `VSSS_DATA_DIR` (default `./data`): the database file, trajectories and uploaded bundles.
- `VSSS_DATABASE_URL` (default `sqlite:///<data dir>/league.db`): any SQLAlchemy URL;
  PostgreSQL works with the same code (`postgresql+psycopg://user:pw@host/db`, with the
  `postgres` extra installed: `pip install 'vsss-league[postgres]'`).
- `VSSS_MAX_UPLOAD_BYTES` (default 16 MiB): the largest bundle upload the web service takes.
"""

from __future__ import annotations

import functools
from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="VSSS_", extra="ignore")

    data_dir: Path = Path("data")
    database_url: str | None = None
    max_upload_bytes: int = 16 * 1024 * 1024

    @property
    def database(self) -> str:
        """The database URL in effect."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{self.data_dir / 'league.db'}"

    @property
    def bundle_dir(self) -> Path:
        """Where uploaded bundles are kept, one `<sha256>.zip` each."""
        return self.data_dir / "bundles"


@functools.cache
def get_settings() -> Settings:
    """The settings, read once per process (tests clear the cache to change them)."""
    return Settings()
