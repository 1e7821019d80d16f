"""The stored boards: the keeper refits a board that is behind its matches with analytic
intervals (at most every `refit_s`), gives it the bootstrap once its matches are quiet or its
tournament has ended, drops the board of a deleted tournament, and the worker leaves every
board final after a run."""

from __future__ import annotations

import datetime as dt

import pytest
from sqlalchemy import delete, update

from league.batch import play_batch
from league.boards import BoardKeeper, fingerprint, read_board, refit, refresh_boards
from league.daemon import TournamentDaemon
from league.db import open_database
from league.executors import LocalExecutor
from league.leaderboard import leaderboard
from league.models import StoredBoard, Tournament
from league.registration import resolve_participants
from league.schedule import TournamentConfig
from league.store import claim_batch, create_tournament, job_for, record_outcome


@pytest.fixture
def db(database_url):
    database = open_database(database_url)
    yield database
    database.dispose()


def schedule(db, refs=("scripted", "random"), *, matches_per_pair=2) -> int:
    with db.session() as session:
        agents = resolve_participants(session, list(refs))
        config = TournamentConfig(
            format="round-robin", agents=tuple(a.id for a in agents),
            matches_per_pair=matches_per_pair, match_steps=60,
        )  # fmt: skip
        return create_tournament(session, config, name="t").id


def play(db, tmp_path, tid: int, n: int) -> None:
    """Record the tournament's next `n` matches (it stays running)."""
    with db.session() as session:
        jobs = [job_for(m) for m in claim_batch(session, tid, "test", size=n)]
        session.execute(update(Tournament).where(Tournament.id == tid).values(status="running"))
    for outcome in play_batch(jobs):
        assert record_outcome(db, outcome, runner_id="test", data_dir=tmp_path)


def finish(db, tid: int) -> None:
    with db.session() as session:
        session.execute(update(Tournament).where(Tournament.id == tid).values(status="finished"))


def board(db, tid=None) -> StoredBoard | None:
    with db.session() as session:
        found = read_board(session, tid)
        if found is not None:
            session.expunge(found)
        return found


def age_boards(db, seconds: float) -> None:
    """Make every stored board look `seconds` older (as if fitted that long ago)."""
    with db.session() as session:
        for b in session.query(StoredBoard):
            b.fitted_at = b.fitted_at - dt.timedelta(seconds=seconds)


def test_a_playing_tournament_gets_analytic_boards_at_most_every_refit_s(db, tmp_path):
    tid = schedule(db, matches_per_pair=6)
    play(db, tmp_path, tid, 2)
    keeper = BoardKeeper(db, refit_s=60.0, quiet_s=1e9, bootstrap_every_s=1e9)
    assert keeper.tick() == [("league", "analytic"), (f"tournament:{tid}", "analytic")]
    first = board(db, tid)
    assert first.intervals == "analytic" and first.matches == 2 and first.bootstrap_at is None
    assert [r["agent"] for r in first.rows] and first.head_to_head["agents"]
    play(db, tmp_path, tid, 2)
    assert keeper.tick() == []  # behind, but fitted less than refit_s ago
    assert board(db, tid).matches == 2
    age_boards(db, 61)
    assert keeper.tick() == [("league", "analytic"), (f"tournament:{tid}", "analytic")]
    assert board(db, tid).matches == 4 and board(db).matches == 4
    assert keeper.tick() == []  # up to date: nothing to do


