"""The worker shares its capacity between users, round-robin by batch: one user's 20,000
matches do not hold back another user's 4-match tournament by more than one batch, whether
both wait from the start or the small one comes in mid-run. Measured in claims, not seconds."""

from __future__ import annotations

import threading
import time
from collections import deque

import pytest
from executor_work import echo
from sqlalchemy import func, select

from league import quotas
from league.daemon import TournamentDaemon
from league.db import open_database
from league.executors import LocalExecutor
from league.models import Match, Tournament
from league.settings import Settings
from league.tournaments import schedule
from league.users import create_user

# the test raises the quotas: 20,000 matches in one request is over the default
ROOMY = Settings(quota_matches_per_request=20_000)


@pytest.fixture
def db(tmp_path):
    database = open_database(f"sqlite:///{tmp_path / 'league.db'}")
    yield database
    database.dispose()


@pytest.fixture
def users(db):
    with db.session() as session:
        return {n: create_user(session, n)[0] for n in ("alice", "bob", "carol")}


class ClaimLog:
    """An executor that plays batches in this process (`echo` outcomes), `workers` of them in
    flight, and logs each batch it takes in the order claimed; `on_claim(n)` runs after the
    n-th claim, and `done()` (asked after each batch) stops the daemon."""

    def __init__(self, workers: int, *, on_claim=None) -> None:
        self.workers = workers
        self.claims: list[list[int]] = []
        self.on_claim = on_claim or (lambda n: None)

    def run(self, batches):
        source, in_flight, exhausted = iter(batches), deque(), False
        while True:
            while not exhausted and len(in_flight) < self.workers:
                try:
                    jobs = next(source)
                except StopIteration:
                    exhausted = True
                    break
                if not jobs:  # nothing to claim now: ask again after the next batch
                    break
                self.claims.append([j.match_id for j in jobs])
                in_flight.append(jobs)
                self.on_claim(len(self.claims))
            if not in_flight:
                return
            yield echo(in_flight.popleft())

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        pass


def ask(db, user, refs, **settings) -> int:
    settings.setdefault("match_steps", 100)
    return schedule(
        db, list(refs), allow_paths=False, created_by=user.name,
        quota=quotas.schedule_check(user, ROOMY), **settings,
    ).tournament_id  # fmt: skip


def claimed_by_tournament(db, log: ClaimLog) -> list[int]:
    """The tournament of each claimed batch, in claim order."""
    with db.session() as session:
        of = dict(session.execute(select(Match.id, Match.tournament_id)).all())
    tids = [{of[m] for m in batch} for batch in log.claims]
    assert all(len(t) == 1 for t in tids)  # a batch is one tournament's
    return [t.pop() for t in tids]


def play_until(db, tmp_path, log: ClaimLog, *done_ids: int, limit_s: float = 120.0) -> None:
    """Run a daemon on `log` until the tournaments `done_ids` are played (or `limit_s`)."""
    daemon = TournamentDaemon(
        db, data_dir=tmp_path, executor=log, batch_size=10, poll_s=0.1, ladder=False
    )

    def played(t: Tournament) -> bool:  # an sprt's planned matches grow round by round
        return t.status == "finished" or (t.format != "sprt" and t.finished == t.planned)

    def watch() -> None:
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            with db.session() as session:
                if all(played(session.get(Tournament, t)) for t in done_ids):
                    break
            time.sleep(0.02)
        daemon.stop()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    daemon.run()
    watcher.join()


def big(db, user) -> int:
    # a gauntlet of 3 agents: 2 pairings x 10,000 = 20,000 matches, 2,000 batches of 10
    return ask(db, user, ["scripted", "random", "still"], format="gauntlet",
               matches_per_pair=10_000)  # fmt: skip


@pytest.mark.slow
def test_a_small_tournament_waiting_behind_20000_matches_is_played_after_one_batch(
    db, users, tmp_path
):
    huge = big(db, users["alice"])  # older: oldest-first would play all of it first
    small = ask(db, users["bob"], ["scripted", "random"], matches_per_pair=4)
    log = ClaimLog(workers=2)
    play_until(db, tmp_path, log, small)
    order = claimed_by_tournament(db, log)
    assert order.index(small) <= 1  # at most one batch of alice's before it
    assert order[:2] == [huge, small]
    with db.session() as session:
        assert session.get(Tournament, small).finished == 4
        # alice's goes back to pending, for the next run: its played matches stay
        assert session.get(Tournament, huge).status == "pending"
        assert session.get(Tournament, huge).finished == 10 * (len(order) - 1)
    print(f"\nclaims before bob's 4-match tournament: {order.index(small)} (of {len(order)})")


