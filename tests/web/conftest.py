"""Fixtures for the web tests: an app on a temporary data directory, users, bundles and a
small recorded tournament."""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from agents.bundle import pack_bundle
from agents.registry import SHIPPED_DIR
from league.batch import play_batch
from league.boards import refresh_boards
from league.db import Database, open_database
from league.registration import resolve_participants
from league.schedule import TournamentConfig
from league.settings import get_settings
from league.store import claim_batch, create_tournament, job_for, record_outcome
from league.users import create_user
from web.app import create_app
from web.deps import get_database


@dataclasses.dataclass
class Web:
    client: TestClient
    db: Database
    data_dir: Path
    admin: str  # API tokens
    alice: str
    bob: str

    def auth(self, token: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {token}"}


# test modules whose `web` runs on each backend (the rest, on SQLite): the API's and the pages'
# queries; schemathesis, the browser and `vsss serve` add little to them and cost minutes
BOTH_BACKENDS = {"test_api.py", "test_api_ids.py", "test_pages.py"}
BACKENDS = ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)]


def pytest_generate_tests(metafunc):
    if "web_backend" in metafunc.fixturenames and metafunc.definition.path.name in BOTH_BACKENDS:
        metafunc.parametrize("web_backend", BACKENDS)  # overrides the fixture below


@pytest.fixture
def web_backend() -> str:
    return "sqlite"


@pytest.fixture
def web(request, tmp_path, monkeypatch, web_backend) -> Web:
    """The whole app on an empty league in tmp_path/data, with users admin, alice and bob; its
    database is tmp_path/data/league.db, or a fresh PostgreSQL schema (see tests/conftest.py)."""
    data_dir = tmp_path / "data"
    monkeypatch.setenv("VSSS_DATA_DIR", str(data_dir))
    if web_backend == "sqlite":
        monkeypatch.delenv("VSSS_DATABASE_URL", raising=False)
    else:
        monkeypatch.setenv("VSSS_DATABASE_URL", request.getfixturevalue("postgres_url"))
    monkeypatch.setenv("VSSS_MAX_UPLOAD_BYTES", str(2 * 1024 * 1024))
    # every request looks its page's version up (a test reads its own writes at once);
    # tests/web/test_stored_boards.py checks the reuse
    monkeypatch.setenv("VSSS_PAGE_VERSION_TTL_S", "0")
    get_settings.cache_clear()
    db = open_database(get_settings().database)
    with db.session() as session:
        tokens = [create_user(session, n, admin=n == "admin")[1] for n in ("admin", "alice", "bob")]
    app = create_app()
    app.dependency_overrides[get_database] = lambda: db
    with TestClient(app, raise_server_exceptions=False) as client:
        yield Web(client, db, data_dir, *tokens)
    db.dispose()
    get_settings.cache_clear()


@pytest.fixture
def bundle_zip(tmp_path) -> Callable[..., Path]:
    """make(version="1.0.1", name="uploaded") -> a valid bundle .zip: the shipped scripted
    bundle under another name/version (so each call can be a distinct agent)."""

    def make(version: str = "1.0.1", name: str = "uploaded") -> Path:
        src = tmp_path / f"src-{name}-{version}"
        shutil.copytree(SHIPPED_DIR / "scripted-v1", src)
        toml = (src / "agent.toml").read_text()
        toml = toml.replace('name = "scripted-v1"', f'name = "{name}"')
        toml = toml.replace('version = "1.0.0"', f'version = "{version}"')
        (src / "agent.toml").write_text(toml)
        out = tmp_path / f"{name}-{version}.zip"
        pack_bundle(src, out)
        return out

    return make


def play_small_tournament(
    db: Database, data_dir: Path, refs=("scripted", "random"), *, refit: bool = True
) -> int:
    """A finished 1-pair round robin of 100-step deterministic matches (2), recorded; its id.
    With `refit`, the boards are then refitted (as the worker's board keeper does)."""
    with db.session() as session:
        agents = resolve_participants(session, list(refs))
        # the nominal kickoffs: the page tests read this league's known results
        config = TournamentConfig(format="round-robin", agents=tuple(a.id for a in agents),
                                  matches_per_pair=2, match_steps=100,
                                  variation="deterministic")  # fmt: skip
        tid = create_tournament(session, config, name="small", created_by="alice").id
        jobs = [job_for(m) for m in claim_batch(session, tid, "test", size=10)]
    for outcome in play_batch(jobs):
        assert record_outcome(db, outcome, runner_id="test", data_dir=data_dir)
    with db.session() as session:
        from league.models import Tournament

        session.get(Tournament, tid).status = "finished"
    if refit:
        refresh_boards(db)
    return tid


@pytest.fixture
def played(web) -> int:
    """The id of a small finished tournament (scripted vs random, 2 matches) in `web`'s league."""
    return play_small_tournament(web.db, web.data_dir)


@pytest.fixture
def play(web) -> Callable[..., int]:
    """play(refs=("scripted", "random")) records another small tournament; returns its id."""
    return lambda refs=("scripted", "random"): play_small_tournament(web.db, web.data_dir, refs)
