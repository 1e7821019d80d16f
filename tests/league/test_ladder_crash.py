"""The ladder survives its workers as tournaments do: a worker stopped mid-ladder, claims left
by a runner that died, a worker process killed with SIGKILL (its worker processes with it),
on SQLite and PostgreSQL, and on the Ray executor. After each, a new runner resumes: every
planned pair's two matches are recorded exactly once, ordinals and pairs unique and
consecutive, and the ladder plans on from where it was."""

from __future__ import annotations

import hashlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ladder_support import InlineExecutor, check_ladder, make_ladder
from sqlalchemy import select

from league.db import open_database
from league.executors import LocalExecutor
from league.jobs import MatchOutcome
from league.models import Match, Tournament
from league.runner import TournamentRunner
from league.store import claim_batch, count_matches, job_for, record_outcome, runner_ended

HERE = Path(__file__).parent
STEPS = 20  # short real matches


@pytest.fixture
def db(database_url):
    database = open_database(database_url)
    yield database
    database.dispose()


def dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def counts(db, ladder: int) -> dict[str, int]:
    with db.session() as session:
        return count_matches(session, ladder)


def leave_dead_claims(db, ladder: int) -> list:
    """Claim the next pending batch as a runner that died (another host's pid gone) and one
    as a runner of this process whose run ended; returns the jobs they held."""
    gone = f"{socket.gethostname()}:{dead_pid()}:gone"
    ended = "ended-runner"
    runner_ended(ended)
    jobs = []
    with db.session() as session:
        for runner_id in (gone, ended):
            jobs += [(runner_id, job_for(m)) for m in claim_batch(session, ladder, runner_id,
                                                                   size=2)]  # fmt: skip
    return jobs


def test_a_ladder_stopped_mid_run_with_dead_claims_resumes_exactly(db, tmp_path):
    ladder = make_ladder(db)
    claims = 0

    def stop_after_five() -> bool:
        return claims >= 5

    def count(n: int) -> None:
        nonlocal claims
        claims = n

    # two workers, two batches of one pair each per worker: 4 pairs planned at a time
    first = InlineExecutor(2, on_claim=count)
    runner = TournamentRunner(
        db, first, data_dir=tmp_path, batch_size=2, should_stop=stop_after_five
    )
    assert runner.run(ladder).status == "pending"
    stopped = counts(db, ladder)
    assert stopped == {"pending": 6, "running": 0, "finished": 10, "failed": 0}
    held = leave_dead_claims(db, ladder)
    assert len(held) == 4 and counts(db, ladder)["running"] == 4
    # a new runner: the dead claims released, the pending pairs played, one more planning
    second = InlineExecutor(2)
    resumed = TournamentRunner(db, second, data_dir=tmp_path, batch_size=2, ladder_rounds=1)
    assert resumed.run(ladder).status == "pending"
    matches = check_ladder(db, ladder)
    assert len(matches) == 16 + 8 and {m[5] for m in matches} == {"finished"}
    replayed = sorted(j.match_id for jobs in second.claims for j in jobs)
    assert len(replayed) == len(set(replayed)) == 6 + 8  # the 6 pending (4 once claimed) + 8
    # the dead runners' results, should they come: their claims are lost, nothing doubles
    for runner_id, job in held:
        late = MatchOutcome(match_id=job.match_id, ended="full_time", score=(9, 9))
        assert not record_outcome(db, late, runner_id=runner_id, data_dir=tmp_path)
    assert check_ladder(db, ladder) == matches


def test_a_stopped_worker_daemon_leaves_the_ladder_for_the_next(db, tmp_path):
    from league.daemon import TournamentDaemon

    ladder = make_ladder(db)
    daemon: TournamentDaemon | None = None

    def on_claim(n: int) -> None:
        if n == 3:
            daemon.stop()

    daemon = TournamentDaemon(
        db, data_dir=tmp_path, executor=InlineExecutor(2, on_claim=on_claim), batch_size=2,
        boards=False, poll_s=0.05,
    )  # fmt: skip
    daemon.run()
    with db.session() as session:
        assert session.get(Tournament, ladder).status == "pending"
    assert counts(db, ladder) == {"pending": 2, "running": 0, "finished": 6, "failed": 0}
    TournamentDaemon(
        db, data_dir=tmp_path, executor=InlineExecutor(2), batch_size=2, boards=False
    ).run(once=True)  # once: what is pending, and one planning
    matches = check_ladder(db, ladder)
    assert len(matches) == 16 and {m[5] for m in matches} == {"finished"}


