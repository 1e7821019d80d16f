"""Testing one agent against another the way fishtest tests chess engines: colour-swapped
pairs, pentanomial counts, Elo with a pentanomial error bar, and a sequential probability
ratio test (SPRT). Also the games-frame check and the Wilson interval shared by analytics.

A "games" DataFrame has one row per finished match: `blue`, `yellow` (agent labels),
`goals_blue`, `goals_yellow`, `points_blue` (1, 0.5, 0 from blue's side), and optionally `pair`
(the two colour-swapped games between the same agents on the same seed share a pair id) and
`order` (chronological order).
"""

from __future__ import annotations

import dataclasses
import math
from statistics import NormalDist
from typing import Literal

import numpy as np
import pandas as pd

REQUIRED_COLUMNS = ("blue", "yellow", "goals_blue", "goals_yellow", "points_blue")
# per-unit score of each pentanomial (pair total / 2) and trinomial (one game) category
_PENTA_SCORES = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
_TRI_SCORES = np.array([0.0, 0.5, 1.0])


def validate_games(games: pd.DataFrame, *, require_games: bool = False) -> pd.DataFrame:
    """Check a games frame and return it unchanged; raise ValueError naming the problem.

    Checks required columns, points in {0, 0.5, 1}, non-negative integer goals, no agent
    playing itself, that each `pair` id holds at most two games which are colour-swapped
    between the same two agents, and (with `require_games`) that the frame is not empty.
    """
    if not isinstance(games, pd.DataFrame):
        raise ValueError(f"games must be a pandas DataFrame, not {type(games).__name__}")
    missing = [c for c in REQUIRED_COLUMNS if c not in games.columns]
    if missing:
        raise ValueError(f"games is missing column(s): {', '.join(missing)}")
    if require_games and games.empty:
        raise ValueError("games is empty: this result needs at least one finished match")
    if games[["blue", "yellow"]].isna().to_numpy().any():
        raise ValueError("games has a missing agent label in 'blue' or 'yellow'")
    try:
        points = games["points_blue"].astype(float)
        goals = games[["goals_blue", "goals_yellow"]].astype(float).to_numpy()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"games has non-numeric points or goals: {exc}") from exc
    bad = ~points.isin([0.0, 0.5, 1.0])
    if bad.any():
        raise ValueError(
            f"points_blue must be 0, 0.5 or 1; got {sorted(set(points[bad].astype(str)))}"
        )
    if not np.all(np.isfinite(goals) & (goals >= 0) & (goals == np.round(goals))):
        raise ValueError("goals_blue and goals_yellow must be non-negative integers")
    selfplay = games["blue"] == games["yellow"]
    if selfplay.any():
        raise ValueError(
            f"agent {games.loc[selfplay, 'blue'].iloc[0]!r} plays itself "
            f"({int(selfplay.sum())} game(s))"
        )
    if "order" in games.columns and games["order"].isna().any():
        raise ValueError("the 'order' column has missing values")
    if "pair" in games.columns:
        _check_pairs(games)
    return games


def _check_pairs(games: pd.DataFrame) -> None:
    paired = games[games["pair"].notna()]
    sizes = paired.groupby("pair").size()
    if (sizes > 2).any():
        raise ValueError(f"pair id(s) {list(sizes.index[sizes > 2])} hold more than two games")
    two = paired[paired["pair"].isin(sizes.index[sizes == 2])].sort_values("pair", kind="stable")
    first, second = two.iloc[0::2], two.iloc[1::2]
    swapped = (first["blue"].to_numpy() == second["yellow"].to_numpy()) & (
        first["yellow"].to_numpy() == second["blue"].to_numpy()
    )
    if not swapped.all():
        raise ValueError(
            f"pair id(s) {list(first['pair'].to_numpy()[~swapped])} are not the same two agents "
            "with colours swapped"
        )


