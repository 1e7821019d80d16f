import itertools
import math

import numpy as np
import pandas as pd
import pytest

from analytics.ratings import (
    ELO_PER_NAT,
    DavidsonFit,
    davidson_ratings,
    fit_davidson,
    head_to_head,
    openskill_ratings,
    wdl_table,
    wilson_interval,
)


def _games(rows: list[tuple], *, pairs: list | None = None) -> pd.DataFrame:
    """Games from (blue, yellow, goals_blue, goals_yellow); points follow the goals."""
    frame = pd.DataFrame(rows, columns=["blue", "yellow", "goals_blue", "goals_yellow"])
    diff = np.sign(frame["goals_blue"] - frame["goals_yellow"])
    frame["points_blue"] = (diff + 1) / 2
    if pairs is not None:
        frame["pair"] = pairs
    return frame


def _sample_davidson(
    elos: dict[str, float], nu: float, per_pairing: int, rng: np.random.Generator
) -> pd.DataFrame:
    """Games drawn from the Davidson model, `per_pairing` for each (blue, yellow) ordering."""
    frames = []
    for a, b in itertools.permutations(elos, 2):
        half = (elos[a] - elos[b]) / (2 * ELO_PER_NAT)
        ga, gb = math.exp(half), math.exp(-half)
        total = ga + gb + nu
        u = rng.random(per_pairing)
        points = np.where(u < ga / total, 1.0, np.where(u < (ga + nu) / total, 0.5, 0.0))
        frames.append(
            pd.DataFrame(
                {
                    "blue": a,
                    "yellow": b,
                    "goals_blue": (points == 1.0).astype(int),
                    "goals_yellow": (points == 0.0).astype(int),
                    "points_blue": points,
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


# a small league with cycles and draws, so that the plain MLE (prior_games=0) is finite
CYCLIC = _games(
    [
        ("A", "B", 2, 0),
        ("B", "A", 1, 1),
        ("B", "C", 3, 1),
        ("C", "B", 0, 0),
        ("C", "A", 1, 0),
        ("A", "C", 2, 2),
        ("A", "D", 4, 0),
        ("D", "A", 0, 1),
        ("D", "B", 1, 0),
        ("B", "D", 2, 1),
        ("C", "D", 0, 0),
        ("D", "C", 0, 2),
    ]
)


def test_wilson_interval_matches_hand_computation() -> None:
    # p = 0.8, n = 10, z^2 = 3.8416: centre = (0.8 + 0.19208) / 1.38416 = 0.716738,
    # half = 1.96 * sqrt(0.016 + 0.009604) / 1.38416 = 0.226581
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.490157, abs=1e-6)
    assert high == pytest.approx(0.943319, abs=1e-6)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(0, 5)[0] == 0.0
    assert wilson_interval(5, 5)[1] == 1.0
    narrow = wilson_interval(8, 10, z=1.0)
    assert low < narrow[0] < narrow[1] < high
    with pytest.raises(ValueError, match="successes <= n"):
        wilson_interval(11, 10)


def test_wdl_table_counts_both_colours() -> None:
    games = _games([("A", "B", 2, 0), ("B", "A", 1, 1), ("C", "A", 3, 1)])
    table = wdl_table(games)
    assert list(table.index) == ["A", "B", "C"]
    a = table.loc["A"]
    assert (a["games"], a["wins"], a["draws"], a["losses"]) == (3, 1, 1, 1)
    assert a["points"] == 1.5 and a["score"] == 0.5 and a["win_rate"] == pytest.approx(1 / 3)
    assert (a["goals_for"], a["goals_against"], a["goal_diff"]) == (4, 4, 0)
    assert (a["win_low"], a["win_high"]) == pytest.approx(wilson_interval(1, 3))
    c = table.loc["C"]
    assert (c["games"], c["wins"], c["points"], c["goal_diff"]) == (1, 1, 1.0, 2)


def test_symmetric_record_gives_equal_ratings_and_hand_checked_nu() -> None:
    games = _games([("A", "B", 1, 0), ("B", "A", 1, 0), ("A", "B", 0, 0)])
    plain = fit_davidson(games, prior_games=0)
    # equal strengths: P(draw) = nu / (2 + nu) must match the draw rate 1/3, so nu = 1, and
    # every outcome then has probability 1/3
    assert plain.elo.to_numpy() == pytest.approx([0.0, 0.0], abs=1e-9)
    assert plain.draw_nu == pytest.approx(1.0, abs=1e-9)
    assert plain.log_likelihood == pytest.approx(3 * math.log(1 / 3), abs=1e-9)
    # the prior adds per agent a quarter win, half a draw, a quarter loss: 2 draws in 5 games
    prior = fit_davidson(games, prior_games=1.0)
    assert prior.elo.to_numpy() == pytest.approx([0.0, 0.0], abs=1e-9)
    assert prior.draw_nu == pytest.approx(4 / 3, abs=1e-9)
    assert prior.expected_score("A", "B") == pytest.approx(0.5)


def test_plain_mle_satisfies_the_stationarity_conditions() -> None:
    fit = fit_davidson(CYCLIC, prior_games=0)
    assert fit.elo.mean() == pytest.approx(0.0, abs=1e-9)
    # d ll / d log g_i = 0 means observed points equal expected points for every agent, and
    # d ll / d log nu = 0 means observed draws equal expected draws
    table = wdl_table(CYCLIC)
    expected = dict.fromkeys(fit.elo.index, 0.0)
    expected_draws = 0.0
    for blue, yellow in zip(CYCLIC["blue"], CYCLIC["yellow"], strict=True):
        expected[blue] += fit.expected_score(blue, yellow)
        expected[yellow] += fit.expected_score(yellow, blue)
        expected_draws += fit.probabilities(blue, yellow)[1]
    for agent, points in expected.items():
        assert points == pytest.approx(table.loc[agent, "points"], abs=1e-7)
    assert expected_draws == pytest.approx((CYCLIC["points_blue"] == 0.5).sum(), abs=1e-7)
    # and log_likelihood is the log-probability of the observed outcomes
    outcome = {1.0: 0, 0.5: 1, 0.0: 2}
    ll = sum(
        math.log(fit.probabilities(b, y)[outcome[p]])
        for b, y, p in zip(CYCLIC["blue"], CYCLIC["yellow"], CYCLIC["points_blue"], strict=True)
    )
    assert fit.log_likelihood == pytest.approx(ll, abs=1e-9)


def test_fit_is_a_maximum_of_the_likelihood() -> None:
    fit = fit_davidson(CYCLIC, prior_games=0)
    nudged = fit.elo.copy()
    nudged["A"] += 5.0
    other = DavidsonFit(elo=nudged, draw_nu=fit.draw_nu, log_likelihood=math.nan)
    outcome = {1.0: 0, 0.5: 1, 0.0: 2}
    rows = list(zip(CYCLIC["blue"], CYCLIC["yellow"], CYCLIC["points_blue"], strict=True))
    ll = sum(math.log(other.probabilities(b, y)[outcome[p]]) for b, y, p in rows)
    assert ll < fit.log_likelihood


def test_fit_recovers_known_ratings_from_a_large_sample() -> None:
    truth = {"a": -150.0, "b": -50.0, "c": 50.0, "d": 150.0}
    games = _sample_davidson(truth, 0.6, 1000, np.random.default_rng(7))
    fit = fit_davidson(games)
    # 12,000 games: over 30 seeds the centred ratings scatter with sd ~4 Elo (max error 11)
    # and nu with sd ~0.014, so these tolerances are about 5 sd
    assert fit.elo.to_numpy() == pytest.approx(list(truth.values()), abs=20.0)
    assert fit.draw_nu == pytest.approx(0.6, abs=0.07)


def test_fit_does_not_depend_on_row_order() -> None:
    games = _sample_davidson({"a": 0.0, "b": 80.0, "c": -40.0}, 0.5, 30, np.random.default_rng(1))
    fit = fit_davidson(games)
    shuffled = games.sample(frac=1.0, random_state=np.random.default_rng(2))
    refit = fit_davidson(shuffled.reset_index(drop=True))
    pd.testing.assert_series_equal(fit.elo, refit.elo, atol=1e-7, rtol=0)
    assert fit.draw_nu == pytest.approx(refit.draw_nu, abs=1e-9)


def test_prior_keeps_a_perfect_record_finite() -> None:
    games = _games([("A", "B", 1, 0), ("B", "A", 0, 2)])
    fit = fit_davidson(games)
    assert np.isfinite(fit.elo).all() and fit.elo["A"] > 0 > fit.elo["B"]
    assert fit.expected_score("A", "B") + fit.expected_score("B", "A") == pytest.approx(1.0)
    weaker = fit_davidson(games, prior_games=0.25)
    assert weaker.elo["A"] > fit.elo["A"]  # a weaker prior shrinks less
    with pytest.raises(ValueError, match="ratings are infinite"):
        fit_davidson(games, prior_games=0)
    # a win and two draws, never a loss: finite-looking, but nu and the gap diverge together
    one_sided = _games([("A", "B", 1, 0), ("B", "A", 0, 0), ("A", "B", 0, 0)])
    with pytest.raises(ValueError, match="ratings are infinite"):
        fit_davidson(one_sided, prior_games=0)
    with pytest.raises(ValueError, match="no draws"):
        fit_davidson(_games([("A", "B", 1, 0), ("B", "A", 1, 0)]), prior_games=0)
    with pytest.raises(ValueError, match="prior_games must be >= 0"):
        fit_davidson(games, prior_games=-1)


def test_bootstrap_interval_contains_estimate_and_narrows_with_more_games() -> None:
    truth = {"a": -60.0, "b": 0.0, "c": 60.0}
    small = _sample_davidson(truth, 0.5, 10, np.random.default_rng(3))
    large = _sample_davidson(truth, 0.5, 160, np.random.default_rng(4))
    widths = []
    for games in (small, large):
        table = davidson_ratings(games, n_boot=100, seed=5)
        assert list(table.columns) == ["elo", "elo_low", "elo_high", "games"]
        assert table["elo"].is_monotonic_decreasing
        assert (table["elo_low"] <= table["elo"]).all() and (
            table["elo"] <= table["elo_high"]
        ).all()
        assert (table["games"] == 4 * len(games) // 6).all()
        widths.append((table["elo_high"] - table["elo_low"]).mean())
    # 16x the games should shrink the interval about 4x; ask for at least 2x
    assert widths[1] < widths[0] / 2
    again = davidson_ratings(small, n_boot=100, seed=5)
    pd.testing.assert_frame_equal(again, davidson_ratings(small, n_boot=100, seed=5))


def test_bootstrap_keeps_colour_swapped_pairs_together() -> None:
    # every pair is split 1-1, so any resample of whole pairs is a symmetric record
    rows = [("A", "B", 1, 0), ("B", "A", 1, 0)] * 6
    paired = _games(rows, pairs=[k // 2 for k in range(len(rows))])
    table = davidson_ratings(paired, n_boot=50, seed=0)
    assert table["elo_low"].to_numpy() == pytest.approx([0.0, 0.0], abs=1e-6)
    assert table["elo_high"].to_numpy() == pytest.approx([0.0, 0.0], abs=1e-6)
    loose = davidson_ratings(paired.drop(columns="pair"), n_boot=50, seed=0)
    assert (loose["elo_high"] - loose["elo_low"] > 1.0).all()


def test_openskill_rewards_the_winner_and_follows_order() -> None:
    games = _games([("A", "B", 2, 0), ("B", "A", 0, 1), ("A", "C", 1, 1)])
    table = openskill_ratings(games)
    assert list(table.columns) == ["mu", "sigma", "ordinal", "games"]
    assert table.loc["A", "mu"] > table.loc["B", "mu"]
    assert table["ordinal"].is_monotonic_decreasing
    assert table.loc["A", "ordinal"] == pytest.approx(
        table.loc["A", "mu"] - 3 * table.loc["A", "sigma"]
    )
    assert table["games"].to_dict() == {"A": 3, "B": 2, "C": 1}
    ordered = games.iloc[::-1].assign(order=[3, 2, 1])
    pd.testing.assert_frame_equal(openskill_ratings(ordered), table)
    drawn = openskill_ratings(_games([("A", "B", 0, 0)]))
    assert drawn.loc["A", "mu"] == pytest.approx(drawn.loc["B", "mu"])


def test_head_to_head_is_antisymmetric() -> None:
    games = _games([("A", "B", 2, 0), ("B", "A", 1, 1), ("C", "A", 3, 1)])
    points, goal_diff = head_to_head(games)
    assert list(points.index) == list(points.columns) == ["A", "B", "C"]
    assert points.loc["A", "B"] == 0.75 and points.loc["B", "A"] == 0.25
    assert points.loc["A", "C"] == 0.0 and points.loc["C", "A"] == 1.0
    assert goal_diff.loc["A", "B"] == 2 and goal_diff.loc["C", "A"] == 2
    met = goal_diff.notna().to_numpy()
    assert np.array_equal(met, met.T)
    np.testing.assert_allclose(goal_diff.to_numpy()[met], -goal_diff.T.to_numpy()[met])
    np.testing.assert_allclose((points + points.T).to_numpy()[met], 1.0)
    assert np.isnan(np.diag(points)).all() and np.isnan(points.loc["B", "C"])
    assert np.isnan(goal_diff.loc["B", "C"])


def test_bad_input_raises_clear_errors() -> None:
    good = _games([("A", "B", 1, 0)])
    with pytest.raises(ValueError, match="missing column.*points_blue"):
        wdl_table(good.drop(columns="points_blue"))
    with pytest.raises(ValueError, match="points_blue must be 0, 0.5 or 1"):
        wdl_table(good.assign(points_blue=0.7))
    with pytest.raises(ValueError, match="'A' plays itself"):
        head_to_head(good.assign(yellow="A"))
    with pytest.raises(ValueError, match="games is empty"):
        fit_davidson(good.iloc[:0])
    with pytest.raises(ValueError, match="non-negative integers"):
        wdl_table(good.assign(goals_blue=-1))
    with pytest.raises(ValueError, match="more than two games"):
        davidson_ratings(_games([("A", "B", 1, 0)] * 3, pairs=[1, 1, 1]))
    with pytest.raises(ValueError, match="colours swapped"):
        davidson_ratings(_games([("A", "B", 1, 0)] * 2, pairs=[1, 1]))
    with pytest.raises(ValueError, match="n_boot"):
        davidson_ratings(good, n_boot=0)
