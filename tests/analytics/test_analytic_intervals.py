"""The analytic intervals: the Davidson sandwich standard errors and the normal KPI interval
stand in for the bootstraps between two refits, so they must agree with them."""

from __future__ import annotations

import itertools
import math
from statistics import NormalDist

import numpy as np
import pandas as pd
import pytest

from analytics.kpis import agent_kpi_summary, normal_mean
from analytics.ratings import ELO_PER_NAT, davidson_analytic, davidson_ratings

TRUE_ELO = {"a": 150.0, "b": 90.0, "c": 30.0, "d": -30.0, "e": -90.0, "f": -150.0}
NU = 0.5


def league(
    elos: dict[str, float], *, pairs_per_pairing: int, rng: np.random.Generator
) -> pd.DataFrame:
    """Games drawn from the Davidson model: for every two agents, `pairs_per_pairing`
    colour-swapped pairs (one `pair` id per pair), each game with a content id `game`."""
    pairings = [p for p in itertools.combinations(elos, 2) for _ in range(pairs_per_pairing)]
    blue = np.array([x for a, b in pairings for x in (a, b)])
    yellow = np.array([x for a, b in pairings for x in (b, a)])
    rating = np.vectorize(elos.__getitem__)
    half = (rating(blue) - rating(yellow)) / (2 * ELO_PER_NAT)
    ga, gb = np.exp(half), np.exp(-half)
    total = ga + gb + NU
    u = rng.random(len(blue))
    points = np.where(u < ga / total, 1.0, np.where(u < (ga + NU) / total, 0.5, 0.0))
    return pd.DataFrame(
        {
            "blue": blue,
            "yellow": yellow,
            "goals_blue": (points == 1.0).astype(int),
            "goals_yellow": (points == 0.0).astype(int),
            "points_blue": points,
            "pair": np.arange(len(blue)) // 2,
            "game": [f"g{k}" for k in range(len(blue))],
        }
    )


def copies(games: pd.DataFrame, n: int, *, identical: bool) -> pd.DataFrame:
    """`n` copies of every pair: new pair ids, and the same content ids when `identical`
    (deterministic teams replaying their games) or new ones (n times the evidence)."""
    frames = []
    for k in range(n):
        copy = games.assign(pair=games["pair"] + k * (games["pair"].max() + 1))
        if not identical:
            copy["game"] = copy["game"] + f"/{k}"
        frames.append(copy)
    return pd.concat(frames, ignore_index=True)


def widths(table: pd.DataFrame) -> pd.Series:
    return table["elo_high"] - table["elo_low"]


# --- Davidson ------------------------------------------------------------------------------
@pytest.mark.parametrize("prior_games", [1.0, 0.0])
def test_the_analytic_table_has_the_bootstrap_tables_estimates_and_layout(prior_games):
    games = league(TRUE_ELO, pairs_per_pairing=8, rng=np.random.default_rng(3))
    analytic = davidson_analytic(games, prior_games=prior_games)
    boot = davidson_ratings(games, n_boot=20, prior_games=prior_games)
    pd.testing.assert_series_equal(analytic["elo"], boot["elo"], check_exact=True)
    pd.testing.assert_series_equal(analytic["games"], boot["games"], check_exact=True)
    assert list(analytic.columns) == ["elo", "elo_low", "elo_high", "games"]
    assert list(analytic.dtypes) == list(boot.dtypes)
    assert analytic.index.name == "agent"
    assert list(analytic.index) == list(boot.index)  # the same order: by elo, descending
    assert (analytic["elo_low"] < analytic["elo"]).all()
    assert (analytic["elo"] < analytic["elo_high"]).all()
    # symmetric about the estimate, at the confidence asked for
    narrow = davidson_analytic(games, prior_games=prior_games, confidence=0.5)
    ratio = widths(narrow) / widths(analytic)
    z = NormalDist().inv_cdf
    assert ratio.to_numpy() == pytest.approx(z(0.75) / z(0.975), rel=1e-12)
    assert (analytic["elo_high"] - analytic["elo"]).to_numpy() == pytest.approx(
        (analytic["elo"] - analytic["elo_low"]).to_numpy()
    )


def test_the_analytic_widths_are_those_of_the_bootstrap():
    games = league(TRUE_ELO, pairs_per_pairing=20, rng=np.random.default_rng(11))
    assert len(games) == 600
    ratio = widths(davidson_analytic(games)) / widths(davidson_ratings(games, n_boot=400))
    assert ratio.between(0.75, 1.25).all(), ratio.to_dict()


def test_the_analytic_interval_covers_the_true_rating_95_percent_of_the_time():
    true = {"a": 150.0, "b": 50.0, "c": -50.0, "d": -150.0}  # centred, as the ratings are
    rng = np.random.default_rng(7)
    covered = pd.Series(0, index=list(true))
    leagues = 200
    for _ in range(leagues):
        table = davidson_analytic(league(true, pairs_per_pairing=10, rng=rng))
        truth = pd.Series(true)[table.index]
        covered[table.index] += (table["elo_low"] <= truth) & (truth <= table["elo_high"])
    share = covered / leagues
    assert share.between(0.88, 0.99).all(), share.to_dict()


