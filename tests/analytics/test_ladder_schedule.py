"""The standing ladder's scheduler: placement first, then the floor, then the pairing that
most narrows the board's intervals; and the model covariance that drives it."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from analytics.ladder import OBJECTIVES, next_pairs, rating_covariance
from analytics.ratings import ELO_PER_NAT, davidson_analytic, fit_davidson

NU = 0.7
# a's points in the two games of a pair, cycled: level on average, with draws
LEVEL_RESULTS = ((1.0, 0.0), (0.5, 0.5), (0.0, 1.0))
NEVER = 10**6  # a floor_every that never fires


def pairs_frame(pairs: list[tuple[str, str]]) -> pd.DataFrame:
    """Colour-swapped pairs in order (a blue first), results cycling through LEVEL_RESULTS."""
    rows = []
    for p, (a, b) in enumerate(pairs):
        first, second = LEVEL_RESULTS[p % len(LEVEL_RESULTS)]
        rows += [(a, b, first, p), (b, a, 1.0 - second, p)]
    return games_frame(rows)


def games_frame(rows: list[tuple[str, str, float, int]]) -> pd.DataFrame:
    """Rows (blue, yellow, points_blue, pair) as a games frame."""
    blue, yellow, points, pair = zip(*rows, strict=True) if rows else ((), (), (), ())
    pts = np.array(points, dtype=float)
    return pd.DataFrame(
        {
            "blue": pd.Series(blue, dtype=object),
            "yellow": pd.Series(yellow, dtype=object),
            "goals_blue": (pts == 1.0).astype(int),
            "goals_yellow": (pts == 0.0).astype(int),
            "points_blue": pts,
            "pair": pd.Series(pair, dtype=int),
        }
    )


def model_league(
    elos: dict[str, float], *, pairs_per_pairing: int, rng: np.random.Generator
) -> pd.DataFrame:
    """Every pairing plays `pairs_per_pairing` colour-swapped pairs drawn from the Davidson
    model with draw parameter NU, the pairings interleaved round by round."""
    pairings = list(itertools.combinations(elos, 2)) * pairs_per_pairing
    rows = []
    for p, (a, b) in enumerate(pairings):
        for blue, yellow in ((a, b), (b, a)):
            half = (elos[blue] - elos[yellow]) / (2 * ELO_PER_NAT)
            win, loss = np.exp(half), np.exp(-half)
            u = rng.random() * (win + loss + NU)
            rows.append((blue, yellow, 1.0 if u < win else 0.5 if u < win + NU else 0.0, p))
    return games_frame(rows)


def rounds_disjoint(pairs: list[tuple[str, str]], roster_size: int) -> bool:
    """Whether each round of roster_size // 2 consecutive picks names every agent at most once."""
    size = roster_size // 2
    for start in range(0, len(pairs), size):
        names = [a for pair in pairs[start : start + size] for a in pair]
        if len(names) != len(set(names)):
            return False
    return True


ROSTER = [f"agent{k}" for k in range(8)]
SPREAD = {a: 60.0 * (k - 3.5) for k, a in enumerate(ROSTER)}


@pytest.fixture(scope="module")
def played() -> pd.DataFrame:
    """A placed roster of eight spread-out agents, every pairing played three times."""
    return model_league(SPREAD, pairs_per_pairing=3, rng=np.random.default_rng(7))


def test_empty_games_give_placement_pairs_to_everyone() -> None:
    roster = ROSTER[:6]
    first_round = next_pairs(pairs_frame([]), roster, count=3)
    assert len(first_round) == 3
    assert sorted(a for pair in first_round for a in pair) == roster

    # nine pairs are three placement pairs each; no pairing is played twice
    placement = next_pairs(pairs_frame([]), roster, count=9)
    counts = pd.Series([a for pair in placement for a in pair]).value_counts()
    assert counts.to_dict() == dict.fromkeys(roster, 3)
    assert len({frozenset(p) for p in placement}) == 9


