"""The standing ladder in the league: one per mode and variation, its roster, pairs chosen by
`analytics.ladder` (placement first, the opted-out and retired left out, the same seed and
results the same pairs), played in the gaps between users' tournaments, waiting without
spinning when it lacks players, and its board's history kept as rating snapshots."""

from __future__ import annotations

import threading
import time

import pytest
from ladder_support import (
    InlineExecutor,
    agent_ids,
    check_ladder,
    ladder_matches,
    make_ladder,
    pairs_of,
    set_on_ladder,
)
from sqlalchemy import func, select

from league import quotas, tournaments
from league.boards import refit, refresh_boards
from league.daemon import TournamentDaemon, runnable_tournaments
from league.db import open_database
from league.ladder import (
    BENCH_FAILURES,
    PLACEMENT_PAIRS,
    benched,
    ensure_ladder,
    extend,
    find_ladder,
    ladder_board_rows,
    placement,
    rating_history,
    roster,
)
from league.models import Agent, Match, RatingSnapshot, Tournament, User, utcnow
from league.registration import register_bundle, resolve_participants
from league.runner import TournamentRunner
from league.schedule import ScheduleError, TournamentConfig, plan
from league.settings import Settings
from league.store import create_tournament
from league.users import create_user

BUILTINS = ["still", "random", "scripted", "chase"]


@pytest.fixture
def db(tmp_path):
    database = open_database(f"sqlite:///{tmp_path / 'league.db'}")
    yield database
    database.dispose()


@pytest.fixture
def any_db(database_url):
    database = open_database(database_url)
    yield database
    database.dispose()


def play(db, ladder_id, tmp_path, *, rounds: int, workers: int = 1, **kw) -> InlineExecutor:
    """`rounds` plannings of the ladder, played in this process; returns the executor."""
    executor = InlineExecutor(workers, **kw)
    runner = TournamentRunner(db, executor, data_dir=tmp_path, batch_size=2, ladder_rounds=rounds)
    assert runner.run(ladder_id).status == "pending"  # parked, never finished
    return executor


# --- the ladder's config and row -------------------------------------------------------------


def test_a_ladder_config_has_a_dynamic_roster_and_plans_nothing_up_front():
    config = TournamentConfig(format="ladder", agents=(), matches_per_pair=0)
    assert config.planned_total() == 0 and plan(config) == [] and config.pairings() == []
    assert TournamentConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ScheduleError, match="needs at least 2 agents"):
        TournamentConfig(format="round-robin", agents=(1,))
    with pytest.raises(ScheduleError, match="matches_per_pair"):
        TournamentConfig(format="gauntlet", agents=(1, 2), matches_per_pair=0)


def test_there_is_one_ladder_per_mode_and_variation(any_db):
    with any_db.session() as session:
        assert find_ladder(session) is None
        first = ensure_ladder(session)
        assert (first.format, first.ladder_key, first.status) == ("ladder", "match/standard",
                                                                  "pending")  # fmt: skip
        assert first.created_by is None and first.planned == 0
        assert ensure_ladder(session).id == first.id == find_ladder(session).id
        noisy = ensure_ladder(session, variation="noisy")
        official = ensure_ladder(session, mode="official")
        assert len({first.id, noisy.id, official.id}) == 3
        assert find_ladder(session, mode="../..", variation="x" * 500) is None
        with pytest.raises(ScheduleError, match="unknown variation"):
            ensure_ladder(session, variation="wild")