@pytest.mark.slow
def test_a_small_tournament_that_arrives_mid_run_gets_the_next_batch(db, users, tmp_path):
    huge = big(db, users["alice"])
    arrived: dict[str, int] = {}

    def on_claim(n: int) -> None:
        if n == 5:  # alice's tournament is well under way: bob asks for 4 matches
            arrived["at"] = n
            arrived["small"] = ask(db, users["bob"], ["scripted", "random"], matches_per_pair=4)

    log = ClaimLog(workers=2, on_claim=on_claim)
    daemon = TournamentDaemon(
        db, data_dir=tmp_path, executor=log, batch_size=10, poll_s=0.1, ladder=False
    )
    deadline = time.monotonic() + 120.0

    def progress(p) -> None:
        bob_played = p.tournament_id == arrived.get("small") and p.finished == 4
        if bob_played or time.monotonic() > deadline:
            daemon.stop()

    daemon.progress = progress
    daemon.run()
    order = claimed_by_tournament(db, log)
    first_small = order.index(arrived["small"])
    waited = order[arrived["at"] : first_small]  # alice's batches claimed after bob asked
    assert set(waited) <= {huge} and len(waited) <= 1
    print(f"\nbatches of alice's claimed after bob asked, before his: {len(waited)}")


def test_users_take_turns_and_a_users_tournaments_share_their_turn(db, users, tmp_path):
    a1 = ask(db, users["alice"], ["scripted", "random"], matches_per_pair=60)
    a2 = ask(db, users["alice"], ["scripted", "still"], matches_per_pair=60)
    b1 = ask(db, users["bob"], ["random", "still"], matches_per_pair=60)
    log = ClaimLog(workers=1)
    play_until(db, tmp_path, log, b1)
    order = claimed_by_tournament(db, log)
    # bob has his turn every other batch; alice's two tournaments alternate in hers
    assert order[:12] == [a1, b1, a2, b1] * 3
    assert order.count(b1) == 6  # bob's 60 matches in 6 batches, with 6 of alice's between


def test_an_sprt_plans_its_rounds_while_another_users_tournament_plays(db, users, tmp_path):
    huge = ask(db, users["alice"], ["scripted", "random"], matches_per_pair=400)
    duel = ask(db, users["bob"], ["random", "still"], format="sprt", max_pairs=25)
    log = ClaimLog(workers=2)
    play_until(db, tmp_path, log, duel)
    order = claimed_by_tournament(db, log)
    with db.session() as session:
        t = session.get(Tournament, duel)
        assert (t.status, t.planned, t.finished) == ("finished", 50, 50)  # up to its cap
        assert t.result["pairs"] == 25
    first, last = order.index(duel), len(order) - 1 - order[::-1].index(duel)
    assert huge in order[first:last]  # alice's batches were played between its rounds


@pytest.mark.slow
def test_an_idle_worker_takes_a_tournament_that_comes_in_while_another_batch_plays(
    db, users, tmp_path
):
    # bob's only batch plays for 5 s on one of two workers; alice asks meanwhile
    slow = ask(db, users["bob"], ["scripted", "random"], matches_per_pair=2, match_steps=5_000)
    asked: dict[str, int] = {}

    def ask_when_bob_plays() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            with db.session() as session:
                if session.scalars(select(Match.id).where(Match.status == "running")).first():
                    break
            time.sleep(0.05)
        asked["id"] = ask(db, users["alice"], ["scripted", "still"], matches_per_pair=2)

    thread = threading.Thread(target=ask_when_bob_plays, daemon=True)
    with LocalExecutor(workers=2, work="test_cancel_in_flight:sleepy") as executor:
        list(executor.run(iter([])))  # the workers started before bob's batch is claimed
        thread.start()
        TournamentDaemon(db, data_dir=tmp_path, executor=executor, ladder=False).run(once=True)
        thread.join()
    with db.session() as session:
        bob_done = session.scalar(select(func.min(Match.finished_at)).where(
            Match.tournament_id == slow))  # fmt: skip
        alice_claimed = session.scalar(select(func.min(Match.claimed_at)).where(
            Match.tournament_id == asked["id"]))  # fmt: skip
        assert session.get(Tournament, asked["id"]).status == "finished"
    assert alice_claimed < bob_done  # not after bob's batch: the idle worker took it
