"""The tournament worker: pending tournaments are played, cancelled ones skipped, dead runners'
tournaments resumed, a stop leaves a tournament resumable, a broken one does not stop it."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from sqlalchemy import select, update

from league.daemon import TournamentDaemon, runnable_tournaments
from league.db import open_database
from league.executors import LocalExecutor
from league.models import Match, Tournament
from league.registration import resolve_participants
from league.schedule import TournamentConfig
from league.store import claim_batch, count_matches, create_tournament


@pytest.fixture
def db(tmp_path):
    database = open_database(f"sqlite:///{tmp_path / 'league.db'}")
    yield database
    database.dispose()


@pytest.fixture(scope="module")
def executor():
    # one worker process: batches are played one at a time, so a test can act between them
    with LocalExecutor(workers=1) as ex:
        yield ex


def create(db, refs=("random", "still"), **settings) -> int:
    settings.setdefault("format", "round-robin")
    settings.setdefault("match_steps", 100)
    settings.setdefault("matches_per_pair", 2)
    with db.session() as session:
        agents = resolve_participants(session, list(refs))
        config = TournamentConfig(agents=tuple(a.id for a in agents), **settings)
        return create_tournament(session, config).id


def status(db, tid) -> tuple[str, dict[str, int]]:
    with db.session() as session:
        return session.get(Tournament, tid).status, count_matches(session, tid)


def dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def worker(db, executor, tmp_path, **kw) -> TournamentDaemon:
    # these tests are about tournaments: the standing ladder is tests/league/test_ladder_*.py's
    kw.setdefault("ladder", False)
    return TournamentDaemon(db, data_dir=tmp_path, executor=executor, batch_size=2, **kw)


def test_pending_tournaments_are_played_oldest_first_and_a_cancelled_one_is_skipped(
    db, executor, tmp_path
):
    first = create(db)
    cancelled = create(db, ["scripted", "still"])
    second = create(db, ["scripted", "random"], matches_per_pair=4)
    with db.session() as session:
        session.get(Tournament, cancelled).status = "cancelled"
    results = worker(db, executor, tmp_path).run(once=True)
    assert [(r.tournament_id, r.status, r.finished) for r in results] == [
        (first, "finished", 2),
        (second, "finished", 4),
    ]
    assert status(db, first) == ("finished", {"pending": 0, "running": 0, "finished": 2,
                                              "failed": 0})  # fmt: skip
    assert status(db, cancelled) == ("cancelled", {"pending": 2, "running": 0, "finished": 0,
                                                   "failed": 0})  # fmt: skip
    assert worker(db, executor, tmp_path).run(once=True) == []  # nothing left to run


def test_a_tournament_cancelled_while_it_runs_stops_at_the_next_batch(db, executor, tmp_path):
    tid = create(db, matches_per_pair=6)

    def cancel(progress) -> None:
        with db.session() as session:
            session.get(Tournament, tid).status = "cancelled"

    (result,) = worker(db, executor, tmp_path, progress=cancel).run(once=True)
    assert (result.status, result.finished) == ("cancelled", 2)  # the first batch of two
    assert status(db, tid)[1] == {"pending": 4, "running": 0, "finished": 2, "failed": 0}


def test_a_running_tournament_whose_runner_died_is_resumed_but_not_a_live_one(
    db, executor, tmp_path
):
    host = socket.gethostname()
    orphan, live = create(db, matches_per_pair=4), create(db, ["scripted", "still"])
    with db.session() as session:
        for tid, runner in (
            (orphan, f"{host}:{dead_pid()}:gone"),
            (live, f"{host}:{os.getpid()}:x"),
        ):
            session.get(Tournament, tid).status = "running"
            claim_batch(session, tid, runner, size=2)
    with db.session() as session:
        assert runnable_tournaments(session) == [orphan]
    (result,) = worker(db, executor, tmp_path).run(once=True)
    assert (result.tournament_id, result.status, result.finished) == (orphan, "finished", 4)
    assert status(db, live) == ("running", {"pending": 0, "running": 2, "finished": 0,
                                            "failed": 0})  # fmt: skip


def test_a_running_tournament_without_claims_is_resumed_once_it_has_been_idle(db, tmp_path):
    tid = create(db)
    with db.session() as session:
        session.get(Tournament, tid).status = "running"
        session.get(Tournament, tid).updated_at = None
    with db.session() as session:
        assert runnable_tournaments(session) == [tid]  # never touched by a runner
        session.execute(
            update(Tournament).where(Tournament.id == tid).values(updated_at=Tournament.created_at)
        )
    with db.session() as session:
        assert runnable_tournaments(session, orphan_after_s=3600) == []  # maybe starting up
        assert runnable_tournaments(session, orphan_after_s=0) == [tid]


def test_a_stop_finishes_the_batch_in_flight_and_leaves_the_tournament_pending(
    db, executor, tmp_path
):
    tid = create(db, matches_per_pair=6)
    stopper = worker(db, executor, tmp_path)
    stopper.progress = lambda progress: stopper.stop()
    (result,) = stopper.run(once=True)
    assert (result.status, result.finished) == ("pending", 2)
    assert status(db, tid)[1] == {"pending": 4, "running": 0, "finished": 2, "failed": 0}
    (result,) = worker(db, executor, tmp_path).run(once=True)  # the next worker resumes it
    assert (result.status, result.finished, result.planned) == ("finished", 6, 6)


def test_a_tournament_that_cannot_be_run_is_marked_failed_and_the_next_one_runs(
    db, executor, tmp_path
):
    broken, fine = create(db), create(db)
    with db.session() as session:
        session.get(Tournament, broken).config = {"format": "round-robin", "colour": "red"}
    results = worker(db, executor, tmp_path).run(once=True)
    assert [(r.tournament_id, r.status) for r in results] == [
        (broken, "failed"),
        (fine, "finished"),
    ]


def test_a_run_that_breaks_off_is_put_back_pending_with_its_claims_released(db, tmp_path):
    tid = create(db, matches_per_pair=4)

    class Exploding(LocalExecutor):
        def run(self, batches):
            next(iter(batches))  # claims a batch, then the executor fails
            raise RuntimeError("a worker process died during start-up (exit code 1)")

    with Exploding(workers=1) as ex:
        (result,) = worker(db, ex, tmp_path).run(once=True)
    assert result.status == "error"
    assert status(db, tid) == ("pending", {"pending": 4, "running": 0, "finished": 0,
                                           "failed": 0})  # fmt: skip


def _worker_process(data_dir, *args: str) -> subprocess.Popen:
    env = {**os.environ, "VSSS_DATA_DIR": str(data_dir)}
    env.pop("VSSS_DATABASE_URL", None)
    return subprocess.Popen(
        [sys.executable, "-m", "cli", "worker", "--workers", "1", "--no-ladder", *args],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow
def test_vsss_worker_stops_on_sigterm_and_the_next_one_finishes_the_tournament(tmp_path):
    data = tmp_path / "data"
    db = open_database(f"sqlite:///{data / 'league.db'}")
    tid = create(db, ["scripted", "random"], matches_per_pair=20, match_steps=2000)
    proc = _worker_process(data, "--batch-size", "2")
    try:
        deadline = time.monotonic() + 120
        while status(db, tid)[1]["finished"] < 2:  # it is under way
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    assert "SIGTERM: stopping after the batches in flight" in stderr
    state, counts = status(db, tid)
    assert state == "pending" and counts["running"] == 0 and 2 <= counts["finished"] < 20
    done = _worker_process(data, "--once")
    _, stderr = done.communicate(timeout=300)
    assert done.returncode == 0, stderr
    with db.session() as session:
        matches = session.scalars(select(Match).where(Match.tournament_id == tid)).all()
        assert [m.status for m in matches] == ["finished"] * 20
        assert session.get(Tournament, tid).status == "finished"
    db.dispose()


def test_an_executor_and_the_kind_of_one_to_make_are_not_both_taken(db, executor, tmp_path):
    with pytest.raises(ValueError, match="pass an executor, or the kind and address"):
        TournamentDaemon(db, data_dir=tmp_path, executor=executor, executor_kind="ray")
    with pytest.raises(ValueError, match="pass an executor, or the kind and address"):
        TournamentDaemon(db, data_dir=tmp_path, executor=executor, address="ray-head:6379")
