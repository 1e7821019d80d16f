"""The replay files built on request: one build per replay however many ask at once, a cap
on the directory with least-recently-used eviction, and never a file that is being sent."""

from __future__ import annotations

import os
import threading
import time

import pytest

import arena.replay
from league.batch import play_batch
from league.db import open_database
from league.registration import resolve_participants
from league.replays import ReplayBusy, ReplayCache, ReplayError
from league.schedule import TournamentConfig
from league.settings import get_settings
from league.store import claim_batch, create_tournament, job_for, record_outcome


@pytest.fixture
def recorded(league_env):
    """A database with four finished 60-step matches (ids 1-4) and their data directory."""
    db = open_database(get_settings().database)
    with db.session() as session:
        agents = resolve_participants(session, ["scripted", "random"])
        config = TournamentConfig(
            format="round-robin", agents=(agents[0].id, agents[1].id), matches_per_pair=4,
            match_steps=60,
        )  # fmt: skip
        tid = create_tournament(session, config).id
        jobs = [job_for(m) for m in claim_batch(session, tid, "r", size=4)]
    for outcome in play_batch(jobs):
        assert record_outcome(db, outcome, runner_id="r", data_dir=league_env)
    yield db, league_env
    db.dispose()


@pytest.fixture
def slow_writes(monkeypatch):
    """Every .rrd write takes 0.3 s longer (a long match's build), and is counted."""
    writes: list[str] = []
    original = arena.replay.write_rrd

    def write(path, *args, **kwargs):
        writes.append(os.path.basename(path))
        time.sleep(0.3)
        return original(path, *args, **kwargs)

    monkeypatch.setattr(arena.replay, "write_rrd", write)
    return writes


BIG = 1 << 40


def test_concurrent_first_requests_build_the_replay_once(recorded, slow_writes):
    db, data_dir = recorded
    cache = ReplayCache()
    barrier = threading.Barrier(6)
    contents: list[bytes] = []

    def ask() -> None:
        barrier.wait()
        lease = cache.lease(db, 1, data_dir=data_dir, cap_bytes=BIG)
        contents.append(lease.path.read_bytes())
        lease.release()

    threads = [threading.Thread(target=ask) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert slow_writes == ["m1.rrd"] and cache.builds == 1
    assert len(contents) == 6 and len(set(contents)) == 1 and contents[0][:4] == b"RRF2"
    assert sorted(p.name for p in (data_dir / "replays").iterdir()) == ["m1.rrd"]  # no temp


def test_a_cached_replay_is_not_built_again_until_its_trajectory_changes(recorded):
    db, data_dir = recorded
    cache = ReplayCache()
    cache.lease(db, 2, data_dir=data_dir, cap_bytes=BIG).release()
    cache.lease(db, 2, data_dir=data_dir, cap_bytes=BIG).release()
    assert cache.builds == 1
    trajectory = next((data_dir / "trajectories").rglob("*"))  # any: touch them all
    later = time.time() + 10
    for path in (data_dir / "trajectories").rglob("*"):
        os.utime(path, (later, later))
    assert trajectory.exists()
    cache.lease(db, 2, data_dir=data_dir, cap_bytes=BIG).release()
    assert cache.builds == 2


def test_the_cap_evicts_the_least_recently_used_replays(recorded):
    db, data_dir = recorded
    cache = ReplayCache()
    cache.lease(db, 1, data_dir=data_dir, cap_bytes=BIG).release()
    size = (data_dir / "replays" / "m1.rrd").stat().st_size
    cap = int(2.5 * size)  # room for two of these 60-step replays
    cache.lease(db, 2, data_dir=data_dir, cap_bytes=cap).release()
    time.sleep(0.01)
    cache.lease(db, 1, data_dir=data_dir, cap_bytes=cap).release()  # m1 used again: m2 is older
    cache.lease(db, 3, data_dir=data_dir, cap_bytes=cap).release()
    names = sorted(p.name for p in (data_dir / "replays").iterdir())
    assert names == ["m1.rrd", "m3.rrd"]
    assert sum(p.stat().st_size for p in (data_dir / "replays").iterdir()) <= cap
    # an evicted replay is simply built again when asked for
    cache.lease(db, 2, data_dir=data_dir, cap_bytes=cap).release()
    assert cache.builds == 4  # m1, m2, m3 and m2 again; m1's second lease was a hit
    assert sorted(p.name for p in (data_dir / "replays").iterdir()) == ["m2.rrd", "m3.rrd"]


def test_a_replay_being_sent_is_never_evicted(recorded):
    db, data_dir = recorded
    cache = ReplayCache()
    sending = cache.lease(db, 1, data_dir=data_dir, cap_bytes=0)
    assert sending.path.exists()  # leased: even a cap of 0 leaves it
    for match_id in (2, 3, 4):
        cache.lease(db, match_id, data_dir=data_dir, cap_bytes=0).release()
        assert sending.path.exists()
    assert sorted(p.name for p in (data_dir / "replays").iterdir()) == ["m1.rrd", "m4.rrd"]
    sending.release()
    sending.release()  # twice is harmless
    assert cache.evict(data_dir / "replays", cap_bytes=0) == [
        data_dir / "replays" / "m1.rrd",
        data_dir / "replays" / "m4.rrd",
    ]


def test_temporary_files_left_by_a_dead_build_are_removed(recorded):
    db, data_dir = recorded
    folder = data_dir / "replays"
    folder.mkdir(parents=True)
    dead, fresh = folder / "m1.rrdabc123.tmp", folder / "m2.rrddef456.tmp"
    dead.write_bytes(b"half a replay")
    fresh.write_bytes(b"a build in progress")
    os.utime(dead, (time.time() - 7200, time.time() - 7200))
    ReplayCache().lease(db, 3, data_dir=data_dir, cap_bytes=BIG).release()
    assert not dead.exists() and fresh.exists()


def test_a_match_without_a_replay_is_a_replay_error_and_leaks_no_lease(recorded):
    db, data_dir = recorded
    cache = ReplayCache()
    with pytest.raises(ReplayError, match="no match with id 99"):
        cache.lease(db, 99, data_dir=data_dir, cap_bytes=BIG)
    assert cache.leased() == {}
    lease = cache.lease(db, 1, data_dir=data_dir, cap_bytes=BIG)
    assert cache.leased() == {lease.path: 1}
    lease.release()
    assert cache.leased() == {}


def test_builds_past_the_slots_wait_then_give_up(recorded, slow_writes):
    db, data_dir = recorded
    cache = ReplayCache(max_builds=1, wait_s=0.05)
    errors: list[Exception] = []

    def ask(match_id: int) -> None:
        try:
            cache.lease(db, match_id, data_dir=data_dir, cap_bytes=BIG).release()
        except ReplayBusy as err:
            errors.append(err)

    first = threading.Thread(target=ask, args=(1,))
    first.start()
    while not slow_writes:
        time.sleep(0.01)
    ask(2)  # the one slot is taken for 0.3 s
    first.join()
    assert len(errors) == 1 and "try again" in str(errors[0])
    assert slow_writes == ["m1.rrd"]
    ask(2)  # the slot is free again
    assert slow_writes == ["m1.rrd", "m2.rrd"] and len(errors) == 1
