import math

import numpy as np
import pandas as pd
import pytest

from analytics.stats import (
    SprtParams,
    elo_from_score,
    pair_scores,
    pentanomial,
    pentanomial_elo,
    score_from_elo,
    sprt,
    sprt_llr,
    trinomial,
)


def _game(blue: str, yellow: str, points_blue: float, pair: float | None) -> dict:
    goals = {1.0: (1, 0), 0.5: (0, 0), 0.0: (0, 1)}[points_blue]
    return {
        "blue": blue,
        "yellow": yellow,
        "goals_blue": goals[0],
        "goals_yellow": goals[1],
        "points_blue": points_blue,
        "pair": pair,
    }


def _pair(pair: int, a: str, b: str, a_as_blue: float, a_as_yellow: float) -> list[dict]:
    """The two colour-swapped games of a pair, given agent a's points in each."""
    return [_game(a, b, a_as_blue, pair), _game(b, a, 1.0 - a_as_yellow, pair)]


GAMES = pd.DataFrame(
    _pair(1, "A", "B", 1.0, 0.0)  # A totals 1
    + _pair(2, "A", "B", 1.0, 1.0)  # 2
    + _pair(3, "A", "B", 0.5, 1.0)  # 1.5
    + _pair(4, "A", "B", 0.5, 0.5)  # 1
    + _pair(5, "A", "B", 0.0, 0.0)  # 0
    + _pair(6, "A", "B", 0.0, 0.5)  # 0.5
    + [_game("A", "B", 1.0, 7)]  # an incomplete pair: left out of pair statistics
    + [_game("B", "A", 0.5, None)]  # not part of any pair
    + _pair(8, "A", "C", 1.0, 1.0)  # another opponent
)


def test_pair_scores_and_pentanomial_over_complete_pairs() -> None:
    np.testing.assert_array_equal(pair_scores(GAMES, "A", "B"), [1.0, 2.0, 1.5, 1.0, 0.0, 0.5])
    np.testing.assert_array_equal(pair_scores(GAMES, "B", "A"), [1.0, 0.0, 0.5, 1.0, 2.0, 1.5])
    np.testing.assert_array_equal(pentanomial(GAMES, "A", "B"), [1, 1, 2, 1, 1])
    np.testing.assert_array_equal(pentanomial(GAMES, "A", "C"), [0, 0, 0, 0, 1])
    assert len(pair_scores(GAMES, "B", "C")) == 0
    np.testing.assert_array_equal(pentanomial(GAMES, "B", "C"), [0, 0, 0, 0, 0])


def test_trinomial_counts_every_single_game() -> None:
    # A's results against B: the 12 paired games, the incomplete pair's win and a draw
    np.testing.assert_array_equal(trinomial(GAMES, "A", "B"), [4, 5, 5])
    np.testing.assert_array_equal(trinomial(GAMES, "B", "A"), [5, 5, 4])


def test_pair_statistics_reject_bad_input() -> None:
    with pytest.raises(ValueError, match="needs a 'pair' column"):
        pair_scores(GAMES.drop(columns="pair"), "A", "B")
    with pytest.raises(ValueError, match="two different agents"):
        pentanomial(GAMES, "A", "A")
    with pytest.raises(ValueError, match="points_blue must be 0, 0.5 or 1"):
        trinomial(GAMES.assign(points_blue=2.0), "A", "B")
    broken = pd.DataFrame([_game("A", "B", 1.0, 1), _game("A", "B", 0.0, 1)])
    with pytest.raises(ValueError, match="colours swapped"):
        pair_scores(broken, "A", "B")


def test_elo_score_conversions() -> None:
    assert score_from_elo(0.0) == 0.5
    assert elo_from_score(0.75) == pytest.approx(400 * math.log10(3))
    assert score_from_elo(400.0) == pytest.approx(10 / 11)
    elos = np.array([-300.0, -5.0, 0.0, 120.0])
    np.testing.assert_allclose(elo_from_score(score_from_elo(elos)), elos, atol=1e-9)
    assert elo_from_score(1.0) == math.inf and elo_from_score(0.0) == -math.inf
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        elo_from_score(1.5)


