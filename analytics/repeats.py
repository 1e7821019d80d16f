"""Games that repeat: two deterministic teams started the same way play the same game again,
so a pairing's matches may hold fewer distinct games than it has rows.

A games frame may carry a `game` column: a content id of each game (the league uses the
trajectory's sha256), equal for games that played out identically. The intervals here treat
the distinct games, not the rows, as the independent observations: a pairing that played one
game twenty times has the evidence of one game, and its interval says so.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

GAME_COLUMN = "game"


def _game_keys(games: pd.DataFrame) -> pd.Series:
    """A key per row: its content id, or a key of its own where there is none."""
    own = pd.Series([f"row:{k}" for k in range(len(games))], index=games.index)
    if GAME_COLUMN not in games.columns:
        return own
    return games[GAME_COLUMN].map(lambda g: f"game:{g}").where(games[GAME_COLUMN].notna(), own)


def distinct_count(games: pd.DataFrame) -> int:
    """How many distinct games the rows hold (each row counts where there is no content id)."""
    return int(_game_keys(games).nunique())


def distinct_by_pairing(games: pd.DataFrame) -> pd.DataFrame:
    """One row per pairing (the two agents in label order, both colours together): `games`,
    `distinct` and `repeated` (games - distinct), most repeated first."""
    columns = ["agent_a", "agent_b", "games", "distinct", "repeated"]
    if games.empty:
        return pd.DataFrame(columns=columns)
    first = games[["blue", "yellow"]].min(axis=1)
    second = games[["blue", "yellow"]].max(axis=1)
    keyed = pd.DataFrame({"agent_a": first, "agent_b": second, "key": _game_keys(games)})
    table = keyed.groupby(["agent_a", "agent_b"]).agg(
        games=("key", "size"), distinct=("key", "nunique")
    )
    table["repeated"] = table["games"] - table["distinct"]
    table = table.reset_index().sort_values(
        ["repeated", "agent_a", "agent_b"], ascending=[False, True, True], kind="stable"
    )
    return table[columns].reset_index(drop=True)


def resampling_units(games: pd.DataFrame) -> np.ndarray:
    """A bootstrap unit id per game, so that a replicate draws independent evidence.

    Games of one colour-swapped pair (`pair`) are one unit. With content ids (`game`), the
    pairs (or games without a pair) that played out identically are one unit too: resampling
    twenty copies of one game as twenty independent games would make its interval twenty
    times too confident.
    """
    keys = _game_keys(games)
    if "pair" in games.columns and games["pair"].notna().any():
        has_pair = games["pair"].notna()
        pairs = games.loc[has_pair, "pair"]
        if GAME_COLUMN in games.columns:  # a pair's content: its games' sorted content keys
            content = keys[has_pair].groupby(pairs).agg(lambda k: "|".join(sorted(k)))
            paired = pairs.map(content)
        else:  # no content ids: each pair is its own unit
            paired = pairs.map(lambda p: f"pair:{p}")
        keys = paired.reindex(games.index).where(has_pair, keys)
    return pd.factorize(keys)[0]


def effective_games(games: pd.DataFrame, agent: str) -> int:
    """The distinct games `agent` played (either colour)."""
    mine = games[(games["blue"] == agent) | (games["yellow"] == agent)]
    return distinct_count(mine)


def distinct_share(successes: float, n: int, distinct: int) -> tuple[float, int]:
    """(successes, trials) for a proportion's interval over `distinct` independent games: the
    rate of all `n` rows, with the evidence of the distinct games only."""
    if distinct >= n or n == 0:
        return successes, n
    return successes / n * distinct, distinct


def clustered_bootstrap_mean(
    values: np.ndarray,
    units: np.ndarray,
    *,
    rng: np.random.Generator,
    n_boot: int = 1000,
    confidence: float = 0.95,
) -> tuple[float, float, float]:
    """(mean, low, high) like `analytics.kpis.bootstrap_mean`, resampling whole units: the
    values sharing a unit id (copies of one game) are drawn together, so the interval is as
    wide as the number of distinct units justifies."""
    data = np.asarray(values, dtype=np.float64)
    ids = pd.factorize(np.asarray(units))[0]
    if data.ndim != 1 or ids.shape != data.shape:
        raise ValueError(f"need 1-d values and units of one length, got {data.shape}, {ids.shape}")
    if data.size == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(data.mean())
    k = int(ids.max()) + 1
    if k == 1:
        return mean, mean, mean
    sums = np.bincount(ids, weights=data, minlength=k)
    sizes = np.bincount(ids, minlength=k).astype(np.float64)
    draws = rng.integers(0, k, size=(n_boot, k))
    means = sums[draws].sum(axis=1) / sizes[draws].sum(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return mean, float(low), float(high)


def nested_bootstrap_mean(
    values: np.ndarray,
    outer: np.ndarray,
    inner: np.ndarray,
    *,
    rng: np.random.Generator,
    n_boot: int = 1000,
    confidence: float = 0.95,
) -> tuple[float, float, float]:
    """(mean, low, high) of values nested in two levels, such as the games of several training
    seeds: each replicate draws the outer clusters (the seeds) with replacement, then within
    each cluster drawn its inner units (colour-swapped pairs, `resampling_units`) with
    replacement, so the interval carries the variation between seeds as well as between the
    games of one seed. With one outer cluster it is `clustered_bootstrap_mean` over `inner`.
    With few clusters (three seeds) the interval is a rough one, and says so by its width."""
    data, outer, inner = (np.asarray(a) for a in (values, outer, inner))
    data = data.astype(np.float64)
    if data.ndim != 1 or outer.shape != data.shape or inner.shape != data.shape:
        raise ValueError(f"need 1-d values and outer and inner ids of one length, got "
                         f"{data.shape}, {outer.shape}, {inner.shape}")  # fmt: skip
    outer_ids = pd.factorize(outer)[0]
    inner_keys = pd.Series(list(zip(outer_ids.tolist(), inner.tolist(), strict=True)))
    if data.size == 0:
        return float("nan"), float("nan"), float("nan")
    inner_ids = pd.factorize(inner_keys)[0]
    sums = np.bincount(inner_ids, weights=data)
    sizes = np.bincount(inner_ids).astype(np.float64)
    owner = np.zeros(len(sums), dtype=np.int64)  # each inner unit's outer cluster
    owner[inner_ids] = outer_ids
    clusters = [np.flatnonzero(owner == c) for c in range(int(outer_ids.max()) + 1)]
    mean = float(data.mean())
    if len(clusters) == 1 and len(clusters[0]) == 1:
        return mean, mean, mean
    means = np.empty(n_boot)
    for b in range(n_boot):
        total, count = 0.0, 0.0
        for c in rng.integers(0, len(clusters), size=len(clusters)):
            units = clusters[c][rng.integers(0, len(clusters[c]), size=len(clusters[c]))]
            total += sums[units].sum()
            count += sizes[units].sum()
        means[b] = total / count
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return mean, float(low), float(high)
