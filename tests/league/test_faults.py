"""Faults a league meets in operation, each ending in a clear state with nothing recorded lost.

- a runner killed with SIGKILL 20 times, at random points (mid-match, mid-commit), rerun each
  time: the planned matches, each once, identical to a clean run of the same tournament;
- the database locked by another writer: waited out, or a clear stop that resumes;
- the data directory full: nothing half-recorded, a clear stop, and a rerun completes;
- a corrupted trajectory file: a clear error from `vsss replay`, the web route and
  `load_stored_match`, never a traceback or a 500, and the other matches still load;
- a bundle deleted or moved while its tournament runs: its matches fail with the reason,
  the tournament ends, and once the bundle is back `--retry-failed` completes it.

`tests/league/test_ray_cluster.py` kills a Ray worker node mid-tournament. The figures these
print (`pytest -s`) are the README's "Faults" table.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from typer.testing import CliRunner

from agents.bundle import pack_bundle
from agents.registry import SHIPPED_DIR
from arena.trajectory import Trajectory
from cli import app as cli_app
from league import db as league_db
from league import runner as league_runner
from league.batch import play_batch
from league.db import Database, open_database
from league.executors import LocalExecutor
from league.models import Event, Match, RobotKpi, TeamKpi, Tournament
from league.registration import resolve_participants
from league.replays import ReplayError, load_stored_match, verify_match
from league.runner import RunInterrupted, TournamentRunner
from league.schedule import TournamentConfig
from league.settings import get_settings
from league.store import claim_batch, count_matches, create_tournament, job_for, record_outcome

AGENTS = ["random", "still", "scripted"]
# generous per-step budgets: on a loaded machine a 25 ms budget can time a team out, and a
# timed-out step would make a match differ from its clean re-run
BUDGET_S = 1.0


def create(db: Database, refs: list[str], **settings) -> int:
    settings.setdefault("format", "round-robin")
    settings.setdefault("match_steps", 50)
    settings.setdefault("step_budget_s", BUDGET_S)
    with db.session() as session:
        agents = resolve_participants(session, refs)
        config = TournamentConfig(agents=tuple(a.id for a in agents), **settings)
        return create_tournament(session, config).id


def finished(db: Database, tid: int) -> int:
    with db.session() as session:
        return session.get(Tournament, tid).finished


def rows(db: Database, tid: int) -> dict[int, tuple]:
    """ordinal -> what a user sees of a match: players, seed, status, score, steps, the
    trajectory's sha256, its events (kind, step) in order and its KPI rows per side."""
    out = {}
    with db.session() as session:
        for m in session.scalars(select(Match).where(Match.tournament_id == tid)):
            events = session.execute(
                select(Event.seq, Event.kind, Event.step)
                .where(Event.match_id == m.id)
                .order_by(Event.seq)
            ).all()
            assert [e.seq for e in events] == list(range(len(events)))  # none doubled
            kpis = tuple(
                sorted(session.scalars(select(TeamKpi.side).where(TeamKpi.match_id == m.id)))
            )
            robots = session.scalar(
                select(func.count()).select_from(RobotKpi).where(RobotKpi.match_id == m.id)
            )
            out[m.ordinal] = (
                m.blue.label,
                m.yellow.label,
                m.seed,
                m.status,
                (m.score_blue, m.score_yellow),
                m.steps,
                m.trajectory_sha256,
                tuple((e.kind, e.step) for e in events),
                kpis,
                robots,
            )
    return out


def assert_complete(db: Database, tid: int, planned: int, *, failed: int = 0) -> dict[int, tuple]:
    """The tournament ended with exactly its planned matches, each recorded once."""
    with db.session() as session:
        t = session.get(Tournament, tid)
        assert (t.status, t.planned, t.finished, t.failed) == ("finished", planned, planned, failed)
        counts = count_matches(session, tid)
        assert counts == {
            "pending": 0,
            "running": 0,
            "finished": planned - failed,
            "failed": failed,
        }
    recorded = rows(db, tid)
    assert sorted(recorded) == list(range(planned))  # none lost, none doubled
    for row in recorded.values():
        if row[3] == "finished":
            assert row[8] == ("blue", "yellow") and row[9] == 6  # one KPI row per side, robot
            assert row[6] is not None  # and its trajectory
    return recorded


