"""Storage: migrations, agents, planned tournaments, claims and all-or-nothing recording."""

from __future__ import annotations

import dataclasses
import hashlib

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import func, select, text

from arena.config import ArenaConfig
from arena.trajectory import Trajectory
from league.batch import play_batch
from league.db import DatabaseError, open_database
from league.jobs import MatchOutcome, failed_outcome
from league.models import Agent, Base, Event, Match, TeamKpi, Tournament
from league.registration import AgentRefError, resolve_agent, resolve_participants
from league.schedule import ScheduleError, TournamentConfig
from league.settings import Settings
from league.store import (
    claim_batch,
    count_matches,
    create_tournament,
    job_for,
    record_outcome,
    release_dead_claims,
)

SHORT = ArenaConfig(match_steps=40)


@pytest.fixture
def db(database_url):
    database = open_database(database_url)
    yield database
    database.dispose()


def make_tournament(db, refs=("random", "still", "scripted"), **settings) -> int:
    settings.setdefault("matches_per_pair", 4)
    settings.setdefault("match_steps", 40)
    with db.session() as session:
        agents = resolve_participants(session, list(refs))
        config = TournamentConfig(
            format="round-robin", agents=tuple(a.id for a in agents), **settings
        )
        return create_tournament(session, config).id


def play_outcome(job) -> MatchOutcome:
    """The outcome a worker process reports for `job`: built by the code the league runs."""
    (outcome,) = play_batch([job])
    assert outcome.error is None, outcome.error
    return outcome


def test_migrations_build_exactly_the_models_schema(db):
    with db.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []


def test_sqlite_runs_in_wal_mode_with_foreign_keys(tmp_path):
    db = open_database(f"sqlite:///{tmp_path / 'league.db'}")
    with db.engine.connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
    db.dispose()


def test_reopening_migrates_nothing_and_keeps_rows(database_url):
    url = database_url
    first = open_database(url)
    with first.session() as session:
        resolve_agent(session, "random")  # registered when the league was created
        agents = session.scalar(select(func.count()).select_from(Agent))
    first.dispose()
    again = open_database(url)
    with again.session() as session:
        assert session.scalar(select(func.count()).select_from(Agent)) == agents == 4
    again.dispose()


def test_a_bad_database_url_is_a_clear_error(tmp_path):
    with pytest.raises(DatabaseError, match="bad database URL"):
        open_database("not a url")
    with pytest.raises(DatabaseError, match="cannot"):
        open_database("postgresql+nosuchdriver://u@localhost/db")


def test_settings_default_to_the_data_dir_and_read_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("VSSS_DATABASE_URL", raising=False)
    monkeypatch.setenv("VSSS_DATA_DIR", str(tmp_path))
    assert Settings().database == f"sqlite:///{tmp_path / 'league.db'}"
    monkeypatch.setenv("VSSS_DATABASE_URL", "postgresql+psycopg://u@h/db")
    assert Settings().database == "postgresql+psycopg://u@h/db"


def test_the_same_bundle_is_always_the_same_agent(db):
    with db.session() as session:
        a = resolve_agent(session, "scripted-v1")  # the shipped bundle, by folder name
        b = resolve_agent(session, "scripted-v1@1.0.0")  # now registered: by name@version
        c = resolve_agent(session, str(a.source))
        assert a.id == b.id == c.id and len(a.sha256) == 64
        assert a.kind == "scripted" and a.label == "scripted-v1@1.0.0"
        builtin = resolve_agent(session, "random")
        assert builtin.sha256 is None and builtin.label == "random"


def test_a_new_bundle_under_a_taken_name_and_version_is_refused(db, tmp_path):
    bundle = tmp_path / "b"
    bundle.mkdir()
    manifest = 'name = "clash"\nversion = "1.0.0"\nauthor = "t"\nkind = "scripted"\n'
    (bundle / "agent.toml").write_text(manifest + '[architecture]\nteam = "random"\n')
    with db.session() as session:
        resolve_agent(session, str(bundle))
    (bundle / "agent.toml").write_text(manifest + '[architecture]\nteam = "still"\n')
    with db.session() as session, pytest.raises(AgentRefError, match="new version"):
        resolve_agent(session, str(bundle))


@pytest.mark.parametrize(
    ("refs", "message"),
    [
        ([], "participant list is empty"),
        (["random", " "], None),
        (["random", "random"], "same agent"),
        (["random", "no-such-agent"], "unknown agent 'no-such-agent'"),
    ],
)
def test_bad_participant_lists_are_clear_errors(db, refs, message):
    with db.session() as session:
        if message is None:
            assert [a.name for a in resolve_participants(session, refs)] == ["random"]
            return
        with pytest.raises(AgentRefError, match=message):
            resolve_participants(session, refs)


