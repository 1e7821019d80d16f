"""Tournaments end to end: planned, played by worker processes, recorded, resumable."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select, update

from league.db import open_database
from league.executors import LocalExecutor
from league.leaderboard import leaderboard
from league.models import Event, Match, RatingSnapshot, Tournament
from league.registration import resolve_participants
from league.runner import TournamentError, TournamentRunner
from league.schedule import TournamentConfig
from league.store import count_matches, create_tournament


@pytest.fixture
def db(database_url):
    database = open_database(database_url)
    yield database
    database.dispose()


@pytest.fixture(scope="module")
def executor():
    with LocalExecutor(workers=2) as ex:
        yield ex


def create(db, refs, **settings) -> int:
    settings.setdefault("format", "round-robin")
    settings.setdefault("match_steps", 60)
    with db.session() as session:
        agents = resolve_participants(session, refs)
        config = TournamentConfig(agents=tuple(a.id for a in agents), **settings)
        return create_tournament(session, config).id


def test_a_round_robin_is_played_recorded_and_rated(db, executor, tmp_path):
    tid = create(db, ["random", "still", "scripted"], matches_per_pair=4)
    seen = []
    runner = TournamentRunner(
        db, executor, data_dir=tmp_path, batch_size=3, progress=lambda p: seen.append(p)
    )
    tournament = runner.run(tid)
    assert tournament.status == "finished" and tournament.finished == tournament.planned == 12
    assert seen and seen[-1].finished == 12 and seen[-1].eta_s == 0
    with db.session() as session:
        matches = session.scalars(select(Match).where(Match.tournament_id == tid)).all()
        assert {m.status for m in matches} == {"finished"}
        for m in matches:
            assert m.steps == 60 and (tmp_path / m.trajectory_path).is_file()
            assert m.cpu_s > 0
        board = leaderboard(session, tournament_id=tid, n_boot=20)
        snapshots = session.scalar(select(func.count()).select_from(RatingSnapshot))
    assert sorted(board["agent"]) == ["random", "scripted", "still"]
    assert board["games"].tolist() == [8, 8, 8]
    assert snapshots == 6  # davidson and openskill for three agents
    assert runner.run(tid).finished == 12  # running a finished tournament changes nothing


def test_a_match_that_cannot_be_played_is_recorded_failed_and_the_rest_go_on(
    db, executor, tmp_path
):
    bundle = tmp_path / "doomed"
    shutil.copytree(Path("agents/bundles/scripted-v1"), bundle)
    tid = create(db, ["random", "still", str(bundle)], matches_per_pair=2)
    shutil.rmtree(bundle)  # gone before the tournament runs
    tournament = TournamentRunner(db, executor, data_dir=tmp_path).run(tid)
    assert tournament.status == "finished" and tournament.finished == 6
    with db.session() as session:
        failed = session.scalars(select(Match).where(Match.status == "failed")).all()
        assert len(failed) == tournament.failed == 4  # every match of the missing bundle
        assert all("cannot load" in m.error and "doomed" in m.error for m in failed)
        assert count_matches(session, tid)["finished"] == 2


def test_an_sprt_match_up_stops_as_soon_as_it_is_decided(db, executor, tmp_path):
    tid = create(
        db, ["scripted", "still"], format="sprt", match_steps=400, elo0=0, elo1=50, max_pairs=200
    )
    tournament = TournamentRunner(db, executor, data_dir=tmp_path, batch_size=4).run(tid)
    assert tournament.status == "finished"
    result = tournament.result
    assert result["decision"] == "H1" and result["llr"] >= result["upper"]
    assert result["agent"] == "scripted" and result["pairs"] * 2 <= tournament.planned
    assert tournament.planned < 2 * 200  # far short of the cap


def test_a_cancelled_tournament_stops_and_keeps_what_it_played(db, executor, tmp_path):
    tid = create(db, ["random", "still"], matches_per_pair=4)
    with db.session() as session:
        session.execute(update(Tournament).where(Tournament.id == tid).values(status="cancelled"))
    tournament = TournamentRunner(db, executor, data_dir=tmp_path).run(tid)
    assert tournament.status == "cancelled"
    with db.session() as session:
        assert count_matches(session, tid)["pending"] == 4


def test_an_unknown_tournament_is_a_clear_error(db, executor, tmp_path):
    with pytest.raises(TournamentError, match="no tournament with id 99"):
        TournamentRunner(db, executor, data_dir=tmp_path).run(99)


def _vsss(*args: str, env: dict) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cli", *args],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )


@pytest.mark.slow
def test_a_runner_killed_with_sigkill_resumes_to_exactly_the_planned_matches(
    database_url, tmp_path
):
    env = {**os.environ, "VSSS_DATA_DIR": str(tmp_path), "VSSS_DATABASE_URL": database_url}
    db = open_database(database_url)
    tid = create(db, ["random", "still", "scripted"], matches_per_pair=10, match_steps=300)
    kills = 0
    for _ in range(3):  # kill it three times, at growing progress
        proc = _vsss("tournament", "run", str(tid), "--workers", "2", "--batch-size", "2", env=env)
        target = (kills + 1) * 6
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            with db.session() as session:
                done = session.get(Tournament, tid).finished
            if done >= target or proc.poll() is not None:
                break
            time.sleep(0.05)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the runner and its workers, mid-flight
            kills += 1
        proc.wait()
    assert kills >= 2
    proc = _vsss("tournament", "run", str(tid), env=env)
    assert proc.wait(timeout=300) == 0, proc.stderr.read().decode()
    with db.session() as session:
        t = session.get(Tournament, tid)
        assert t.status == "finished" and t.finished == t.planned == 30 and t.failed == 0
        counts = count_matches(session, tid)
        assert counts == {"pending": 0, "running": 0, "finished": 30, "failed": 0}
        ordinals = session.scalars(select(Match.ordinal).where(Match.tournament_id == tid))
        assert sorted(ordinals) == list(range(30))  # none lost, none doubled
        per_match = session.execute(
            select(Event.match_id, func.count(), func.max(Event.seq)).group_by(Event.match_id)
        ).all()
        assert len(per_match) == 30
        assert all(n == top + 1 for _, n, top in per_match)  # no event recorded twice
    db.dispose()


@pytest.mark.slow
def test_a_tournament_runs_on_a_local_ray_instance(tmp_path):
    pytest.importorskip("ray")
    from league.executors.ray import RayExecutor

    db = open_database(f"sqlite:///{tmp_path / 'league.db'}")  # the executor, not the backend
    tid = create(db, ["random", "still", "scripted"], matches_per_pair=2)
    with RayExecutor(num_cpus=2) as executor:
        tournament = TournamentRunner(db, executor, data_dir=tmp_path, batch_size=2).run(tid)
    assert tournament.status == "finished" and tournament.finished == 6 and tournament.failed == 0
    with db.session() as session:
        assert count_matches(session, tid)["finished"] == 6
        assert session.scalar(select(func.count()).select_from(Event)) > 0
    db.dispose()
