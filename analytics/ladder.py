"""The standing ladder's scheduler: which colour-swapped pairs to play next.

A standing ladder rates every agent continuously; a worker asks `next_pairs` for the next
colour-swapped pair (two games on one opening seed, colours swapped) whenever it has a slot.
The policy is a pure function of the finished games, the roster and the pairs already handed
out but not yet recorded (`pending`), so any worker can call it; it draws nothing at random
(ties go to the earlier agent in the roster), and the same arguments give the same pairs.

Each pick is served from the first of three queues that offers one:

1. **Placement.** An agent with fewer than `placement_pairs` pairs (played, pending or picked
   earlier in the batch) plays first, the one with fewest first. Its k-th placement opponent
   sits at quantile 1/2, 1/4, 3/4, 1/8, ... (van der Corput) of the current ratings of the
   placed agents (of all others while none is placed), so placement spreads over the board.
2. **Floor.** A pairing of two roster agents that has not met in the last `floor_every`
   scheduled pairs (counted since the later of the two first played, if they never met) is
   overdue; the most overdue plays first, so every pairing meets now and then.
3. **Information.** Otherwise the pairing whose two games most reduce the rating uncertainty
   (`OBJECTIVES`): by default the exact expected reduction of the sum over the roster of the
   centred rating variances, each weighted by its current variance, from the rank-one update
   that the pair's expected Fisher information makes to the covariance. The weight steers
   the games to the least certain agents, as a board wants every interval narrow.

The covariance (`rating_covariance`) is the inverse expected Fisher information of the Davidson
model at the `fit_davidson` estimate (nu treated as known; the prior's virtual games included),
centred as the board's ratings are: one fit and one n-by-n inverse, no bootstrap. After each
pick, and for every pending pair, the covariance takes that pair's expected update, so a batch
(or several workers' pending pairs) does not pile onto one pairing.

Within a batch no agent plays twice while the roster still has two agents left unpicked; past
that (`count` above half the roster) a new round of disjoint pairs begins.

The games frame is that of `analytics.ratings`: `blue`, `yellow`, `goals_blue`, `goals_yellow`,
`points_blue`, optionally `pair` and `order` (chronological order; row order without it). A pair
is two games: an agent's pairs played are its games over two, and the floor's clock advances
one pair per two games. Games of agents off the roster still inform the ratings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
import pandas as pd

from analytics.ratings import ELO_PER_NAT, fit_davidson
from analytics.stats import validate_games

Objective = Literal["weighted", "variance", "fisher"]
# weighted: sum_k var_k * (reduction of var_k); variance: sum_k (reduction of var_k) (A-optimal);
# fisher: the pair's Fisher information on the rating difference times (var_i + var_j)
OBJECTIVES: tuple[str, ...] = ("weighted", "variance", "fisher")
FLOOR_ROUNDS = 3  # default floor_every: this many full round robins of the roster
PRIOR_GAMES = 1.0  # fit_davidson's default prior, whose virtual games the covariance counts
DEFAULT_NU = 1.0  # the draw parameter before any game (P(draw) = 1/3 between equals)


def next_pairs(
    games: pd.DataFrame,
    agents: Sequence[str],
    *,
    count: int = 1,
    pending: Sequence[tuple[str, str]] = (),
    placement_pairs: int = 3,
    floor_every: int | None = None,
    objective: Objective = "weighted",
) -> list[tuple[str, str]]:
    """The next `count` colour-swapped pairs of the ladder over the roster `agents`.

    Each pair (a, b) is two games, a blue in the first; placement pairs put the agent being
    placed first, the others are in roster order. `pending` lists pairs handed out but not yet
    in `games`: they count as scheduled (placement, floor clock, covariance); those naming an
    agent off the roster only advance the clock. `floor_every` defaults to FLOOR_ROUNDS times
    the roster's number of pairings. See the module docstring for the policy.

    Returns [] for fewer than two agents or `count` 0. Raises ValueError for a malformed games
    frame (`validate_games`), a repeated roster name, a pending pair of one agent, or a
    negative `count` / `placement_pairs`, `floor_every` < 1, an unknown `objective`.
    """
    roster = _roster(games, agents)
    _check_numbers(count, placement_pairs, floor_every, objective)
    if len(roster) < 2 or count == 0:
        return []
    n = len(roster)
    every = FLOOR_ROUNDS * n * (n - 1) // 2 if floor_every is None else floor_every
    state = _Ladder.from_games(games, roster)
    for a, b in pending:
        state.schedule(a, b)
    picks: list[tuple[str, str]] = []
    used = np.zeros(n, dtype=bool)
    for _ in range(count):
        if n - used.sum() < 2:
            used[:] = False  # every agent has played this round: a new round begins
        i, j = (
            state.placement(used, placement_pairs)
            or state.overdue(used, every)
            or state.informative(used, objective)
        )
        used[[i, j]] = True
        picks.append((roster[i], roster[j]))
        state.schedule(roster[i], roster[j])
    return picks


def rating_covariance(games: pd.DataFrame, agents: Sequence[str]) -> pd.DataFrame:
    """Model covariance of the roster's centred Elo ratings (Elo squared), agent by agent.

    The inverse expected Fisher information of the Davidson model at the `fit_davidson`
    estimate, over every agent in `games` and on the roster (an agent without games has only
    the prior's virtual games), centred over those agents as the board's ratings are. Its
    diagonal is close to `davidson_analytic`'s squared SE for games drawn from the model; the
    sandwich there also counts the correlation within colour-swapped pairs.
    """
    roster = _roster(games, agents)
    state = _Ladder.from_games(games, roster)
    cov = state.cov * ELO_PER_NAT**2
    index = pd.Index(roster, name="agent")
    return pd.DataFrame(cov, index=index, columns=index.rename("opponent"))


def game_information(diff_nats: np.ndarray | float, nu: float) -> np.ndarray:
    """Expected Fisher information of one Davidson game on the rating difference (in nats):
    the variance of the points (1, 1/2, 0) when the first agent is `diff_nats` stronger."""
    half = np.asarray(diff_nats, dtype=float) / 2
    top = np.maximum(np.abs(half), math.log(nu) if nu > 0 else -np.inf)
    win, loss = np.exp(half - top), np.exp(-half - top)
    draw = nu * np.exp(-top)
    total = win + loss + draw
    mean = (win + draw / 2) / total
    return (win + draw / 4) / total - mean**2


def _roster(games: pd.DataFrame, agents: Sequence[str]) -> list[str]:
    validate_games(games)
    if isinstance(agents, str):
        raise ValueError("agents must be a sequence of agent names, not one string")
    roster = list(agents)
    if len(set(roster)) != len(roster):
        repeated = sorted({str(a) for a in roster if roster.count(a) > 1})
        raise ValueError(f"agents lists {', '.join(repeated)} more than once")
    return roster


def _check_numbers(
    count: int, placement_pairs: int, floor_every: int | None, objective: str
) -> None:
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if placement_pairs < 0:
        raise ValueError(f"placement_pairs must be >= 0, got {placement_pairs}")
    if floor_every is not None and floor_every < 1:
        raise ValueError(f"floor_every must be >= 1 (or None), got {floor_every}")
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}: expected one of {OBJECTIVES}")


def _van_der_corput(k: int) -> float:
    """The k-th point (k >= 0) of the base-2 van der Corput sequence from 1/2."""
    q, base, k = 0.0, 0.5, k + 1
    while k:
        q, k, base = q + base * (k & 1), k >> 1, base / 2
    return q


class _Ladder:
    """The scheduling state over the roster: ratings (nats), centred covariance (nats^2),
    pairs per agent, and the floor clock (pairs scheduled; last meeting, first appearance)."""

    def __init__(self, roster: list[str], elo: np.ndarray, cov: np.ndarray, nu: float) -> None:
        n = len(roster)
        self.roster, self.index = roster, {a: k for k, a in enumerate(roster)}
        self.theta, self.cov, self.nu = elo / ELO_PER_NAT, cov, nu
        self.pairs = np.zeros(n)
        self.clock = 0.0
        self.last_met = np.full((n, n), np.nan)
        self.entry = np.full(n, np.nan)

    @classmethod
    def from_games(cls, games: pd.DataFrame, roster: list[str]) -> _Ladder:
        if games.empty:
            n = len(roster)
            var = 1 / (PRIOR_GAMES * float(game_information(0.0, DEFAULT_NU)))
            cov = var * (np.eye(n) - 1 / n) if n else np.zeros((0, 0))
            state = cls(roster, np.zeros(n), cov, DEFAULT_NU)
        else:
            fit = fit_davidson(games, prior_games=PRIOR_GAMES)
            elo, cov = _model_covariance(games, roster, fit.elo, fit.draw_nu)
            state = cls(roster, elo, cov, fit.draw_nu)
        state.record(games)
        return state

    def record(self, games: pd.DataFrame) -> None:
        """Count the roster's pairs and set the floor clock from the finished games."""
        if "order" in games.columns:
            games = games.sort_values("order", kind="stable")
        labels = pd.Index(self.roster)
        blue, yellow = labels.get_indexer(games["blue"]), labels.get_indexer(games["yellow"])
        after = (np.arange(len(games)) + 1) / 2  # the clock after each game
        n = len(self.roster)
        for side in (blue, yellow):
            on = side >= 0
            self.pairs += np.bincount(side[on], minlength=n) / 2
            first = np.full(n, np.inf)
            np.minimum.at(first, side[on], after[on] - 0.5)
            self.entry = np.fmin(self.entry, np.where(np.isfinite(first), first, np.nan))
        both = (blue >= 0) & (yellow >= 0)
        met = np.full((n, n), -np.inf)
        np.maximum.at(met, (blue[both], yellow[both]), after[both])
        met = np.maximum(met, met.T)
        self.last_met = np.where(np.isfinite(met), met, np.nan)
        self.clock = len(games) / 2

    def schedule(self, a: str, b: str) -> None:
        """Count one more pair between a and b: the clock, the counts and the covariance."""
        if a == b:
            raise ValueError(f"a pair of {a!r} against itself")
        self.clock += 1
        i, j = self.index.get(a), self.index.get(b)
        if i is None or j is None:
            return
        for k in (i, j):
            self.pairs[k] += 1
            if np.isnan(self.entry[k]):
                self.entry[k] = self.clock - 1
        self.last_met[i, j] = self.last_met[j, i] = self.clock
        u = self.cov[:, i] - self.cov[:, j]
        w = 2 * float(game_information(self.theta[i] - self.theta[j], self.nu))
        self.cov = self.cov - np.outer(u, u) * (w / (1 + w * (u[i] - u[j])))

    def placement(self, used: np.ndarray, placement_pairs: int) -> tuple[int, int] | None:
        """The least-placed free agent and its spread-out opponent, or None."""
        free = ~used
        waiting = np.flatnonzero(free & (self.pairs < placement_pairs))
        if len(waiting) == 0:
            return None
        i = int(waiting[np.argmin(self.pairs[waiting])])
        others = free.copy()
        others[i] = False
        placed = others & (self.pairs >= placement_pairs)
        pool = np.flatnonzero(placed if placed.any() else others)
        pool = pool[np.argsort(self.theta[pool], kind="stable")]
        q = _van_der_corput(int(self.pairs[i]))
        return i, int(pool[int(round(q * (len(pool) - 1)))])

    def overdue(self, used: np.ndarray, every: int) -> tuple[int, int] | None:
        """The free pairing longest past the floor, or None."""
        since = np.fmax(self.entry[:, None], self.entry[None, :])
        last = np.where(np.isnan(self.last_met), since, self.last_met)
        gap = self.clock - last
        free = ~used
        ok = free[:, None] & free[None, :] & np.triu(np.ones_like(gap, dtype=bool), 1)
        gap = np.where(ok & (gap >= every), gap, np.nan)
        if np.all(np.isnan(gap)):
            return None
        i, j = np.unravel_index(np.nanargmax(gap), gap.shape)
        return int(i), int(j)

    def informative(self, used: np.ndarray, objective: str) -> tuple[int, int]:
        """The free pairing of the largest expected uncertainty reduction."""
        gain = _gains(self.cov, self.theta, self.nu, objective)
        free = ~used
        ok = free[:, None] & free[None, :] & np.triu(np.ones_like(gain, dtype=bool), 1)
        i, j = np.unravel_index(np.argmax(np.where(ok, gain, -np.inf)), gain.shape)
        return int(i), int(j)


def _gains(cov: np.ndarray, theta: np.ndarray, nu: float, objective: str) -> np.ndarray:
    """Matrix of each pairing's expected gain under `objective` (symmetric, nats^2 scale).

    For u = e_i - e_j and w the pair's information (two games), the rank-one update takes
    S u (S u)^T w / (1 + w u^T S u) off the centred covariance S; its weighted trace over the
    roster is w (G_ii + G_jj - 2 G_ij) / (1 + w var(theta_i - theta_j)) with G = S V S.
    """
    var = np.diag(cov)
    w = 2 * game_information(theta[:, None] - theta[None, :], nu)
    if objective == "fisher":
        return w * (var[:, None] + var[None, :])
    g = cov @ (var[:, None] * cov) if objective == "weighted" else cov @ cov
    spread = np.diag(g)[:, None] + np.diag(g)[None, :] - 2 * g
    diff_var = var[:, None] + var[None, :] - 2 * cov
    return w * spread / (1 + w * diff_var)


def _model_covariance(
    games: pd.DataFrame, roster: list[str], elo: pd.Series, nu: float
) -> tuple[np.ndarray, np.ndarray]:
    """(roster elo, roster block of the centred inverse Fisher information) from a fit."""
    labels = elo.index.append(pd.Index(roster).difference(elo.index, sort=False))
    theta = elo.reindex(labels, fill_value=0.0).to_numpy() / ELO_PER_NAT
    m = len(labels)
    i, j = labels.get_indexer(games["blue"]), labels.get_indexer(games["yellow"])
    info = game_information(theta[i] - theta[j], nu)
    # each game adds info * u u^T, u = e_i - e_j; the prior's virtual games add to the diagonal
    flat = np.concatenate([i * m + i, j * m + j, i * m + j, j * m + i])
    hess = np.bincount(flat, weights=np.concatenate([info, info, -info, -info]), minlength=m * m)
    hess = hess.reshape(m, m) + np.diag(PRIOR_GAMES * game_information(theta, nu))
    centre = np.eye(m) - 1 / m
    cov = centre @ np.linalg.inv(hess) @ centre
    rows = labels.get_indexer(roster)
    return theta[rows] * ELO_PER_NAT, cov[np.ix_(rows, rows)]
