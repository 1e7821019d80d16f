"""Runtime settings, from the environment (`VSSS_` prefix) and nothing else.

- `VSSS_DATA_DIR` (default `./data`): the database file, trajectories and uploaded bundles.
- `VSSS_DATABASE_URL` (default `sqlite:///<data dir>/league.db`): any SQLAlchemy URL;
  PostgreSQL works with the same code (`postgresql+psycopg://user:pw@host/db`, with the
  `postgres` extra installed: `pip install 'vsss-league[postgres]'`).
- `VSSS_MAX_UPLOAD_BYTES` (default 8 MiB): the largest bundle upload the web service takes.
- `VSSS_MAX_REQUEST_BYTES` (default 64 KiB): the largest body of any other request.
- The sandbox that validates an uploaded bundle and smoke-tests it, in a separate process:
  `VSSS_SANDBOX_CPU_S`, `VSSS_SANDBOX_WALL_S`, `VSSS_SANDBOX_MEMORY_MIB`; each tournament
  worker process's address space: `VSSS_WORKER_MEMORY_MIB` (0: no limit).
- Quotas per user (admins are exempt): `VSSS_QUOTA_PENDING_TOURNAMENTS`,
  `VSSS_QUOTA_MATCHES_PER_REQUEST`, `VSSS_QUOTA_MATCH_STEPS`, `VSSS_QUOTA_UPLOADS_PER_DAY`.
- `VSSS_REPLAY_CACHE_MIB` (default 512): replays built on request are evicted, oldest used
  first, past this size.
"""

from __future__ import annotations

import functools
from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="VSSS_", extra="ignore")

    data_dir: Path = Path("data")
    database_url: str | None = None
    max_upload_bytes: int = 8 * 1024 * 1024
    max_request_bytes: int = 64 * 1024
    # the validation sandbox (agents.sandbox) and the tournament workers' memory
    sandbox_cpu_s: float = 20.0
    sandbox_wall_s: float = 60.0
    sandbox_memory_mib: int = 2048
    worker_memory_mib: int = 4096
    # what one user may ask of the service (admins are exempt)
    quota_pending_tournaments: int = 5
    quota_matches_per_request: int = 2_000
    quota_match_steps: int = 24_000  # an official match: two halves of 12,000 steps
    quota_uploads_per_day: int = 20
    replay_cache_mib: int = 512
    # how long a page's version lookup (web.deps.Recent) is reused: a busy page costs one
    # query per this many seconds, and shows a change at most this late
    page_version_ttl_s: float = 0.5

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