def test_new_agent_is_placed_first_against_opponents_spread_over_the_board(
    played: pd.DataFrame,
) -> None:
    roster = [*ROSTER, "newcomer"]
    pending: list[tuple[str, str]] = []
    for _ in range(3):
        (pair,) = next_pairs(played, roster, count=1, pending=pending)
        assert pair[0] == "newcomer"
        pending.append(pair)
    opponents = [b for _, b in pending]
    assert len(set(opponents)) == 3  # a pending placement pair is not handed out again
    # quantiles 1/2, 1/4, 3/4 of the eight placed agents' ratings: 5th, 3rd, 6th from the bottom
    by_rating = fit_davidson(played).elo.sort_values().index
    assert opponents == [by_rating[4], by_rating[2], by_rating[5]]

    # the first batch serves the newcomer once, then the others as information picks
    batch = next_pairs(played, roster, count=4)
    assert batch[0] == pending[0]
    assert all("newcomer" not in pair for pair in batch[1:])


def test_pending_pairs_steer_the_next_pick_elsewhere(played: pd.DataFrame) -> None:
    (best,) = next_pairs(played, ROSTER, count=1, floor_every=NEVER)
    (after,) = next_pairs(played, ROSTER, count=1, pending=[best], floor_every=NEVER)
    assert set(after) != set(best)

    # a batch of two rounds: the first round's expected games change the second round
    batch = next_pairs(played, ROSTER, count=8, floor_every=NEVER)
    first, second = ({frozenset(p) for p in batch[k : k + 4]} for k in (0, 4))
    assert len(first) == len(second) == 4
    assert first != second
    assert batch[:4] == next_pairs(played, ROSTER, count=4, floor_every=NEVER)


@pytest.mark.parametrize("size", [6, 7])
@pytest.mark.parametrize("empty", [True, False])
def test_no_agent_plays_twice_in_a_round(played: pd.DataFrame, size: int, empty: bool) -> None:
    roster = ROSTER[:size]
    games = pairs_frame([]) if empty else played
    batch = next_pairs(games, roster, count=2 * size, floor_every=NEVER)
    assert len(batch) == 2 * size
    assert rounds_disjoint(batch, size)


def test_floor_forces_the_overdue_pairing() -> None:
    # every pairing meets once; then a and b play c, d and e over and over, never each other
    roster = list("abcde")
    opening = list(itertools.combinations(roster, 2))
    later = [(x, y) for x in "ab" for y in "cde"] * 4
    games = pairs_frame(opening + later)
    (free_choice,) = next_pairs(games, roster, count=1, floor_every=NEVER)
    assert set(free_choice) != {"a", "b"}
    # a-b (the first pair of 34) is the most overdue of the four pairings past a floor of 10
    assert next_pairs(games, roster, count=1, floor_every=10) == [("a", "b")]
    # with a-b pending the next most overdue plays: c-d, which last met at pair 8
    assert next_pairs(games, roster, count=1, floor_every=10, pending=[("a", "b")]) == [("c", "d")]
    # a floor of 30 still leaves a-b (33 pairs ago) overdue, but not c-d (26)
    assert next_pairs(games, roster, count=2, floor_every=30)[0] == ("a", "b")


@pytest.mark.parametrize("objective", OBJECTIVES)
def test_information_picks_the_least_certain_agents(objective: str) -> None:
    # a-b played twenty pairs; c and d three against each of a and b and never each other
    pairs = [("a", "b")] * 20 + [("a", "c"), ("b", "d"), ("a", "d"), ("b", "c")] * 3
    games = pairs_frame(pairs)
    roster = list("abcd")
    cov = rating_covariance(games, roster)
    assert min(cov.loc["c", "c"], cov.loc["d", "d"]) > max(cov.loc["a", "a"], cov.loc["b", "b"])
    pick = next_pairs(games, roster, count=1, floor_every=NEVER, objective=objective)
    assert pick == [("c", "d")]


def test_same_arguments_give_the_same_pairs(played: pd.DataFrame) -> None:
    roster = [*ROSTER, "newcomer"]
    args = {"count": 7, "pending": [("agent1", "agent2")], "floor_every": 40}
    first = next_pairs(played, roster, **args)
    assert next_pairs(played.copy(), list(roster), **args) == first
    assert len(first) == 7