def test_a_quiet_board_gets_the_bootstrap_and_its_estimates_stay(db, tmp_path):
    tid = schedule(db, matches_per_pair=6)
    play(db, tmp_path, tid, 4)
    keeper = BoardKeeper(db, refit_s=0.0, quiet_s=30.0, bootstrap_every_s=1e9)
    keeper.tick()
    analytic = board(db, tid)
    assert keeper.tick() == []  # quiet for less than quiet_s
    age_boards(db, 31)
    assert keeper.tick() == [("league", "bootstrap"), (f"tournament:{tid}", "bootstrap")]
    booted = board(db, tid)
    assert booted.intervals == "bootstrap" and booted.bootstrap_at is not None
    assert booted.version == analytic.version
    # the same point estimates and records; only the Elo and KPI intervals differ
    for a, b in zip(analytic.rows, booted.rows, strict=True):
        assert a["agent"] == b["agent"] and a["wins"] == b["wins"]
        assert a["elo"] == pytest.approx(b["elo"])
    with db.session() as session:
        fresh = leaderboard(session, tournament_id=tid)
    assert [r["elo_low"] for r in booted.rows] == pytest.approx(list(fresh["elo_low"]))


def test_a_board_behind_for_long_gets_the_bootstrap_while_matches_come(db, tmp_path):
    tid = schedule(db, matches_per_pair=8)
    play(db, tmp_path, tid, 2)
    keeper = BoardKeeper(db, refit_s=0.0, quiet_s=1e9, bootstrap_every_s=0.0)
    keeper.tick()  # analytic first: this keeper has not seen the scope before
    play(db, tmp_path, tid, 2)
    done = keeper.tick()
    assert (f"tournament:{tid}", "bootstrap") in done


def test_an_ended_tournament_gets_its_final_board_at_once(db, tmp_path):
    tid = schedule(db, matches_per_pair=6)
    play(db, tmp_path, tid, 2)
    keeper = BoardKeeper(db, refit_s=1e9, quiet_s=1e9, bootstrap_every_s=1e9)
    keeper.tick()
    play(db, tmp_path, tid, 2)
    finish(db, tid)  # ended: no throttle, the bootstrap
    assert keeper.tick() == [("league", "bootstrap"), (f"tournament:{tid}", "bootstrap")]
    assert board(db, tid).matches == 4 and board(db, tid).intervals == "bootstrap"


def test_the_league_board_is_final_only_when_no_tournament_plays(db, tmp_path):
    done, playing = schedule(db), schedule(db, ("scripted", "still"), matches_per_pair=4)
    play(db, tmp_path, done, 2)
    finish(db, done)
    play(db, tmp_path, playing, 2)
    keeper = BoardKeeper(db, refit_s=0.0, quiet_s=1e9, bootstrap_every_s=1e9)
    found = dict(keeper.tick())
    assert found["league"] == "analytic" and found[f"tournament:{done}"] == "bootstrap"
    assert found[f"tournament:{playing}"] == "analytic"
    assert board(db).matches == 4 and len(board(db).rows) == 3


def test_a_deleted_tournament_loses_its_board_and_the_league_refits(db, tmp_path):
    keep, gone = schedule(db), schedule(db, ("scripted", "still"))
    for tid in (keep, gone):
        play(db, tmp_path, tid, 2)
        finish(db, tid)
    refresh_boards(db)
    assert board(db, gone) is not None and board(db).matches == 4
    with db.session() as session:
        session.execute(delete(Tournament).where(Tournament.id == gone))
    refresh_boards(db)
    assert board(db, gone) is None
    assert board(db).matches == 2 and {r["agent"] for r in board(db).rows} == {
        "scripted",
        "random",
    }


def test_refit_of_a_scope_without_matches_stores_nothing(db):
    assert refit(db) is None and board(db) is None
    with db.session() as session:
        assert fingerprint(session).matches == 0


def test_the_worker_leaves_final_boards_after_a_run(db, tmp_path):
    tid = schedule(db)
    with LocalExecutor(workers=1) as executor:
        daemon = TournamentDaemon(
            db, data_dir=tmp_path, executor=executor, poll_s=0.05, ladder=False
        )
        (result,) = daemon.run(once=True)
    assert result.status == "finished"
    for scope in (None, tid):
        stored = board(db, scope)
        assert stored.intervals == "bootstrap" and stored.matches == 2
        with db.session() as session:
            assert stored.version == fingerprint(session, scope).version