def test_a_round_robin_plans_colour_swapped_pairs_on_one_seed(db):
    tid = make_tournament(db, matches_per_pair=5)
    with db.session() as session:
        matches = session.scalars(select(Match).order_by(Match.ordinal)).all()
        assert session.get(Tournament, tid).planned == len(matches) == 3 * 5
        by_pair = {}
        for m in matches:
            by_pair.setdefault(m.pair, []).append(m)
        sizes = sorted(len(v) for v in by_pair.values())
        assert sizes == [1] * 3 + [2] * 6  # 5 per pairing: two pairs and a single
        for pair in by_pair.values():
            if len(pair) == 2:
                a, b = pair
                assert (a.blue_id, a.yellow_id) == (b.yellow_id, b.blue_id)
                assert a.seed == b.seed
        assert len({m.seed for m in matches}) == 9  # one seed per pair
    again = make_tournament(db, matches_per_pair=5)
    with db.session() as session:
        seeds = [
            list(session.scalars(select(Match.seed).where(Match.tournament_id == t)))
            for t in (tid, again)
        ]
    assert seeds[0] == seeds[1]  # derived from the tournament seed alone


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"format": "swiss"}, "unknown format"),
        ({"matches_per_pair": 0}, "matches_per_pair"),
        ({"agents": (1,)}, "at least 2 agents"),
        ({"agents": (1, 1)}, "appears twice"),
        ({"format": "sprt", "agents": (1, 2, 3)}, "exactly two"),
        ({"format": "sprt", "elo0": 5, "elo1": 0}, "elo0 < elo1"),
        ({"seed": -1}, "seed"),
        ({"match_steps": 0}, "bad arena settings"),
    ],
)
def test_bad_tournament_settings_are_clear_errors(settings, message):
    base = {"format": "round-robin", "agents": (1, 2)} | settings
    with pytest.raises(ScheduleError, match=message):
        TournamentConfig(**base)


def test_claims_group_one_pairing_and_never_overlap(db):
    tid = make_tournament(db)
    with db.session() as session:
        first = claim_batch(session, tid, "host:1:a", size=3)
        second = claim_batch(session, tid, "host:2:b", size=10)
    assert len(first) == 3 and len({frozenset((m.blue_id, m.yellow_id)) for m in first}) == 1
    assert len(second) == 1  # the rest of the same pairing
    assert not {m.id for m in first} & {m.id for m in second}


def test_a_pairing_claimed_away_between_the_two_reads_does_not_end_the_claims(db, monkeypatch):
    # SQLite's driver reads outside a transaction until the first write, so another runner can
    # claim the first pending pairing's last matches between claim_batch's two reads; the
    # empty second read must send it to the next pairing, not report "nothing pending"
    import league.store

    tid = make_tournament(db)
    real, calls = league.store._pending_batch, []

    def raced(session, tournament_id, *, size):
        calls.append(size)
        return [] if len(calls) == 1 else real(session, tournament_id, size=size)

    monkeypatch.setattr(league.store, "_pending_batch", raced)
    with db.session() as session:
        claimed = claim_batch(session, tid, "host:1:a", size=2)
    assert len(calls) == 2 and len(claimed) == 2


def test_a_dead_runner_s_claims_are_released(db):
    tid = make_tournament(db)
    with db.session() as session:
        # pid 2**22 + 7 is above Linux's pid_max default: no such process
        import socket

        claimed = claim_batch(session, tid, f"{socket.gethostname()}:{2**22 + 7}:x", size=4)
        live = claim_batch(session, tid, f"{socket.gethostname()}:1:y", size=4)
        released = release_dead_claims(session, tid, lease_s=3600)
    assert released == len(claimed) == 4 and len(live) == 4
    with db.session() as session:
        assert count_matches(session, tid)["running"] == 4


def test_an_outcome_is_recorded_completely_once(db, tmp_path):
    tid = make_tournament(db)
    with db.session() as session:
        (match,) = claim_batch(session, tid, "r", size=1)
        job = job_for(match)
    outcome = play_outcome(job)
    assert record_outcome(db, outcome, runner_id="r", data_dir=tmp_path)
    assert not record_outcome(db, outcome, runner_id="r", data_dir=tmp_path)  # not twice
    with db.session() as session:
        m = session.get(Match, match.id)
        assert m.status == "finished" and (m.score_blue, m.score_yellow) == outcome.score
        n_events = session.scalar(select(func.count()).where(Event.match_id == m.id))
        assert n_events == len(outcome.events) > 0
        assert session.scalar(select(func.count()).where(TeamKpi.match_id == m.id)) == 2
        assert session.get(Tournament, tid).finished == 1
        data = (tmp_path / m.trajectory_path).read_bytes()
        assert hashlib.sha256(data).hexdigest() == m.trajectory_sha256
        assert Trajectory.from_bytes(data).steps == m.steps == 40


def test_a_failure_inside_the_transaction_records_nothing(db, tmp_path):
    tid = make_tournament(db)
    with db.session() as session:
        (match,) = claim_batch(session, tid, "r", size=1)
        job = job_for(match)
    outcome = play_outcome(job)
    rows = [dict(r) for r in outcome.team_kpis]
    rows[1]["side"] = "green"  # no agent plays green: fails after the events are inserted
    broken = dataclasses.replace(outcome, team_kpis=rows)
    with pytest.raises(KeyError):
        record_outcome(db, broken, runner_id="r", data_dir=tmp_path)
    with db.session() as session:
        assert session.get(Match, match.id).status == "running"
        assert session.scalar(select(func.count()).select_from(Event)) == 0
        assert session.get(Tournament, tid).finished == 0
    assert record_outcome(db, outcome, runner_id="r", data_dir=tmp_path)  # and then it can


def test_a_failed_match_is_recorded_with_its_reason(db, tmp_path):
    tid = make_tournament(db)
    with db.session() as session:
        (match,) = claim_batch(session, tid, "r", size=1)
        job = job_for(match)
    assert record_outcome(db, failed_outcome(job, "cannot load"), runner_id="r", data_dir=tmp_path)
    with db.session() as session:
        m = session.get(Match, match.id)
        assert (m.status, m.ended, m.error) == ("failed", "failed", "cannot load")
        t = session.get(Tournament, tid)
        assert (t.finished, t.failed) == (1, 1)