def test_nothing_to_schedule_gives_no_pairs(played: pd.DataFrame) -> None:
    assert next_pairs(played, [], count=3) == []
    assert next_pairs(played, ["agent0"], count=3) == []
    assert next_pairs(played, ROSTER, count=0) == []


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"count": -1}, "count must be >= 0"),
        ({"floor_every": 0}, "floor_every must be >= 1"),
        ({"objective": "entropy"}, "unknown objective 'entropy'"),
        ({"placement_pairs": -2}, "placement_pairs must be >= 0"),
        ({"pending": [("agent1", "agent1")]}, "against itself"),
    ],
)
def test_bad_arguments_raise(played: pd.DataFrame, kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        next_pairs(played, ROSTER, **kwargs)


def test_bad_roster_or_games_raise(played: pd.DataFrame) -> None:
    with pytest.raises(ValueError, match="agent0 more than once"):
        next_pairs(played, ["agent0", "agent1", "agent0"])
    with pytest.raises(ValueError, match="not one string"):
        next_pairs(played, "agent0")
    with pytest.raises(ValueError, match="missing column"):
        next_pairs(played.drop(columns="points_blue"), ROSTER)
    with pytest.raises(ValueError, match="points_blue must be 0, 0.5 or 1"):
        next_pairs(played.assign(points_blue=0.3), ROSTER)
    with pytest.raises(ValueError, match="must be a pandas DataFrame"):
        next_pairs(played.to_dict("records"), ROSTER)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="not one string"):
        rating_covariance(played, "agent0")


def test_agents_off_the_roster_inform_ratings_but_are_never_picked() -> None:
    # a's only games are against x, off the roster; x, b and c play each other and y
    pairs = [("a", "x")] * 12 + [("b", "c"), ("b", "x"), ("c", "x"), ("b", "y")] * 4
    games = pairs_frame(pairs)
    roster = ["a", "b", "c"]
    batch = next_pairs(games, roster, count=12, pending=[("x", "y")])
    assert {name for pair in batch for name in pair} <= set(roster)
    assert len(batch) == 12

    with_x = rating_covariance(games, roster)
    on_roster = ~games["blue"].isin(["x", "y"]) & ~games["yellow"].isin(["x", "y"])
    on_roster_only = rating_covariance(games[on_roster], roster)
    # the twelve pairs against x, who meets b and c, measure a: without them a has only the prior
    assert with_x.loc["a", "a"] < on_roster_only.loc["a", "a"] / 3


def test_rating_covariance_matches_the_analytic_intervals() -> None:
    elos = {a: 80.0 * (k - 2.5) for k, a in enumerate("abcdef")}
    games = model_league(elos, pairs_per_pairing=8, rng=np.random.default_rng(3))
    roster = list("fedcba")
    cov = rating_covariance(games, roster)
    assert list(cov.index) == roster and list(cov.columns) == roster
    values = cov.to_numpy()
    np.testing.assert_allclose(values, values.T, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(values.sum(axis=1), 0.0, atol=1e-6 * values.max())
    assert np.all(np.linalg.eigvalsh(values) > -1e-6 * values.max())

    table = davidson_analytic(games)
    se = (table["elo_high"] - table["elo_low"]) / (2 * 1.959964)
    ratio = np.diag(values) / se[roster].to_numpy() ** 2
    assert np.all((ratio > 1 / 1.5) & (ratio < 1.5)), ratio


def test_rating_covariance_of_an_unplayed_agent_is_the_prior(played: pd.DataFrame) -> None:
    cov = rating_covariance(played, [*ROSTER, "newcomer"])
    var = np.diag(cov.to_numpy())
    # one virtual game against the board's middle: far wider than any placed agent's
    assert var[-1] > 10 * var[:-1].max()
    assert cov.loc["newcomer"].sum() == pytest.approx(0.0, abs=1e-6 * var.max())