def clean_run(tmp_path: Path, refs: list[str], **settings) -> dict[int, tuple]:
    """The same tournament played once without faults, in a database of its own."""
    db = open_database(f"sqlite:///{tmp_path / 'clean.db'}")
    tid = create(db, refs, **settings)
    with LocalExecutor(1) as executor:
        TournamentRunner(db, executor, data_dir=tmp_path / "clean").run(tid)
    recorded = rows(db, tid)
    db.dispose()
    return recorded


# --- 1. the runner killed with SIGKILL, 20 times ------------------------------------------------


def _run_cli(tid: int, env: dict, log: Path) -> subprocess.Popen:
    with log.open("ab") as err:
        return subprocess.Popen(
            [sys.executable, "-m", "cli", "tournament", "run", str(tid)]
            + ["--workers", "1", "--batch-size", "3"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,  # its worker processes share its process group
        )


def _wait(db: Database, tid: int, proc: subprocess.Popen, *, target: int, timeout_s: float) -> None:
    """Until `target` matches are recorded, the runner exits, or `timeout_s` passes."""
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline and finished(db, tid) < target:
        time.sleep(0.002)


def _leftovers(data_dir: Path, tid: int, db: Database) -> tuple[set[str], set[str]]:
    """Trajectory files of matches not recorded (a kill between the file and the commit),
    and temporary files (a kill while writing one)."""
    folder = data_dir / "trajectories" / f"t{tid}"
    with db.session() as session:
        done = set(
            session.scalars(
                select(Match.trajectory_path).where(
                    Match.tournament_id == tid, Match.status == "finished"
                )
            )
        )
    files = {f"trajectories/t{tid}/{p.name}" for p in folder.glob("*.npz")}
    return files - done, {p.name for p in folder.glob("*.tmp")}


@pytest.mark.slow
def test_a_runner_killed_20_times_at_random_points_ends_with_exactly_the_planned_matches(
    database_url, tmp_path
):
    env = {**os.environ, "VSSS_DATA_DIR": str(tmp_path), "VSSS_DATABASE_URL": database_url}
    db = open_database(database_url)
    settings = {"matches_per_pair": 40, "match_steps": 40}  # 120 short matches: many commits
    tid = create(db, AGENTS, **settings)
    planned = 120
    rng = np.random.default_rng(20261212)
    log = tmp_path / "runner-stderr.log"
    kills = in_commit = mid_write = before_first = 0
    orphans_seen: set[str] = set()
    temporary_seen: set[str] = set()
    while kills < 20:
        before = finished(db, tid)
        proc = _run_cli(tid, env, log)
        if kills % 2 == 0:  # just after a commit, while the rest of its batch is recorded
            _wait(db, tid, proc, target=before + 1, timeout_s=180)
            time.sleep(rng.uniform(0.0, 0.01))
        else:  # at a random moment: starting up, mid-match, or between matches
            _wait(db, tid, proc, target=before + 3, timeout_s=rng.uniform(0.3, 4.0))
        if proc.poll() is not None:
            break  # it finished the tournament first: the assert below says so
        os.killpg(proc.pid, signal.SIGKILL)  # the runner and its worker, mid-flight
        proc.wait()
        kills += 1
        orphans, temporary = _leftovers(tmp_path, tid, db)
        in_commit += bool(orphans - orphans_seen)
        mid_write += bool(temporary - temporary_seen)
        before_first += finished(db, tid) == before
        orphans_seen |= orphans
        temporary_seen |= temporary
    assert kills == 20, f"the runner exited after {kills} kills: {log.read_text()[-3000:]}"
    proc = _run_cli(tid, env, log)
    assert proc.wait(timeout=600) == 0, log.read_text()[-3000:]

    recorded = assert_complete(db, tid, planned)
    reference = clean_run(tmp_path, AGENTS, **settings)
    lost = sum(recorded[o] != reference[o] for o in reference)  # a match not as played clean
    with db.session() as session:
        ordinals = list(session.scalars(select(Match.ordinal).where(Match.tournament_id == tid)))
    duplicates = len(ordinals) - len(set(ordinals))
    _, temporary = _leftovers(tmp_path, tid, db)
    db.dispose()
    print(
        f"\nrunner SIGKILL: {kills} kills survived ({in_commit} between a trajectory write and "
        f"its commit, {mid_write} while a trajectory was being written, {before_first} before "
        f"the run's first record); {planned} planned, {len(recorded)} recorded, {lost} lost or "
        f"different from a clean run, {duplicates} duplicates, {len(temporary)} stray files"
    )
    assert lost == 0 and duplicates == 0 and not temporary


# --- 2. the database locked by another writer ---------------------------------------------------


def _sqlite_file(db: Database) -> str:
    return db.engine.url.database


class _WriteLock(threading.Thread):
    """Another writer: once `after` matches are recorded, BEGIN EXCLUSIVE on the SQLite file
    and hold it for `hold_s` seconds or until `release` is set."""

    def __init__(self, path: str, tid: int, *, after: int, hold_s: float = 600.0) -> None:
        super().__init__(daemon=True)
        self.path, self.tid, self.after, self.hold_s = path, tid, after, hold_s
        self.release = threading.Event()
        self.held: int | None = None  # matches recorded when the lock was taken
        self.at_release: int | None = None

    def run(self) -> None:
        conn = sqlite3.connect(self.path, timeout=60, isolation_level=None)
        query = "SELECT finished FROM tournaments WHERE id = ?"
        while conn.execute(query, (self.tid,)).fetchone()[0] < self.after:
            time.sleep(0.005)
        conn.execute("BEGIN EXCLUSIVE")
        self.held = conn.execute(query, (self.tid,)).fetchone()[0]
        self.release.wait(self.hold_s)
        self.at_release = conn.execute(query, (self.tid,)).fetchone()[0]
        conn.execute("COMMIT")
        conn.close()


def test_a_write_lock_held_by_another_writer_is_waited_out(tmp_path):
    db = open_database(f"sqlite:///{tmp_path / 'league.db'}")
    tid = create(db, ["random", "still"], matches_per_pair=12)
    lock = _WriteLock(_sqlite_file(db), tid, after=2, hold_s=3.0)
    lock.start()
    with LocalExecutor(1) as executor:
        runner = TournamentRunner(db, executor, data_dir=tmp_path, batch_size=1)
        tournament = runner.run(tid)  # within SQLite's 30 s busy timeout: no error at all
    lock.join(timeout=60)
    assert lock.held is not None and lock.at_release == lock.held  # nothing written meanwhile
    assert lock.held < 12  # so the runner had matches to record while it was locked out
    assert tournament.status == "finished"
    assert_complete(db, tid, 12)
    print(f"\ndatabase locked for 3 s, {lock.held} matches in: waited out, 12/12, no error")
    db.dispose()


def test_a_write_lock_held_too_long_stops_the_run_clearly_and_it_resumes(league_env, monkeypatch):
    monkeypatch.setattr(league_db, "SQLITE_BUSY_TIMEOUT_MS", 200)  # not 30 s, for the test
    monkeypatch.setattr(league_runner, "DB_BACKOFF_S", 0.1)
    db = open_database(get_settings().database)
    tid = create(db, ["random", "still"], matches_per_pair=12)
    lock = _WriteLock(_sqlite_file(db), tid, after=2)
    lock.start()
    args = ["tournament", "run", str(tid), "--workers", "1", "--batch-size", "1"]
    result = CliRunner().invoke(cli_app, args)
    recorded_before = rows(db, tid)  # read under the lock: WAL readers are never blocked
    lock.release.set()
    lock.join(timeout=60)
    out = " ".join(result.output.split())
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert f"tournament {tid} stopped: the database refused a write after 3 tries" in out
    assert "(database is locked)" in out and "run the tournament again" in out
    done = {o: r for o, r in recorded_before.items() if r[3] == "finished"}
    assert len(done) == lock.held and lock.at_release == lock.held >= 2

    result = CliRunner().invoke(cli_app, args)  # the same process: the stopped run's claims
    assert result.exit_code == 0, result.output  # count as dead
    recorded = assert_complete(db, tid, 12)
    assert all(recorded[o] == row for o, row in done.items())  # kept as they were
    print(
        f"\ndatabase locked: held {lock.held} matches in, the run stopped with exit code 1 "
        "and a clear message; the rerun recorded 12/12, earlier rows unchanged"
    )
    db.dispose()


# --- 3. the data directory full ---------------------------------------------------------------


def test_a_full_data_directory_records_nothing_half_and_a_rerun_completes(
    database_url, tmp_path, monkeypatch
):
    db = open_database(database_url)
    tid = create(db, AGENTS, matches_per_pair=2)
    synced = []
    real_fsync = os.fsync

    def fsync(fd: int) -> None:  # the runner's only fsync: a trajectory file's, before rename
        if len(synced) >= 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        synced.append(fd)
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    with LocalExecutor(1) as executor:
        runner = TournamentRunner(db, executor, data_dir=tmp_path, batch_size=2)
        with pytest.raises(RunInterrupted) as stopped:
            runner.run(tid)
    message = str(stopped.value)
    assert f"tournament {tid} stopped: match " in message
    assert "No space left on device" in message and "run the tournament again" in message
    monkeypatch.undo()  # space is freed

    with db.session() as session:
        t = session.get(Tournament, tid)
        matches = session.scalars(select(Match).where(Match.tournament_id == tid)).all()
        done = [m for m in matches if m.status == "finished"]
        assert (t.status, t.finished, t.failed, len(done)) == ("running", 3, 0, 3)
        assert {m.status for m in matches} == {"finished", "pending"}  # in flight: released
        for m in done:  # each finished match has its trajectory, intact
            Trajectory.load(tmp_path / m.trajectory_path, sha256=m.trajectory_sha256)
        unrecorded = [m.id for m in matches if m.status != "finished"]
        events = session.scalar(select(func.count()).where(Event.match_id.in_(unrecorded)))
        assert events == 0
    folder = tmp_path / "trajectories" / f"t{tid}"
    assert sorted(p.name for p in folder.iterdir()) == sorted(f"m{m.id}.npz" for m in done)
    before = rows(db, tid)

    with LocalExecutor(1) as executor:
        TournamentRunner(db, executor, data_dir=tmp_path, batch_size=2).run(tid)
    recorded = assert_complete(db, tid, 6)
    assert all(recorded[o] == before[o] for o, r in before.items() if r[3] == "finished")
    print(f"\ndisk full: stopped after 3 of 6 matches ({message[:60]}...); rerun: 6/6")
    db.dispose()


# --- 4. a corrupted trajectory file -------------------------------------------------------------


@pytest.fixture
def recorded_matches(league_env):
    """Three finished 50-step matches in the settings' league."""
    db = open_database(get_settings().database)
    with db.session() as session:
        agents = resolve_participants(session, ["scripted", "random"])
        config = TournamentConfig(format="round-robin", agents=tuple(a.id for a in agents),
                                  matches_per_pair=3, match_steps=50)  # fmt: skip
        tid = create_tournament(session, config).id
        jobs = [job_for(m) for m in claim_batch(session, tid, "r", size=3)]
    for outcome in play_batch(jobs):
        assert record_outcome(db, outcome, runner_id="r", data_dir=league_env)
    yield db, league_env
    db.dispose()


def test_a_corrupted_trajectory_is_a_clear_error_everywhere_and_the_others_still_load(
    recorded_matches, tmp_path
):
    from web.app import create_app
    from web.deps import get_database

    db, data_dir = recorded_matches
    app = create_app()
    app.dependency_overrides[get_database] = lambda: db
    with TestClient(app, raise_server_exceptions=False) as http:
        _check_corruption(http, db, data_dir, tmp_path)
    print("\ncorrupted trajectory: replay --verify exit 1, replay exit 2, HTTP 404 with the reason")


def _check_corruption(http: TestClient, db: Database, data_dir: Path, tmp_path: Path) -> None:
    assert http.get("/api/matches/1/replay.rrd").status_code == 200  # cached from now on
    files = {}
    with db.session() as session:
        for match_id in (1, 2, 3):
            files[match_id] = data_dir / session.get(Match, match_id).trajectory_path
    size = files[1].stat().st_size
    files[1].write_bytes(np.random.default_rng(5).bytes(size))  # garbage, same length
    files[2].write_bytes(files[2].read_bytes()[: files[2].stat().st_size // 2])  # truncated

    for match_id in (1, 2):
        expected = f"match {match_id}: the trajectory file trajectories/t1/m{match_id}.npz is "
        expected += "corrupted: it does not match its recorded sha256"
        with pytest.raises(ReplayError, match=expected):
            load_stored_match(db, match_id, data_dir=data_dir)
        check = verify_match(db, match_id, data_dir=data_dir)
        assert not check.ok and check.message.startswith(expected)
        for args, code in ((["--verify"], 1), (["-o", str(tmp_path / "x.rrd")], 2)):
            result = CliRunner().invoke(cli_app, ["replay", str(match_id), *args])
            assert result.exit_code == code and "Traceback" not in result.output
            assert expected in " ".join(result.output.split())
        response = http.get(f"/api/matches/{match_id}/replay.rrd")  # not the cached file
        assert response.status_code == 404
        assert response.json()["detail"].startswith(expected)
        assert str(data_dir) not in response.json()["detail"]  # no server paths

    assert load_stored_match(db, 3, data_dir=data_dir).trajectory.steps == 50  # the others load
    assert verify_match(db, 3, data_dir=data_dir).ok
    assert http.get("/api/matches/3/replay.rrd").status_code == 200
    files[3].unlink()
    response = http.get("/api/matches/3/replay.rrd")
    assert response.status_code == 404
    missing = "match 3: the trajectory file trajectories/t1/m3.npz is missing"
    assert response.json() == {"detail": missing}


# --- 5. a bundle deleted from under a running tournament ---------------------------------------


@pytest.mark.parametrize("how", ["directory deleted", "zip renamed"])
def test_a_bundle_removed_mid_tournament_fails_its_matches_and_retry_completes_it(
    how, database_url, tmp_path, monkeypatch
):
    source = tmp_path / "doomed-src"
    shutil.copytree(SHIPPED_DIR / "scripted-v1", source)
    if how == "zip renamed":
        bundle = tmp_path / "doomed.zip"
        pack_bundle(source, bundle)
    else:
        bundle = source
    db = open_database(database_url)
    # the bundle's pairings come first, so a worker has loaded (and cached) it before it goes
    tid = create(db, [str(bundle), "random", "still"], matches_per_pair=4)
    before: dict[int, tuple] = {}

    def remove_the_bundle(progress) -> None:
        if before:
            return
        before.update(rows(db, tid))  # after the first batch: two matches recorded
        if bundle.is_dir():
            shutil.rmtree(bundle)
        else:
            bundle.rename(bundle.with_suffix(".moved"))

    with LocalExecutor(1) as executor:
        runner = TournamentRunner(
            db, executor, data_dir=tmp_path, batch_size=2, progress=remove_the_bundle
        )
        tournament = runner.run(tid)  # the runner does not crash
    assert (tournament.status, tournament.finished, tournament.failed) == ("finished", 12, 6)
    recorded = assert_complete(db, tid, 12, failed=6)
    kept = {o: r for o, r in before.items() if r[3] == "finished"}
    assert len(kept) == 2 and all(recorded[o] == r for o, r in kept.items())
    with db.session() as session:
        failed = session.scalars(select(Match).where(Match.status == "failed")).all()
        assert sorted(m.ordinal for m in failed) == list(range(2, 8))  # every later one of it
        assert all(f"cannot load {bundle}" in m.error for m in failed)

    if bundle.suffix == ".zip":  # put it back
        bundle.with_suffix(".moved").rename(bundle)
    else:
        shutil.copytree(SHIPPED_DIR / "scripted-v1", bundle)
    monkeypatch.setenv("VSSS_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("VSSS_DATABASE_URL", database_url)
    get_settings.cache_clear()
    args = ["tournament", "run", str(tid), "--workers", "1", "--retry-failed"]
    result = CliRunner().invoke(cli_app, args)
    get_settings.cache_clear()
    assert result.exit_code == 0, result.output
    assert f"tournament {tid}: finished, 12/12 matches (0 failed)" in result.output
    recorded = assert_complete(db, tid, 12)
    assert all(recorded[o] == r for o, r in kept.items())
    print(f"\nbundle {how}: 6 of 12 matches failed with the reason; --retry-failed: 12/12")
    db.dispose()