# --- real worker processes, killed -----------------------------------------------------------

DRIVER = """
import sys
from pathlib import Path
from league.db import open_database
from league.executors import LocalExecutor
from league.runner import TournamentRunner
url, data_dir, ladder = sys.argv[1:]
with LocalExecutor(workers=2) as ex:
    TournamentRunner(open_database(url), ex, data_dir=Path(data_dir), batch_size=2).run(int(ladder))
"""


def check_trajectories(db, ladder: int, data_dir: Path) -> None:
    """Every finished match's trajectory file is there with its sha256; no stray files."""
    with db.session() as session:
        done = {
            m.trajectory_path: m.trajectory_sha256
            for m in session.scalars(
                select(Match).where(Match.tournament_id == ladder, Match.status == "finished")
            )
        }
    for path, sha in done.items():
        assert hashlib.sha256((data_dir / path).read_bytes()).hexdigest() == sha
    folder = data_dir / "trajectories" / f"t{ladder}"
    assert not list(folder.glob("*.tmp"))


@pytest.mark.slow
def test_a_worker_killed_mid_ladder_three_times_loses_and_doubles_nothing(database_url, tmp_path):
    db = open_database(database_url)
    ladder = make_ladder(db, match_steps=STEPS)
    env = {**os.environ, "VSSS_DATA_DIR": str(tmp_path), "VSSS_DATABASE_URL": database_url}
    log = tmp_path / "driver.log"
    for kill in range(3):
        before = counts(db, ladder)["finished"]
        with log.open("ab") as err:
            proc = subprocess.Popen(
                [sys.executable, "-c", DRIVER, database_url, str(tmp_path), str(ladder)],
                env=env, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True,
            )  # fmt: skip
        deadline = time.monotonic() + 180
        while True:  # some matches recorded by this one, others in flight
            assert proc.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, "no progress on the ladder"
            now = counts(db, ladder)
            if now["finished"] >= before + 3 + kill and now["running"]:
                break
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)  # the runner and its worker processes
        proc.wait()
        at_kill = counts(db, ladder)
        assert at_kill["running"] > 0  # claims left by a dead runner
    with LocalExecutor(workers=2) as executor:  # the next worker: what is left, no more
        resumed = TournamentRunner(
            db, executor, data_dir=tmp_path, batch_size=2, ladder_rounds=0
        ).run(ladder)
    assert resumed.status == "pending"
    matches = check_ladder(db, ladder, kpis=True)
    assert {m[5] for m in matches} == {"finished"} and len(matches) >= 2 * 8
    check_trajectories(db, ladder, tmp_path)
    print(f"\nladder SIGKILL: 3 kills, {len(matches)} matches planned, all recorded once")
    db.dispose()


@pytest.mark.slow
def test_the_ladder_on_ray_stopped_and_resumed_loses_and_doubles_nothing(tmp_path):
    pytest.importorskip("ray")
    from league.executors.ray import RayExecutor

    db = open_database(f"sqlite:///{tmp_path / 'league.db'}")
    ladder = make_ladder(db, match_steps=STEPS)
    recorded = []

    def stop_after_six() -> bool:
        return len(recorded) >= 6

    with RayExecutor(num_cpus=2, runtime_env={"env_vars": {"PYTHONPATH": str(HERE)}}) as ex:
        runner = TournamentRunner(
            db, ex, data_dir=tmp_path, batch_size=2, should_stop=stop_after_six,
            progress=recorded.append,
        )  # fmt: skip
        assert runner.run(ladder).status == "pending"
        stopped = counts(db, ladder)
        assert stopped["running"] == 0 and stopped["pending"] > 0
        leave_dead_claims(db, ladder)
        resumed = TournamentRunner(db, ex, data_dir=tmp_path, batch_size=2, ladder_rounds=1)
        assert resumed.run(ladder).status == "pending"
    matches = check_ladder(db, ladder, kpis=True)
    assert {m[5] for m in matches} == {"finished"} and len(matches) > stopped["finished"]
    check_trajectories(db, ladder, tmp_path)
    db.dispose()
