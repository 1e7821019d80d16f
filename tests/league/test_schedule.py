"""Tournament plans: who meets whom, with which colours and seeds."""

from __future__ import annotations

import pytest

from league.schedule import (
    MAX_SEED,
    ScheduleError,
    TournamentConfig,
    derive_seed,
    plan,
    plan_sprt_pairs,
)


def test_a_gauntlet_plays_the_first_agent_against_each_other():
    config = TournamentConfig(format="gauntlet", agents=(7, 8, 9, 10), matches_per_pair=4)
    matches = plan(config)
    assert len(matches) == config.planned_total() == 12
    assert all(7 in (m.blue, m.yellow) for m in matches)
    assert {frozenset((m.blue, m.yellow)) for m in matches} == {
        frozenset((7, other)) for other in (8, 9, 10)
    }
    assert [m.ordinal for m in matches] == list(range(12))


def test_a_round_robin_meets_every_pair_with_both_colours():
    matches = plan(TournamentConfig(format="round-robin", agents=(1, 2, 3, 4), matches_per_pair=2))
    assert len(matches) == 12
    games = {(m.blue, m.yellow) for m in matches}
    assert games == {(a, b) for a in (1, 2, 3, 4) for b in (1, 2, 3, 4) if a != b}


def test_sprt_pairs_are_planned_in_rounds_up_to_the_cap():
    config = TournamentConfig(format="sprt", agents=(1, 2), max_pairs=5)
    assert plan(config) == []
    first = plan_sprt_pairs(config, 0, 3)
    rest = plan_sprt_pairs(config, 3, 10)
    assert [m.pair for m in first + rest] == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]  # capped at 5
    assert [m.ordinal for m in first + rest] == list(range(10))
    assert all(a.seed == b.seed for a, b in zip(first[::2], first[1::2], strict=True))
    with pytest.raises(ScheduleError, match="for sprt"):
        plan_sprt_pairs(TournamentConfig(format="round-robin", agents=(1, 2)), 0, 1)


def test_seeds_depend_on_the_tournament_seed_and_the_key_only():
    assert derive_seed(1, 0, 1, 5) == derive_seed(1, 0, 1, 5)
    assert derive_seed(1, 0, 1, 5) != derive_seed(2, 0, 1, 5) != derive_seed(1, 0, 2, 5)
    assert all(0 <= derive_seed(s, 1, 2) <= MAX_SEED for s in range(50))


def test_the_config_round_trips_through_json_and_refuses_unknown_settings():
    config = TournamentConfig(format="sprt", agents=(1, 2), elo1=10.0, match_steps=100)
    assert TournamentConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ScheduleError, match="unknown tournament settings"):
        TournamentConfig.from_dict({**config.to_dict(), "colour": "red"})
