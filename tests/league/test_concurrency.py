"""Two runners on one tournament at once, on each backend: every planned match is played and
recorded exactly once, and both runners play some of them."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path

import pytest
from sqlalchemy import func, select

from league.batch import play_batch
from league.db import open_database
from league.models import Event, Match, RatingSnapshot, RobotKpi, TeamKpi, Tournament
from league.registration import resolve_participants
from league.runner import TournamentRunner
from league.schedule import TournamentConfig
from league.store import claim_batch, count_matches, create_tournament, job_for, record_outcome


def create(url: str, *, matches_per_pair: int, match_steps: int) -> int:
    db = open_database(url)
    with db.session() as session:
        agents = resolve_participants(session, ["random", "still", "scripted"])
        config = TournamentConfig(
            format="round-robin",
            agents=tuple(a.id for a in agents),
            matches_per_pair=matches_per_pair,
            match_steps=match_steps,
        )
        tid = create_tournament(session, config).id
    db.dispose()
    return tid


def assert_played_exactly_once(url: str, tid: int, planned: int) -> Counter:
    """The checks a user would make; returns how many matches each runner recorded."""
    db = open_database(url)
    with db.session() as session:
        assert count_matches(session, tid) == {
            "pending": 0,
            "running": 0,
            "finished": planned,
            "failed": 0,
        }
        t = session.get(Tournament, tid)
        assert (t.planned, t.finished, t.failed) == (planned, planned, 0)
        matches = session.scalars(select(Match).where(Match.tournament_id == tid)).all()
        assert sorted(m.ordinal for m in matches) == list(range(planned))
        per_match = session.execute(
            select(Event.match_id, func.count(), func.max(Event.seq)).group_by(Event.match_id)
        ).all()
        assert len(per_match) == planned  # every match has its events, recorded once
        assert all(n == top + 1 for _, n, top in per_match)
        for model, rows in ((TeamKpi, 2), (RobotKpi, 6)):
            counts = session.execute(select(model.match_id, func.count()).group_by(model.match_id))
            assert sorted(n for _, n in counts) == [rows] * planned
        by_runner = Counter(m.claimed_by for m in matches)
    db.dispose()
    return by_runner


@pytest.mark.slow
def test_two_runner_processes_share_a_tournament(database_url, tmp_path):
    tid = create(database_url, matches_per_pair=10, match_steps=400)
    env = {**os.environ, "VSSS_DATA_DIR": str(tmp_path), "VSSS_DATABASE_URL": database_url}
    run = [sys.executable, "-m", "cli", "tournament", "run", str(tid)]
    procs = [
        subprocess.Popen(
            [*run, "--workers", "1", "--batch-size", "2"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        for _ in range(2)
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err.decode()
    by_runner = assert_played_exactly_once(database_url, tid, 30)
    pids = {int(runner.split(":")[1]) for runner in by_runner}
    assert pids == {p.pid for p in procs}  # both runners played some
    db = open_database(database_url)
    with db.session() as session:
        assert session.get(Tournament, tid).status == "finished"
        # one rating snapshot (davidson and openskill, three agents), not one per runner
        assert session.scalar(select(func.count()).select_from(RatingSnapshot)) == 6
    db.dispose()


def claim_and_play(url: str, tid: int, runner_id: str, data_dir: str, start) -> int:
    """One claimer process: claim batches of 1 to 3 and record them until nothing is pending;
    returns how many it recorded."""
    db = open_database(url, migrate_schema=False)
    start.wait()
    recorded, size = 0, 1
    while True:
        with db.session() as session:
            jobs = [job_for(m) for m in claim_batch(session, tid, runner_id, size=size)]
            if not jobs:  # only at the end, never because the other claimer won a race
                assert count_matches(session, tid)["pending"] == 0
                break
        for outcome in play_batch(jobs):
            assert record_outcome(db, outcome, runner_id=runner_id, data_dir=Path(data_dir))
            recorded += 1
        size = size % 3 + 1
    db.dispose()
    return recorded


def test_two_processes_claiming_in_a_loop_never_share_a_match(database_url, tmp_path):
    tid = create(database_url, matches_per_pair=12, match_steps=20)
    context = multiprocessing.get_context("spawn")
    runners = ["elsewhere:1:first", "elsewhere:2:second"]  # nothing here releases claims
    with context.Manager() as manager, context.Pool(2) as pool:
        start = manager.Barrier(2)
        results = [
            pool.apply_async(claim_and_play, (database_url, tid, r, str(tmp_path), start))
            for r in runners
        ]
        recorded = [r.get(timeout=300) for r in results]
    by_runner = assert_played_exactly_once(database_url, tid, 36)
    assert by_runner == dict(zip(runners, recorded, strict=True))
    assert all(n > 0 for n in recorded)  # both claimed some


def test_a_claim_waits_for_the_claim_under_way_rather_than_report_nothing_pending(postgres_url):
    """On PostgreSQL the claim's reads skip rows another claim has locked (SKIP LOCKED). When
    that claim holds every pending match, claim_batch must wait for it to commit, not return
    empty (which means "nothing is pending") while matches are still pending."""
    tid = create(postgres_url, matches_per_pair=2, match_steps=20)
    db = open_database(postgres_url, migrate_schema=False)
    result: list = []
    with db.session() as holder:
        pending = (Match.tournament_id == tid, Match.status == "pending")
        rows = holder.scalars(select(Match).where(*pending).with_for_update()).all()
        assert len(rows) == 6
        for row in rows:
            row.status, row.claimed_by = "running", "elsewhere:1:holder"
        holder.flush()  # locked and changed, not committed

        def claim() -> None:
            with db.session() as session:
                result.append(claim_batch(session, tid, "elsewhere:2:second", size=3))

        waiter = threading.Thread(target=claim)
        waiter.start()
        waiter.join(timeout=0.5)
        assert waiter.is_alive() and not result  # waiting for the holder, not "none pending"
    waiter.join(timeout=30)  # the holder committed: now nothing is pending
    assert result == [[]]
    with db.session() as session:
        assert count_matches(session, tid)["pending"] == 0
    db.dispose()


class InlineExecutor:
    """Plays batches in the test's process; `then` runs once, after the last batch, before
    the runner that owns this executor goes on to end the tournament."""

    workers = 1

    def __init__(self, then=None) -> None:
        self.then = then

    def run(self, batches):
        for jobs in batches:
            yield play_batch(jobs)
        if self.then is not None:
            self.then, then = None, self.then
            then()

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        pass


def test_two_runners_ending_at_once_finish_the_tournament_once(database_url, tmp_path):
    tid = create(database_url, matches_per_pair=2, match_steps=20)
    db = open_database(database_url)
    late = TournamentRunner(db, InlineExecutor(), data_dir=tmp_path)
    # the late runner starts (and finds nothing left to play) after the first one recorded
    # every match and before it ends the tournament
    first = TournamentRunner(db, InlineExecutor(then=lambda: late.run(tid)), data_dir=tmp_path)
    assert first.run(tid).status == "finished"
    with db.session() as session:
        t = session.get(Tournament, tid)
        assert (t.status, t.finished, t.planned) == ("finished", 6, 6)
        assert session.scalar(select(func.count()).select_from(RatingSnapshot)) == 6
    db.dispose()
