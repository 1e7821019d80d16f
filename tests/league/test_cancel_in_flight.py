"""A cancel stops the tournament's batches in flight within seconds: the local executor
terminates the worker playing one, its partial matches are not recorded, and the other
tournaments' batches in flight play on. The long batch here is a work function that sleeps
(a stand-in for an hour of 100,000-step matches); the worker, its termination and the
runner are the real ones."""

from __future__ import annotations

import threading
import time

import pytest
from executor_work import echo
from sqlalchemy import func, select

from league.daemon import TournamentDaemon
from league.db import open_database
from league.executors import LocalExecutor
from league.models import Match, Tournament, utcnow
from league.registration import resolve_participants
from league.schedule import TournamentConfig
from league.store import count_matches, create_tournament

LONG_STEPS = 90_000  # a match this long "plays" for LONG_BATCH_S in the work function below
LONG_BATCH_S = 60.0
MEDIUM_STEPS = 5_000
MEDIUM_BATCH_S = 5.0
WORK = "test_cancel_in_flight:sleepy"


def sleepy(jobs):
    """The worker's work function: a long sleep for long matches, a short one for medium."""
    steps = jobs[0].arena.get("match_steps")
    time.sleep({LONG_STEPS: LONG_BATCH_S, MEDIUM_STEPS: MEDIUM_BATCH_S}.get(steps, 0.0))
    return echo(jobs)


@pytest.fixture
def db(tmp_path):
    database = open_database(f"sqlite:///{tmp_path / 'league.db'}")
    yield database
    database.dispose()


def create(db, owner: str, refs=("scripted", "random"), *, steps: int = 100) -> int:
    with db.session() as session:
        agents = resolve_participants(session, list(refs))
        config = TournamentConfig(format="round-robin", agents=tuple(a.id for a in agents),
                                  matches_per_pair=2, match_steps=steps)  # fmt: skip
        return create_tournament(session, config, created_by=owner).id


def cancel_once_claimed(db, victim: int, *claimed: int) -> dict[str, object]:
    """In a thread: once every tournament of `claimed` has a batch in flight (and the
    workers have had a moment to start on them), cancel `victim`; the time it did so."""
    when: dict[str, object] = {}

    def watch() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            with db.session() as session:
                running = set(session.scalars(
                    select(Match.tournament_id).where(Match.status == "running")
                ))  # fmt: skip
            if set(claimed) <= running:
                break
            time.sleep(0.05)
        time.sleep(1.0)
        with db.session() as session:
            session.get(Tournament, victim).status = "cancelled"
        when["at"], when["mono"] = utcnow(), time.monotonic()

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    when["thread"] = thread
    return when


def state(db, tid):
    with db.session() as session:
        return session.get(Tournament, tid).status, count_matches(session, tid)


def nothing_recorded(db, tid) -> bool:
    with db.session() as session:
        rows = session.scalars(select(Match).where(Match.tournament_id == tid)).all()
        return all(m.score_blue is None and m.trajectory_path is None for m in rows)


@pytest.mark.slow
def test_a_cancel_during_a_long_batch_gives_the_worker_back_within_seconds(db, tmp_path):
    long = create(db, "alice", steps=LONG_STEPS)
    short = create(db, "bob")  # waits for the only worker
    with LocalExecutor(workers=1, work=WORK) as executor:
        when = cancel_once_claimed(db, long, long)
        started = time.monotonic()
        daemon = TournamentDaemon(db, data_dir=tmp_path, executor=executor, ladder=False)
        results = daemon.run(once=True)
        wall_s = time.monotonic() - started
        when["thread"].join()
    assert [(r.tournament_id, r.status, r.finished) for r in results] == [
        (long, "cancelled", 0),
        (short, "finished", 2),
    ]
    # nothing of the stopped batch was recorded: its two matches are pending, unplayed
    assert state(db, long) == ("cancelled", {"pending": 2, "running": 0, "finished": 0,
                                             "failed": 0})  # fmt: skip
    assert nothing_recorded(db, long)
    with db.session() as session:
        claimed_at = session.scalar(
            select(func.min(Match.claimed_at)).where(Match.tournament_id == short)
        )
    waited_s = (claimed_at.replace(tzinfo=None) - when["at"].replace(tzinfo=None)).total_seconds()
    # the worker is terminated within a second, a fresh one starts and claims bob's batch
    assert waited_s < 30.0, f"bob's batch claimed {waited_s:.1f} s after the cancel"
    print(f"\ncancel -> the next tournament's batch claimed: {waited_s:.1f} s; run {wall_s:.1f} s")


@pytest.mark.slow
def test_a_cancel_leaves_the_other_tournaments_batches_in_flight_alone(db, tmp_path):
    long = create(db, "alice", steps=LONG_STEPS)
    medium = create(db, "bob", steps=MEDIUM_STEPS)
    with LocalExecutor(workers=2, work=WORK) as executor:
        when = cancel_once_claimed(db, long, long, medium)
        daemon = TournamentDaemon(db, data_dir=tmp_path, executor=executor, ladder=False)
        results = daemon.run(once=True)
        when["thread"].join()
    assert sorted((r.tournament_id, r.status, r.finished) for r in results) == [
        (long, "cancelled", 0),
        (medium, "finished", 2),
    ]
    assert nothing_recorded(db, long)
    with db.session() as session:
        played = session.scalars(select(Match).where(Match.tournament_id == medium)).all()
        # played to its end by its own worker (echo's steps: the worker's pid), not failed
        assert [m.status for m in played] == ["finished", "finished"]
        assert all(m.error is None for m in played) and len({m.steps for m in played}) == 1
