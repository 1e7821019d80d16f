"""Repeated games count once: the intervals of a pairing that replayed its games are as wide
as its distinct games justify, and never narrower."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analytics.kpis import bootstrap_mean
from analytics.matchups import matchup_table
from analytics.ratings import davidson_ratings, wdl_table
from analytics.repeats import (
    clustered_bootstrap_mean,
    distinct_by_pairing,
    distinct_count,
    distinct_share,
    resampling_units,
)
from analytics.stats import wilson_interval


def games(results: list[tuple[str, str, int, int, str]], *, pairs: bool = True) -> pd.DataFrame:
    """A games frame from (blue, yellow, goals_blue, goals_yellow, game id) rows; consecutive
    rows are colour-swapped pairs when `pairs`."""
    rows = []
    for k, (blue, yellow, gb, gy, game) in enumerate(results):
        points = 1.0 if gb > gy else 0.0 if gb < gy else 0.5
        pair = k // 2 if pairs else None
        rows.append({"blue": blue, "yellow": yellow, "goals_blue": gb, "goals_yellow": gy,
                     "points_blue": points, "pair": pair, "game": game})  # fmt: skip
    return pd.DataFrame(rows)


# four distinct games (a colour-swapped pair, two ways), each replayed five times
FOUR = [
    ("a", "b", 2, 0, "g1"),
    ("b", "a", 1, 1, "g2"),
    ("a", "b", 1, 0, "g3"),
    ("b", "a", 0, 1, "g4"),
]
REPEATED = games(FOUR * 5)
DISTINCT = games(FOUR)


def test_distinct_games_are_counted_per_pairing():
    table = distinct_by_pairing(pd.concat([REPEATED, games([("a", "c", 1, 0, "x")])]))
    assert table.to_dict("records") == [
        {"agent_a": "a", "agent_b": "b", "games": 20, "distinct": 4, "repeated": 16},
        {"agent_a": "a", "agent_b": "c", "games": 1, "distinct": 1, "repeated": 0},
    ]
    assert distinct_count(REPEATED) == 4
    assert distinct_count(REPEATED.drop(columns="game")) == 20  # no ids: every row its own


def test_identical_pairs_are_one_bootstrap_unit():
    units = resampling_units(REPEATED)
    assert len(set(units)) == 2  # two distinct pairs
    assert len(set(resampling_units(REPEATED.drop(columns="game")))) == 10  # one per pair


def test_the_win_interval_of_repeats_is_that_of_the_distinct_games():
    repeated, distinct = wdl_table(REPEATED), wdl_table(DISTINCT)
    assert repeated.loc["a", "games"] == 20 and repeated.loc["a", "wins"] == 15
    for col in ("win_rate", "win_low", "win_high"):
        assert repeated.loc["a", col] == pytest.approx(distinct.loc["a", col])
    naive = wilson_interval(15, 20)  # what counting every row would claim
    assert repeated.loc["a", "win_high"] - repeated.loc["a", "win_low"] > naive[1] - naive[0]


def test_the_matchup_intervals_count_distinct_games():
    repeated = matchup_table(REPEATED, "a").iloc[0]
    distinct = matchup_table(DISTINCT, "a").iloc[0]
    assert (repeated["games"], repeated["wins"]) == (20, 15)
    assert repeated["win_low"] == pytest.approx(distinct["win_low"])
    assert repeated["goal_diff"] == pytest.approx(distinct["goal_diff"])  # 4/4 = 20/20 per game
    width = repeated["goal_diff_high"] - repeated["goal_diff_low"]
    naive = bootstrap_mean(np.array([2, -0, 1, 1] * 5, dtype=float), rng=np.random.default_rng(0))
    assert width > naive[2] - naive[1]


def test_the_elo_interval_of_repeats_is_not_narrower_than_the_distinct_games_justify():
    repeated = davidson_ratings(REPEATED, n_boot=300)
    distinct = davidson_ratings(DISTINCT, n_boot=300)
    naive = davidson_ratings(REPEATED.drop(columns="game"), n_boot=300)
    width = (repeated["elo_high"] - repeated["elo_low"])["a"]
    assert width >= 0.8 * (distinct["elo_high"] - distinct["elo_low"])["a"]
    assert width > (naive["elo_high"] - naive["elo_low"])["a"]


def test_the_clustered_bootstrap_draws_units_whole():
    values = np.array([1.0, 1.0, 1.0, 5.0])
    mean, low, high = clustered_bootstrap_mean(
        values, np.array([0, 0, 0, 1]), rng=np.random.default_rng(1), n_boot=2000
    )
    assert mean == 2.0 and low == 1.0 and high == 5.0  # a replicate is all of one, or a mix
    same = clustered_bootstrap_mean(values, np.arange(4), rng=np.random.default_rng(1))
    plain = bootstrap_mean(values, rng=np.random.default_rng(1))
    assert same == pytest.approx(plain)  # units of one: the ordinary bootstrap
    assert clustered_bootstrap_mean(values, np.zeros(4), rng=np.random.default_rng(1)) == (
        2.0, 2.0, 2.0
    )  # fmt: skip
    with pytest.raises(ValueError, match="one length"):
        clustered_bootstrap_mean(values, np.zeros(3), rng=np.random.default_rng(1))


def test_a_share_over_distinct_games():
    assert distinct_share(15, 20, 4) == (3.0, 4)
    assert distinct_share(15, 20, 20) == (15, 20)


def test_the_nested_interval_carries_the_spread_between_seeds():
    from analytics.repeats import clustered_bootstrap_mean, nested_bootstrap_mean

    rng = np.random.default_rng(0)
    # three seeds whose games differ by seed: -1, 0 and +1 on average, 20 pairs each
    seeds = np.repeat(np.arange(3), 40)
    pairs = np.repeat(np.arange(60), 2)
    values = seeds - 1.0 + rng.normal(0.0, 0.3, size=120)
    mean, lo, hi = nested_bootstrap_mean(values, seeds, pairs, rng=np.random.default_rng(1))
    _, flat_lo, flat_hi = clustered_bootstrap_mean(values, pairs, rng=np.random.default_rng(1))
    assert mean == pytest.approx(values.mean())
    # the games alone look precise; drawing the seeds too makes room for any one of them
    assert hi - lo > 3 * (flat_hi - flat_lo) and lo < -0.3 and hi > 0.3
    # one seed: the same draws as resampling its pairs
    one = nested_bootstrap_mean(values[:40], seeds[:40], pairs[:40], rng=np.random.default_rng(2))
    assert one[1] < one[0] < one[2] and one[2] - one[1] < 0.5
    # the inner ids need not be unique across seeds: (seed, unit) is the unit
    again = nested_bootstrap_mean(values, seeds, pairs % 20, rng=np.random.default_rng(1))
    assert again == (mean, lo, hi)
    with pytest.raises(ValueError, match="one length"):
        nested_bootstrap_mean(values, seeds[:-1], pairs, rng=rng)
    assert np.isnan(nested_bootstrap_mean([], [], [], rng=rng)[0])
