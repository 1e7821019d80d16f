"""Variation in the league: tournaments play under a profile, repeated matches between
deterministic teams are different games (and counted), pairs share their opening, and every
profile's matches re-simulate exactly."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select

from agents.registry import SHIPPED_DIR
from arena.config import ArenaConfig
from arena.variation import PROFILES
from league import tournaments
from league.db import open_database
from league.leaderboard import distinct_games
from league.models import Match, Tournament
from league.replays import load_stored_match, verify_match
from league.schedule import TournamentConfig

# two deterministic bundles: a scripted team and a trained MLP team
BUNDLES = [str(SHIPPED_DIR / "scripted-v1"), str(SHIPPED_DIR / "maddpg-v3")]


@pytest.fixture
def db(league_env):
    database = open_database(f"sqlite:///{league_env / 'league.db'}")
    yield database
    database.dispose()


def play(db, data_dir, *, variation: str | None, matches: int = 10, steps: int = 150) -> int:
    tid = tournaments.schedule(
        db, BUNDLES, format="gauntlet", matches_per_pair=matches, match_steps=steps,
        seed=4, variation=variation,
    ).tournament_id  # fmt: skip
    ended = tournaments.run(db, tid, data_dir=data_dir, workers=1)
    assert (ended.status, ended.failed) == ("finished", 0)
    return tid


def trajectories(db, tid: int) -> list[str]:
    with db.session() as session:
        query = select(Match.trajectory_sha256).where(Match.tournament_id == tid)
        return list(session.scalars(query))


def test_a_new_match_tournament_plays_the_standard_profile_and_an_old_one_keeps_none():
    config = TournamentConfig(format="round-robin", agents=(1, 2))
    assert config.variation == "standard"
    assert config.arena_config().variation == PROFILES["standard"]
    assert TournamentConfig(format="round-robin", agents=(1, 2), mode="rsoccer").variation == (
        "deterministic"
    )
    stored = config.to_dict()
    del stored["variation"]  # as a tournament created before variation was stored
    assert TournamentConfig.from_dict(stored).arena_config().variation == PROFILES["deterministic"]
    with pytest.raises(ValueError, match="unknown variation profile 'wild'"):
        TournamentConfig(format="round-robin", agents=(1, 2), variation="wild")


@pytest.mark.slow
def test_deterministic_bundles_play_distinct_games_under_standard_and_repeats_are_counted(
    db, league_env
):
    standard = play(db, league_env, variation="standard")
    assert len(set(trajectories(db, standard))) == 10  # every match a game of its own
    fixed = play(db, league_env, variation="deterministic")
    distinct = len(set(trajectories(db, fixed)))
    assert distinct <= 4  # two kickers x two colour orders, however many matches
    with db.session() as session:
        (row,) = distinct_games(session, tournament_id=fixed).to_dict("records")
        assert (row["games"], row["distinct"], row["repeated"]) == (10, distinct, 10 - distinct)
        (row,) = distinct_games(session, tournament_id=standard).to_dict("records")
        assert (row["games"], row["distinct"], row["repeated"]) == (10, 10, 0)


@pytest.mark.slow
@pytest.mark.parametrize("variation", list(PROFILES))
def test_every_profile_re_simulates_and_a_pair_starts_from_one_opening(db, league_env, variation):
    tid = play(db, league_env, variation=variation, matches=2, steps=120)
    with db.session() as session:
        matches = session.scalars(select(Match).where(Match.tournament_id == tid)).all()
        assert ArenaConfig.from_dict(matches[0].arena).variation == PROFILES[variation]
        assert session.get(Tournament, tid).config["variation"] == variation
        ids = [m.id for m in matches]
        (pair,) = {m.pair for m in matches}  # 2 matches: one colour-swapped pair
    first, second = (load_stored_match(db, i, data_dir=league_env) for i in ids)
    assert first.seed == second.seed and first.blue == second.yellow  # colours exchanged
    # the same opening: each colour's robots and the ball start where they did in the other
    np.testing.assert_array_equal(first.trajectory.robots[0], second.trajectory.robots[0])
    np.testing.assert_array_equal(first.trajectory.ball[0], second.trajectory.ball[0])
    for match_id in ids:
        result = verify_match(db, match_id, data_dir=league_env)
        assert result.ok, result.message
