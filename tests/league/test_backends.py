"""What SQLite and PostgreSQL do differently, seen the same from the league: time zones,
booleans, the largest seeds, JSON records, claims judged by their age, and migrations (two
processes opening a new database at once, an old league upgraded with its rows)."""

from __future__ import annotations

import datetime as dt
import multiprocessing

import pytest
from sqlalchemy import select, text, update

from league.db import make_engine, migrate, open_database
from league.models import Agent, Match, Tournament, User
from league.registration import resolve_participants
from league.schedule import MAX_SEED, TournamentConfig
from league.store import claim_batch, create_tournament, release_dead_claims, utcnow
from league.users import create_user


@pytest.fixture
def db(database_url, monkeypatch):
    # a server (or client) in another time zone: libpq sets each session's zone from PGTZ
    monkeypatch.setenv("PGTZ", "America/Sao_Paulo")
    database = open_database(database_url)
    yield database
    database.dispose()


def as_utc(moment: dt.datetime) -> dt.datetime:
    """SQLite drops the zone of a stored timestamp (stored in UTC); PostgreSQL keeps it."""
    return moment if moment.tzinfo is not None else moment.replace(tzinfo=dt.UTC)


def make_tournament(db, **settings) -> int:
    with db.session() as session:
        agents = resolve_participants(session, ["random", "still"])
        config = TournamentConfig(format="round-robin", agents=tuple(a.id for a in agents),
                                  matches_per_pair=4, match_steps=40, **settings)  # fmt: skip
        return create_tournament(session, config).id


def test_timestamps_read_back_in_utc_and_booleans_filter(db):
    before = utcnow()
    with db.session() as session:
        create_user(session, "ada", admin=True)
        create_user(session, "bob")
    with db.session() as session:
        (admin,) = session.scalars(select(User).where(User.is_admin)).all()
        created = admin.created_at
    assert admin.name == "ada" and admin.is_admin is True
    assert created.utcoffset() in (None, dt.timedelta(0))  # UTC, not the session's zone
    assert before <= as_utc(created) <= utcnow()


def test_the_largest_seed_and_json_records_round_trip(db):
    tid = make_tournament(db, seed=MAX_SEED)
    record = {"decision": None, "llr": -1.5, "pentanomial": [0, 1, 2, 1, 0], "agent": "élan"}
    with db.session() as session:
        session.get(Tournament, tid).result = record
    with db.session() as session:
        t = session.get(Tournament, tid)
        seeds = session.scalars(select(Match.seed).where(Match.tournament_id == tid)).all()
        assert (t.seed, t.result) == (MAX_SEED, record)
        # the built-ins are registered when the league is created, in BUILTINS' order
        assert t.config["seed"] == MAX_SEED and t.config["agents"] == [2, 1]
    assert len(seeds) == 4 and all(0 <= s <= MAX_SEED for s in seeds)


def test_a_claim_is_dead_once_older_than_the_lease(db):
    tid = make_tournament(db)
    with db.session() as session:
        old = claim_batch(session, tid, "elsewhere:1:old", size=2)
        fresh = claim_batch(session, tid, "elsewhere:2:fresh", size=2)
        stale = utcnow() - dt.timedelta(hours=2)
        session.execute(
            update(Match).where(Match.id.in_([m.id for m in old])).values(claimed_at=stale)
        )
    with db.session() as session:
        assert release_dead_claims(session, tid, lease_s=3600) == 2
    with db.session() as session:
        rows = session.execute(select(Match.id, Match.status, Match.claimed_by)).all()
    status = {match_id: (s, by) for match_id, s, by in rows}
    assert all(status[m.id] == ("pending", None) for m in old)
    assert all(status[m.id] == ("running", "elsewhere:2:fresh") for m in fresh)


def open_when_released(url: str, start) -> str:
    start.wait()
    db = open_database(url)
    with db.engine.connect() as conn:
        revision = conn.execute(text("SELECT version_num FROM alembic_version")).scalar_one()
    db.dispose()
    return revision


def test_two_processes_opening_a_new_database_at_once_both_migrate_it(database_url):
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager, context.Pool(2) as pool:
        start = manager.Barrier(2)
        results = [pool.apply_async(open_when_released, (database_url, start)) for _ in range(2)]
        revisions = [r.get(timeout=120) for r in results]
    from alembic.script import ScriptDirectory

    from league.db import alembic_config

    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert revisions == [head, head]


FIRST_REVISION_ROWS = [  # ids from each table's own sequence: 1 and 2, 1, 1
    "INSERT INTO agents (name, version, kind, owner, source, manifest, created_at) VALUES "
    "('random', '0', 'builtin', 'league', 'random', '{}', :t), "
    "('still', '0', 'builtin', 'league', 'still', '{}', :t)",
    "INSERT INTO tournaments (name, format, config, seed, status, planned, finished, failed, "
    "rate_mps, created_at) VALUES ('old', 'round-robin', '{}', 1, 'finished', 1, 1, 0, 0.5, :t)",
    "INSERT INTO matches (tournament_id, ordinal, blue_id, yellow_id, seed, arena, "
    "step_budget_s, max_faults, status, created_at) "
    "VALUES (1, 0, 1, 2, 7, '{}', 0.025, 20, 'finished', :t)",
]


def test_a_league_at_the_first_revision_upgrades_with_its_rows(database_url):
    engine = make_engine(database_url)
    migrate(engine, "0001")
    with engine.begin() as conn:
        for statement in FIRST_REVISION_ROWS:
            conn.execute(text(statement), {"t": utcnow()})
    engine.dispose()
    # 0002 adds agents.owner_id and 0003 renames tournaments.rate_mps: SQLite rebuilds both tables;
    # 0004 adds agent_names; opening registers the built-ins (their version: "builtin", not "0")
    db = open_database(database_url)
    with db.session() as session:
        agents = session.scalars(select(Agent).order_by(Agent.id)).all()
        match = session.get(Match, 1)
        assert [(a.name, a.version, a.owner_id) for a in agents[:2]] == [
            ("random", "0", None), ("still", "0", None),
        ]  # fmt: skip
        assert [a.name for a in agents[2:]] == ["still", "random", "scripted", "chase"]
        assert (match.blue.name, match.yellow.name, match.seed) == ("random", "still", 7)
        assert session.get(Tournament, 1).matches_per_s == 0.5
        agents[0].owner_id = create_user(session, "ada")[0].id
        assert resolve_participants(session, ["scripted"])[0].id == 5  # the sequence went on
    with db.session() as session:
        assert session.get(Agent, 1).owner_id == session.scalars(select(User.id)).one()
    db.dispose()