def test_ladders_made_at_once_by_several_processes_are_one(any_db):
    barrier, ids = threading.Barrier(4), []

    def make() -> None:
        barrier.wait()
        with any_db.session() as session:
            ids.append(ensure_ladder(session).id)

    threads = [threading.Thread(target=make) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    with any_db.session() as session:
        ladders = session.scalars(select(Tournament.id).where(Tournament.format == "ladder"))
        assert len(set(ids)) == 1 and list(ladders) == ids[:1]


def test_users_schedule_tournaments_not_ladders(db):
    with pytest.raises(tournaments.InvalidRequest, match="standing competition"):
        tournaments.schedule(db, ["random", "still"], format="ladder")
    with db.session() as session, pytest.raises(ValueError, match="ensure_ladder"):
        create_tournament(session, TournamentConfig(format="ladder", agents=()))


# --- the roster ------------------------------------------------------------------------------


def test_the_roster_is_every_agent_not_retired_and_not_kept_off(db):
    with db.session() as session:
        ladder = ensure_ladder(session)
        assert [a.label for a in roster(session, ladder)] == BUILTINS  # built-ins join
        off = register_bundle(session, "agents/bundles/scripted-v1", ladder=False)
        on = register_bundle(session, "agents/bundles/matd3-v3")
        assert (off.ladder, on.ladder) == (False, True)
        # the same bundle again is the same agent, its setting kept
        assert register_bundle(session, "agents/bundles/scripted-v1").ladder is False
        session.scalars(select(Agent).where(Agent.name == "still")).one().retired_at = utcnow()
        session.flush()
        assert [a.label for a in roster(session, ladder)] == ["random", "scripted", "chase",
                                                              on.label]  # fmt: skip


# --- scheduling ------------------------------------------------------------------------------


def test_pairs_are_colour_swapped_on_seeds_of_the_ladder_and_new_agents_enter(db, tmp_path):
    ladder = make_ladder(db, seed=7)
    play(db, ladder, tmp_path, rounds=3, workers=2)  # 2 batches per worker: 4 pairs a round
    matches = check_ladder(db, ladder)
    assert len(matches) == 3 * 4 * 2 and {m[5] for m in matches} == {"finished"}
    with db.session() as session:
        entries = session.get(Tournament, ladder).entries
        assert sorted(e.agent.label for e in entries) == sorted(BUILTINS)
        assert sorted(e.seat for e in entries) == [0, 1, 2, 3]
    # within a round of disjoint pairs (two here) no agent plays twice
    for round_start in range(0, 12, 2):
        a, b = pairs_of(matches)[round_start : round_start + 2]
        assert not set(a) & set(b)


def test_a_new_agent_plays_its_placement_pairs_first(db, tmp_path):
    ladder = make_ladder(db)
    set_on_ladder(db, ["chase"], False)
    play(db, ladder, tmp_path, rounds=4)  # still, random and scripted, 2 pairs a round
    before = len(pairs_of(ladder_matches(db, ladder)))
    with db.session() as session:
        chase = session.scalars(select(Agent).where(Agent.name == "chase")).one()
        assert placement(session, session.get(Tournament, ladder), chase.id) == {
            "pairs_played": 0, "placement_pairs": PLACEMENT_PAIRS, "placed": False
        }  # fmt: skip
    set_on_ladder(db, ["chase"], True)  # it joins
    play(db, ladder, tmp_path, rounds=4)
    after = pairs_of(check_ladder(db, ladder))[before:]
    # each round's first pair is chase's until it has played its placement pairs
    assert ["chase" in after[k] for k in (0, 2, 4)] == [True] * PLACEMENT_PAIRS
    assert sum("chase" in p for p in after[:6]) == PLACEMENT_PAIRS
    with db.session() as session:
        ladder_row = session.get(Tournament, ladder)
        assert placement(session, ladder_row, chase.id)["placed"] is True


def test_opted_out_agents_are_never_scheduled_and_a_retired_one_leaves(db, tmp_path):
    ladder = make_ladder(db)
    set_on_ladder(db, ["still"], False)
    play(db, ladder, tmp_path, rounds=3)
    played = ladder_matches(db, ladder)
    assert played and not any("still" in (m[2], m[3]) for m in played)
    with db.session() as session:
        session.scalars(select(Agent).where(Agent.name == "random")).one().retired_at = utcnow()
    play(db, ladder, tmp_path, rounds=2)
    later = ladder_matches(db, ladder)[len(played) :]
    assert later and all({m[2], m[3]} == {"scripted", "chase"} for m in later)
    with db.session() as session:  # its games stay
        random_id = agent_ids(db)["random"]
        kept = session.scalar(
            select(func.count())
            .select_from(Match)
            .where(Match.tournament_id == ladder, Match.blue_id == random_id)
        )
    assert kept == sum(m[2] == "random" for m in played) > 0


def test_the_same_seed_and_results_plan_the_same_ladder(tmp_path):
    def ladder_of(folder, seed):
        database = open_database(f"sqlite:///{folder / 'league.db'}")
        try:
            ladder = make_ladder(database, seed=seed)
            play(database, ladder, folder, rounds=4, workers=2)
            return check_ladder(database, ladder)
        finally:
            database.dispose()

    folders = [tmp_path / name for name in ("a", "b", "c")]
    for folder in folders:
        folder.mkdir()
    first, again, other = (ladder_of(f, s) for f, s in zip(folders, (5, 5, 6), strict=True))
    assert first == again and len(first) == 4 * 4 * 2
    assert [m[4] for m in other] != [m[4] for m in first]  # other openings, other results


def test_planners_at_once_keep_pairs_unique_and_consecutive(any_db):
    ladder = make_ladder(any_db)
    barrier, planned = threading.Barrier(3), []

    def plan_some() -> None:
        barrier.wait()
        with any_db.session() as session:
            planned.append(extend(session, ladder, pairs=3))

    threads = [threading.Thread(target=plan_some) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert planned == [3, 3, 3]
    assert len(check_ladder(any_db, ladder)) == 18


def test_a_broken_agent_sits_out_after_a_few_failed_matches(db, tmp_path):
    ladder = make_ladder(db)
    executor = play(db, ladder, tmp_path, rounds=8, failing=["chase"])
    matches = check_ladder(db, ladder)
    failed = [m for m in matches if m[5] == "failed"]
    # its placement pairs fail against two opponents, then it waits out the bench
    assert len(failed) == BENCH_FAILURES and all("chase" in (m[2], m[3]) for m in failed)
    assert len(matches) == 8 * 2 * 2 and executor.claims
    with db.session() as session:
        ladder_row = session.get(Tournament, ladder)
        assert benched(session, ladder_row) == {agent_ids(db)["chase"]}
        # once the bench is over it is tried again
        later = utcnow().replace(year=utcnow().year + 1)
        assert benched(session, ladder_row, now=later) == set()


def test_a_ladder_with_fewer_than_two_players_waits_without_spinning(db, tmp_path, monkeypatch):
    ladder = make_ladder(db)
    set_on_ladder(db, ["random", "scripted", "chase"], False)
    assert play(db, ladder, tmp_path, rounds=5).claims == []  # nothing to plan: parked
    with db.session() as session:
        assert session.get(Tournament, ladder).status == "pending"
        assert runnable_tournaments(session) == []
    shares = []
    original = TournamentRunner.share
    monkeypatch.setattr(
        TournamentRunner, "share", lambda self, *a: shares.append(1) or original(self, *a)
    )
    daemon = TournamentDaemon(
        db, data_dir=tmp_path, executor=InlineExecutor(), poll_s=0.02, boards=False
    )
    worker = threading.Thread(target=daemon.run)
    worker.start()
    time.sleep(0.5)  # 25 polls
    daemon.stop()
    worker.join(timeout=10)
    assert shares == [] and not worker.is_alive()
    set_on_ladder(db, ["random"], True)  # a second player: it is taken on again
    with db.session() as session:
        assert runnable_tournaments(session) == [ladder]
        assert runnable_tournaments(session, ladders=False) == []


# --- the worker --------------------------------------------------------------------------------


def test_the_worker_makes_the_default_ladder_and_plays_it_in_the_gaps(db, tmp_path):
    with db.session() as session:
        agents = resolve_participants(session, ["random", "still"])
        config = TournamentConfig(
            format="round-robin", agents=tuple(a.id for a in agents), matches_per_pair=4,
            match_steps=20,
        )  # fmt: skip
        tournament = create_tournament(session, config, created_by="alice").id
    executor = InlineExecutor()
    daemon = TournamentDaemon(db, data_dir=tmp_path, executor=executor, batch_size=2, boards=False)
    results = daemon.run(once=True)
    with db.session() as session:
        ladder = find_ladder(session)
        tid_of = dict(session.execute(select(Match.id, Match.tournament_id)).all())
    assert ladder is not None
    assert [(r.tournament_id, r.status) for r in results] == [
        (tournament, "finished"), (ladder.id, "pending")
    ]  # fmt: skip
    claimed = [tid_of[jobs[0].match_id] for jobs in executor.claims]
    # the user's tournament first, then one planning of the ladder (2 pairs for 1 worker)
    assert claimed == [tournament, tournament, ladder.id, ladder.id]
    check_ladder(db, ladder.id)


def test_a_tournament_that_comes_in_mid_ladder_gets_the_next_batch(db, tmp_path):
    ladder = make_ladder(db)
    with db.session() as session:
        ids = tuple(a.id for a in resolve_participants(session, ["random", "still"]))
    daemon: TournamentDaemon | None = None
    arrived: list[int] = []

    def on_claim(n: int) -> None:
        if n == 3:  # the ladder is playing: a user schedules a tournament
            with db.session() as session:
                config = TournamentConfig(format="round-robin", agents=ids, matches_per_pair=2)
                arrived.append(create_tournament(session, config, created_by="bob").id)
        if n == 8:
            daemon.stop()

    executor = InlineExecutor(on_claim=on_claim)
    daemon = TournamentDaemon(
        db, data_dir=tmp_path, executor=executor, batch_size=2, boards=False, poll_s=0.05
    )
    daemon.run()
    with db.session() as session:
        tid_of = dict(session.execute(select(Match.id, Match.tournament_id)).all())
        assert session.get(Tournament, ladder).status == "pending"  # back for the next worker
    claimed = [tid_of[jobs[0].match_id] for jobs in executor.claims]
    assert claimed[:3] == [ladder] * 3 and claimed[3] == arrived[0]
    assert claimed[4:] == [ladder] * 4
    check_ladder(db, ladder)


def test_the_worker_without_the_ladder_makes_and_plays_none(db, tmp_path):
    ladder = make_ladder(db, variation="noisy")
    results = TournamentDaemon(
        db, data_dir=tmp_path, executor=InlineExecutor(), ladder=False, boards=False
    ).run(once=True)
    with db.session() as session:
        assert results == [] and find_ladder(session) is None
        assert session.get(Tournament, ladder).planned == 0


def test_a_cancelled_ladder_stops_for_good(db, tmp_path):
    ladder = make_ladder(db)
    play(db, ladder, tmp_path, rounds=1)
    with db.session() as session:
        bob, _ = create_user(session, "bob")
    with pytest.raises(tournaments.NotAllowed):
        tournaments.cancel(db, ladder, user=bob)
    assert tournaments.cancel(db, ladder, user=None) == "cancelled"
    runner = TournamentRunner(db, InlineExecutor(), data_dir=tmp_path, ladder_rounds=3)
    assert runner.run(ladder).status == "cancelled"
    with db.session() as session:
        assert runnable_tournaments(session) == []
        assert ensure_ladder(session).id == ladder  # not made again
        assert extend(session, ladder, pairs=2) == 0
    assert len(check_ladder(db, ladder)) == 4


def test_the_ladder_counts_against_no_ones_quota(db):
    settings = Settings(quota_pending_tournaments=1)
    with db.session() as session:
        ladder = ensure_ladder(session)
        alice, _ = create_user(session, "alice")
        ladder.created_by = alice.name  # even were it attributed to someone
        ids = tuple(a.id for a in resolve_participants(session, ["random", "still"]))
        config = TournamentConfig(format="round-robin", agents=ids, matches_per_pair=2)
        quotas.check_schedule_quota(session, session.get(User, alice.id), config, settings)


# --- what users see ------------------------------------------------------------------------------


def test_the_board_keeper_keeps_the_ladders_rating_history(db, tmp_path):
    ladder = make_ladder(db)
    play(db, ladder, tmp_path, rounds=2)
    refit(db, ladder, intervals="analytic")  # the analytic boards between leave no history
    with db.session() as session:
        assert session.scalar(select(func.count()).select_from(RatingSnapshot)) == 0
    refresh_boards(db)  # the bootstrap, of the league's board and the ladder's
    refit(db, ladder)  # the same matches again: no second set
    play(db, ladder, tmp_path, rounds=1)
    refit(db, ladder)
    scripted = agent_ids(db)["scripted"]
    with db.session() as session:
        ladder_row = session.get(Tournament, ladder)
        history = rating_history(session, scripted, ladder=ladder_row)
        sets = session.scalars(
            select(RatingSnapshot.matches_seen).where(RatingSnapshot.tournament_id == ladder)
        ).all()
        rows = ladder_board_rows(session, ladder_row)
        assert rating_history(session, agent_ids(db)["still"] + 1000, ladder=ladder_row) == []
    assert sorted(set(sets)) == [8, 12] and len(sets) == 8  # 4 agents, twice
    assert [h["matches_seen"] for h in history] == [8, 12]
    assert history[0]["at"] <= history[1]["at"] and history[1]["at"].endswith("+00:00")
    for h in history:
        assert h["low"] < h["rating"] < h["high"] and h["games"] > 0
    assert sorted(r["label"] for r in rows) == sorted(BUILTINS)
    top = rows[0]
    assert set(top) == {"agent_id", "label", "rating", "low", "high", "games", "last_game_at"}
    assert top["rating"] == max(r["rating"] for r in rows)
    assert sum(r["games"] for r in rows) == 2 * 12 and top["last_game_at"].endswith("+00:00")
    assert history[-1]["rating"] == next(r for r in rows if r["agent_id"] == scripted)["rating"]