def test_identical_repeats_add_no_evidence_and_distinct_copies_do():
    games = league(TRUE_ELO, pairs_per_pairing=10, rng=np.random.default_rng(5))
    once = widths(davidson_analytic(games))
    repeated = copies(games, 10, identical=True)
    again = widths(davidson_analytic(repeated))
    assert (again / once).between(0.95, 1.05).all(), (again / once).to_dict()
    # the bootstrap, which resamples the identical pairs as one unit, agrees
    boot = widths(davidson_ratings(repeated, n_boot=200))
    assert (again / boot).between(0.75, 1.25).all(), (again / boot).to_dict()
    # ten times the distinct games: sqrt(10) times narrower
    distinct = widths(davidson_analytic(copies(games, 10, identical=False)))
    shrink = distinct / once * math.sqrt(10)
    assert shrink.between(0.95, 1.05).all(), shrink.to_dict()
    # without content ids every row is its own game, so the repeats look like distinct games
    naive = widths(davidson_analytic(repeated.drop(columns="game")))
    assert (naive / distinct).between(0.95, 1.05).all()


@pytest.mark.parametrize(
    "rows",
    [
        [("A", "B", 1, 0, 0), ("B", "A", 0, 1, 0)],  # one pair, A won both
        [("A", "B", 1, 1, 0), ("B", "A", 0, 0, 0)],  # one pair, both drawn
        [("A", "B", 2, 0, 0), ("B", "A", 2, 0, 0)],  # one pair, a win each
        [("A", "B", 3, 1, None)],  # a lone game
    ],
)
@pytest.mark.parametrize("prior_games", [1.0, 1e-6])
def test_degenerate_leagues_give_finite_or_nan_bounds(rows, prior_games):
    frame = pd.DataFrame(rows, columns=["blue", "yellow", "goals_blue", "goals_yellow", "pair"])
    frame["points_blue"] = (np.sign(frame["goals_blue"] - frame["goals_yellow"]) + 1) / 2
    table = davidson_analytic(frame, prior_games=prior_games)
    assert list(table.columns) == ["elo", "elo_low", "elo_high", "games"]
    assert np.isfinite(table["elo"]).all()
    for bound in ("elo_low", "elo_high"):
        assert (np.isfinite(table[bound]) | table[bound].isna()).all()
    finite = table.dropna()
    assert (finite["elo_low"] <= finite["elo"]).all()
    assert (finite["elo"] <= finite["elo_high"]).all()


def test_the_analytic_table_checks_its_arguments():
    games = league(TRUE_ELO, pairs_per_pairing=1, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="confidence"):
        davidson_analytic(games, confidence=1.0)
    with pytest.raises(ValueError, match="prior_games"):
        davidson_analytic(games, prior_games=-1.0)
    lone = games.iloc[:2].assign(points_blue=[1.0, 0.0], goals_blue=[1, 0], goals_yellow=[0, 1])
    with pytest.raises(ValueError, match="infinite"):  # as fit_davidson: no finite plain MLE
        davidson_analytic(lone, prior_games=0.0)


# --- KPI summary ---------------------------------------------------------------------------
ROWS = pd.DataFrame(
    {
        "agent": ["x", "x", "x", "x", "y", "z"],
        "possession": [0.2, 0.4, 0.6, 0.4, 0.7, np.nan],
        "goals": [1.0, 2.0, 3.0, 4.0, 5.0, 0.0],
    }
)


def test_the_normal_kpi_interval_matches_a_hand_computation():
    # goals of x: mean 2.5, sd (ddof 1) sqrt(5/3) = 1.290994, half 1.959964 * 1.290994 / 2
    assert normal_mean(np.array([1.0, 2.0, 3.0, 4.0])) == pytest.approx(
        (2.5, 2.5 - 1.265151, 2.5 + 1.265151), abs=1e-6
    )
    summary = agent_kpi_summary(ROWS, kpis=["possession", "goals"], method="normal")
    boot = agent_kpi_summary(ROWS, kpis=["possession", "goals"], n_boot=50)
    assert list(summary.columns) == list(boot.columns)
    assert list(summary.index) == ["x", "y", "z"] and summary.index.name == "agent"
    assert list(summary.dtypes) == list(boot.dtypes)
    # possession of x: mean 0.4, sd sqrt(0.08 / 3) = 0.163299, half 0.160030
    x = summary.loc["x"]
    assert (x["possession"], x["possession_low"], x["possession_high"]) == pytest.approx(
        (0.4, 0.4 - 0.160030, 0.4 + 0.160030), abs=1e-6
    )
    assert x["goals_low"] == pytest.approx(2.5 - 1.265151, abs=1e-6)
    assert summary.loc["x", "matches"] == 4


def test_the_normal_kpi_interval_of_one_and_of_no_values():
    summary = agent_kpi_summary(ROWS, kpis=["possession", "goals"], method="normal")
    assert tuple(summary.loc["y", ["possession", "possession_low", "possession_high"]]) == (
        0.7,
        0.7,
        0.7,
    )  # one match: (v, v, v), as the bootstrap gives
    assert summary.loc["z", ["possession", "possession_low", "possession_high"]].isna().all()
    assert tuple(summary.loc["z", ["goals", "goals_low", "goals_high"]]) == (0.0, 0.0, 0.0)
    assert all(math.isnan(v) for v in normal_mean(np.array([])))


def test_an_unknown_summary_method_is_refused():
    with pytest.raises(ValueError, match="method must be one of bootstrap, normal; got 'tee'"):
        agent_kpi_summary(ROWS, kpis=["goals"], method="tee")