def wilson_interval(successes: float, n: int, *, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion `successes / n`; (0, 1) when n = 0."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if z <= 0:
        raise ValueError(f"z must be positive, got {z}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # clamp: rounding can push the ends a hair outside [0, 1] at p = 0 or 1
    return max(0.0, centre - half), min(1.0, centre + half)


def _between(games: pd.DataFrame, a: str, b: str) -> tuple[pd.DataFrame, np.ndarray]:
    """Games between a and b (either colour) and the points agent a took in each."""
    validate_games(games)
    if a == b:
        raise ValueError(f"need two different agents, got {a!r} twice")
    blue, yellow = games["blue"], games["yellow"]
    between = games[((blue == a) & (yellow == b)) | ((blue == b) & (yellow == a))]
    points = between["points_blue"].astype(float).to_numpy()
    return between, np.where(between["blue"].to_numpy() == a, points, 1.0 - points)


def pair_scores(games: pd.DataFrame, a: str, b: str) -> np.ndarray:
    """Points of agent `a` in each complete colour-swapped pair against `b`, by pair id.

    Values are 0, 0.5, 1, 1.5 or 2. Needs a `pair` column; games without a pair id and pairs
    with only one finished game are left out.
    """
    if isinstance(games, pd.DataFrame) and "pair" not in games.columns:
        raise ValueError("pair_scores needs a 'pair' column (ids of colour-swapped pairs)")
    between, points_a = _between(games, a, b)
    paired = between["pair"].notna().to_numpy()
    totals = pd.Series(points_a[paired]).groupby(between["pair"].to_numpy()[paired])
    sums = totals.agg(["sum", "size"])
    # validate_games guarantees a two-game pair is the same agents with colours swapped
    return sums.loc[sums["size"] == 2, "sum"].to_numpy(dtype=float)


def pentanomial(games: pd.DataFrame, a: str, b: str) -> np.ndarray:
    """Counts of agent a's pair totals [0, 0.5, 1, 1.5, 2] over complete pairs against b."""
    halves = np.round(pair_scores(games, a, b) * 2).astype(int)
    return np.bincount(halves, minlength=5)


def trinomial(games: pd.DataFrame, a: str, b: str) -> np.ndarray:
    """Counts [losses, draws, wins] of agent a over single games against b (pairs ignored)."""
    _, points_a = _between(games, a, b)
    halves = np.round(points_a * 2).astype(int)
    return np.bincount(halves, minlength=3)


def score_from_elo(elo: float | np.ndarray) -> float | np.ndarray:
    """Expected score for an Elo difference on the logistic 400 scale."""
    out = 1.0 / (1.0 + np.power(10.0, -np.asarray(elo, dtype=float) / 400.0))
    return float(out) if out.ndim == 0 else out


def elo_from_score(s: float | np.ndarray) -> float | np.ndarray:
    """Elo difference for an expected score in [0, 1] (±inf at 0 and 1)."""
    arr = np.asarray(s, dtype=float)
    if np.any(np.isnan(arr) | (arr < 0) | (arr > 1)):
        raise ValueError(f"a score must lie in [0, 1], got {s}")
    with np.errstate(divide="ignore"):
        out = 400.0 * (np.log10(arr) - np.log10(1.0 - arr))
    return float(out) if out.ndim == 0 else out


def _moments(counts: np.ndarray) -> tuple[float, float, float]:
    """(units, mean score, variance) of pentanomial (length 5) or trinomial (length 3) counts.

    The variance is floored at delta^2 N / (N + 1)^2, the variance the sample would have if one
    extra unit had differed from the others by the smallest score step delta (0.25 for pairs,
    0.5 for games). The floor only binds for (near) constant samples, e.g. every pair drawn,
    where a zero variance would make the LLR infinite after a single pair; it vanishes as N
    grows.
    """
    counts = np.asarray(counts, dtype=float)
    if counts.ndim != 1 or len(counts) not in (3, 5):
        raise ValueError(f"counts must be 5 pentanomial or 3 trinomial counts, got {counts}")
    if np.any(~np.isfinite(counts) | (counts < 0)):
        raise ValueError(f"counts must be finite and non-negative, got {counts}")
    scores = _PENTA_SCORES if len(counts) == 5 else _TRI_SCORES
    n = float(counts.sum())
    if n == 0:
        return 0.0, math.nan, math.nan
    mean = float(counts @ scores) / n
    var = float(counts @ (scores - mean) ** 2) / n
    step = scores[1]
    return n, mean, max(var, step * step * n / (n + 1) ** 2)


def pentanomial_elo(counts: np.ndarray, *, confidence: float = 0.95) -> tuple[float, float, float]:
    """(elo, low, high) from pentanomial (or trinomial) counts.

    The mean pair score m gives elo_from_score(m); the interval is m ± z sqrt(v / N) with the
    pentanomial variance v (normal approximation), clipped to [0, 1] and mapped to Elo.
    """
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    n, mean, var = _moments(counts)
    if n == 0:
        raise ValueError("pentanomial_elo needs at least one pair")
    half = NormalDist().inv_cdf(0.5 + confidence / 2) * math.sqrt(var / n)
    low, high = max(0.0, mean - half), min(1.0, mean + half)
    return float(elo_from_score(mean)), float(elo_from_score(low)), float(elo_from_score(high))


@dataclasses.dataclass(frozen=True)
class SprtParams:
    """SPRT hypotheses H0: elo = elo0 and H1: elo = elo1, with error rates alpha and beta."""

    elo0: float = 0.0
    elo1: float = 5.0
    alpha: float = 0.05
    beta: float = 0.05

    def __post_init__(self) -> None:
        if not self.elo0 < self.elo1:
            raise ValueError(f"need elo0 < elo1, got elo0={self.elo0}, elo1={self.elo1}")
        for name in ("alpha", "beta"):
            if not 0 < getattr(self, name) < 1:
                raise ValueError(f"{name} must be in (0, 1), got {getattr(self, name)}")

    @property
    def bounds(self) -> tuple[float, float]:
        """(lower, upper) LLR bounds: accept H0 at or below lower, H1 at or above upper."""
        return (
            math.log(self.beta / (1 - self.alpha)),
            math.log((1 - self.beta) / self.alpha),
        )


def sprt_llr(counts: np.ndarray, params: SprtParams | None = None) -> float:
    """Generalized SPRT log-likelihood ratio of H1 over H0 for pentanomial or trinomial counts.

    Normal approximation: with mean per-pair score m and variance v over N pairs (per game for
    trinomial counts) and s0, s1 the scores of elo0, elo1,
    LLR = N (s1 - s0) (2m - s0 - s1) / (2v). No pairs gives 0; v is floored (see _moments).
    """
    # The approximation is M. Van den Bergh's for the GSPRT, as used by fishtest's
    # stat_util: log of the ratio of two normal likelihoods with a shared variance v.
    params = params if params is not None else SprtParams()
    n, mean, var = _moments(counts)
    if n == 0:
        return 0.0
    s0, s1 = float(score_from_elo(params.elo0)), float(score_from_elo(params.elo1))
    return n * (s1 - s0) * (2 * mean - s0 - s1) / (2 * var)


@dataclasses.dataclass(frozen=True)
class SprtResult:
    """The state of an SPRT: LLR, its bounds, the decision so far and the Elo estimate."""

    llr: float
    lower: float
    upper: float
    decision: Literal["H0", "H1"] | None
    pairs: int
    elo: float
    elo_low: float
    elo_high: float


def sprt(counts: np.ndarray, params: SprtParams | None = None) -> SprtResult:
    """Run the SPRT on pentanomial (or trinomial) counts.

    decision is 'H1' (accept elo1) once the LLR reaches the upper bound, 'H0' (accept elo0)
    once it reaches the lower bound, else None (keep playing). The Elo fields are NaN when
    there are no pairs.
    """
    params = params if params is not None else SprtParams()
    llr = sprt_llr(counts, params)
    lower, upper = params.bounds
    decision: Literal["H0", "H1"] | None = None
    if llr >= upper:
        decision = "H1"
    elif llr <= lower:
        decision = "H0"
    n = int(round(float(np.sum(counts))))
    elo = pentanomial_elo(counts) if n > 0 else (math.nan, math.nan, math.nan)
    return SprtResult(llr, lower, upper, decision, n, *elo)