def test_pentanomial_elo_matches_hand_computation() -> None:
    counts = np.array([1, 2, 3, 3, 1])
    # per-pair scores 0, .25, .5, .75, 1: mean 5.25 / 10 = 0.525,
    # variance 3.5625 / 10 - 0.525^2 = 0.080625, standard error sqrt(0.080625 / 10)
    half = 1.959964 * math.sqrt(0.0080625)
    elo, low, high = pentanomial_elo(counts)
    assert elo == pytest.approx(-400 * math.log10(1 / 0.525 - 1))
    assert low == pytest.approx(-400 * math.log10(1 / (0.525 - half) - 1), abs=1e-3)
    assert high == pytest.approx(-400 * math.log10(1 / (0.525 + half) - 1), abs=1e-3)
    assert pentanomial_elo(np.array([0, 0, 1, 0, 0]) * 7)[0] == 0.0
    with pytest.raises(ValueError, match="at least one pair"):
        pentanomial_elo(np.zeros(5))
    with pytest.raises(ValueError, match="5 pentanomial or 3 trinomial"):
        pentanomial_elo(np.ones(4))


def test_sprt_params_validate_and_give_wald_bounds() -> None:
    lower, upper = SprtParams().bounds
    assert lower == pytest.approx(math.log(0.05 / 0.95))
    assert upper == pytest.approx(math.log(0.95 / 0.05))
    assert SprtParams(alpha=0.1, beta=0.2).bounds == pytest.approx(
        (math.log(0.2 / 0.9), math.log(0.8 / 0.1))
    )
    with pytest.raises(ValueError, match="elo0 < elo1"):
        SprtParams(elo0=5.0, elo1=5.0)
    with pytest.raises(ValueError, match="alpha must be in"):
        SprtParams(alpha=0.0)
    with pytest.raises(ValueError, match="beta must be in"):
        SprtParams(beta=1.0)


def test_sprt_llr_matches_hand_computation() -> None:
    counts = np.array([1, 2, 3, 3, 1])  # N = 10, m = 0.525, v = 0.080625 (as above)
    s0, s1 = 0.5, 1 / (1 + 10 ** (-5 / 400))
    expected = 10 * (s1 - s0) * (2 * 0.525 - s0 - s1) / (2 * 0.080625)
    assert sprt_llr(counts, SprtParams()) == pytest.approx(expected, rel=1e-12)
    # trinomial [losses, draws, wins] = [2, 3, 5]: m = 6.5 / 10, v = 5.75 / 10 - 0.65^2
    tri = np.array([2, 3, 5])
    expected = 10 * (s1 - s0) * (2 * 0.65 - s0 - s1) / (2 * (0.575 - 0.65**2))
    assert sprt_llr(tri, SprtParams()) == pytest.approx(expected, rel=1e-12)


def test_sprt_degenerate_counts() -> None:
    assert sprt_llr(np.zeros(5), SprtParams()) == 0.0
    empty = sprt(np.zeros(5), SprtParams())
    assert empty.decision is None and empty.pairs == 0 and math.isnan(empty.elo)
    # every pair drawn: zero variance, floored at 0.25^2 * N / (N + 1)^2
    drawn = np.array([0, 0, 10, 0, 0])
    s0, s1 = 0.5, 1 / (1 + 10 ** (-5 / 400))
    floor = 0.0625 * 10 / 121
    expected = 10 * (s1 - s0) * (1.0 - s0 - s1) / (2 * floor)
    assert sprt_llr(drawn, SprtParams()) == pytest.approx(expected, rel=1e-12)
    assert sprt(np.array([0, 0, 1, 0, 0]), SprtParams()).decision is None  # one pair: undecided


def test_sprt_accepts_h1_for_a_strong_agent() -> None:
    rng = np.random.default_rng(11)
    counts = rng.multinomial(300, [0.02, 0.08, 0.30, 0.35, 0.25])
    result = sprt(counts, SprtParams(elo0=0.0, elo1=10.0))
    assert result.decision == "H1" and result.llr >= result.upper
    assert result.pairs == 300 and result.elo_low < result.elo < result.elo_high
    assert result.elo_low > 50  # the mean pair score is about 0.69, some +140 Elo


def test_sprt_does_not_accept_h1_for_equal_agents() -> None:
    rng = np.random.default_rng(12)
    counts = rng.multinomial(3000, [0.05, 0.2, 0.5, 0.2, 0.05])
    result = sprt(counts, SprtParams(elo0=0.0, elo1=5.0))
    assert result.decision in ("H0", None) and result.llr < result.upper
    assert result.elo_low < 0 < result.elo_high


def test_sprt_end_to_end_from_games() -> None:
    result = sprt(pentanomial(GAMES, "A", "B"), SprtParams())
    assert result.pairs == 6 and result.decision is None
    assert result.elo == pytest.approx(0.0)  # counts [1, 1, 2, 1, 1] are symmetric
    assert (result.lower, result.upper) == SprtParams().bounds
