"""Ratings from finished matches: win/draw/loss tables, Davidson (Bradley–Terry with draws)
maximum likelihood with a bootstrap, OpenSkill, and head-to-head matrices.

Every function takes a "games" DataFrame with one row per finished match and the columns
`blue`, `yellow` (agent labels), `goals_blue`, `goals_yellow` (int) and `points_blue` (1 blue
won, 0.5 draw, 0 yellow won; forfeits already folded in). Optional columns: `pair` (games that
share a pair id are the two colour-swapped games between the same agents on the same seed) and
`order` (chronological order, used by the sequential OpenSkill update).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from statistics import NormalDist

import numpy as np
import pandas as pd
from openskill.models import PlackettLuce, PlackettLuceRating

# wilson_interval lives beside the other interval helpers; it is part of this module's API too
from analytics.repeats import distinct_share, effective_games, resampling_units
from analytics.stats import validate_games, wilson_interval

logger = logging.getLogger(__name__)

# Elo points per natural-log unit of strength: elo = 400 * log10(g) = ELO_PER_NAT * ln(g)
ELO_PER_NAT = 400.0 / math.log(10.0)
_TOL = 1e-9
_MAX_ITER = 200
# (index i, index j, points of i, draw indicator, weight), one entry per (possibly virtual) game
_Data = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class ConvergenceError(RuntimeError):
    """The Davidson maximum-likelihood iteration did not converge."""


def _long_form(games: pd.DataFrame) -> pd.DataFrame:
    """One row per (game, side): agent, opponent, points, goals_for, goals_against."""
    points = games["points_blue"].astype(float).to_numpy()
    gb = games["goals_blue"].astype(int).to_numpy()
    gy = games["goals_yellow"].astype(int).to_numpy()
    blue = pd.DataFrame(
        {"agent": games["blue"].to_numpy(), "opponent": games["yellow"].to_numpy()}
        | {"points": points, "goals_for": gb, "goals_against": gy}
    )
    yellow = pd.DataFrame(
        {"agent": games["yellow"].to_numpy(), "opponent": games["blue"].to_numpy()}
        | {"points": 1.0 - points, "goals_for": gy, "goals_against": gb}
    )
    return pd.concat([blue, yellow], ignore_index=True)


def wdl_table(games: pd.DataFrame) -> pd.DataFrame:
    """Per-agent record over both colours, indexed by agent (sorted by label).

    Columns: games, wins, draws, losses, points (sum), score (points / games), win_rate,
    win_low / win_high (95% Wilson interval on the win rate, over the agent's distinct games
    where a `game` column says which repeat: `analytics.repeats`), goals_for, goals_against,
    goal_diff.
    """
    validate_games(games)
    long = _long_form(games)
    for name, value in (("win", 1.0), ("draw", 0.5), ("loss", 0.0)):
        long[name] = (long["points"] == value).astype(int)
    table = long.groupby("agent").agg(
        games=("points", "size"),
        wins=("win", "sum"),
        draws=("draw", "sum"),
        losses=("loss", "sum"),
        points=("points", "sum"),
        goals_for=("goals_for", "sum"),
        goals_against=("goals_against", "sum"),
    )
    table["score"] = table["points"] / table["games"]
    table["win_rate"] = table["wins"] / table["games"]
    distinct = pd.Series({a: effective_games(games, a) for a in table.index})
    bounds = [
        wilson_interval(*distinct_share(w, n, k))
        for w, n, k in zip(table["wins"], table["games"], distinct[table.index], strict=True)
    ]
    table["win_low"] = [lo for lo, _ in bounds]
    table["win_high"] = [hi for _, hi in bounds]
    table["goal_diff"] = table["goals_for"] - table["goals_against"]
    columns = ["games", "wins", "draws", "losses", "points", "score", "win_rate"]
    columns += ["win_low", "win_high", "goals_for", "goals_against", "goal_diff"]
    table = table[columns].sort_index()
    table.index.name = "agent"
    return table


def head_to_head(games: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Square agent-by-opponent matrices over both colours: (mean points, total goal diff).

    Entry [row, column] is from the row agent's side. Cells where the two never met, and the
    diagonal, are NaN in both matrices, so a renderer can tell "never met" from "level".
    """
    validate_games(games)
    long = _long_form(games)
    long["goal_diff"] = long["goals_for"] - long["goals_against"]
    agents = sorted(set(long["agent"]))
    frames = []
    for value, how in (("points", "mean"), ("goal_diff", "sum")):
        matrix = long.pivot_table(index="agent", columns="opponent", values=value, aggfunc=how)
        matrix = matrix.reindex(index=agents, columns=agents).astype(float)
        matrix.index.name, matrix.columns.name = "agent", "opponent"
        frames.append(matrix)
    return frames[0], frames[1]


@dataclasses.dataclass(frozen=True, slots=True)
class _Encoded:
    """Games as integer index arrays; the virtual prior opponent has index len(agents)."""

    agents: list[str]
    i: np.ndarray
    j: np.ndarray
    points_i: np.ndarray
    draw: np.ndarray


def _encode(games: pd.DataFrame) -> _Encoded:
    agents = sorted(set(games["blue"]) | set(games["yellow"]))
    index = {a: k for k, a in enumerate(agents)}
    points = games["points_blue"].astype(float).to_numpy()
    return _Encoded(
        agents=agents,
        i=games["blue"].map(index).to_numpy(dtype=np.intp),
        j=games["yellow"].map(index).to_numpy(dtype=np.intp),
        points_i=points,
        draw=(points == 0.5).astype(float),
    )


def _with_prior(enc: _Encoded, weights: np.ndarray, prior_games: float) -> _Data:
    """Append `prior_games` virtual games of every agent against the virtual 0-Elo opponent.

    Each virtual game is worth half a point, split as a quarter win, half a draw and a quarter
    loss. Pure virtual draws would not do: after a lone win of A over B the likelihood keeps
    growing as A's rating and nu grow together; the virtual wins and losses pin both.
    """
    n = len(enc.agents)
    if prior_games <= 0:
        return enc.i, enc.j, enc.points_i, enc.draw, weights
    agents, virtual = np.tile(np.arange(n), 3), np.full(3 * n, n)
    pts = np.repeat([1.0, 0.5, 0.0], n)
    share = np.repeat([0.25, 0.5, 0.25], n) * float(prior_games)
    return (
        np.concatenate([enc.i, agents]),
        np.concatenate([enc.j, virtual]),
        np.concatenate([enc.points_i, pts]),
        np.concatenate([enc.draw, (pts == 0.5).astype(float)]),
        np.concatenate([weights, share]),
    )


def _check_identifiable(enc: _Encoded, weights: np.ndarray) -> None:
    """Without a prior, raise ValueError when the maximum-likelihood estimate is not finite.

    The estimate is finite unless some direction (d theta, d log nu = f) never lowers any
    observed outcome's log-probability. Per game that means: i beat j needs
    d_i - d_j >= max(0, 2f); a draw needs |d_i - d_j| <= 2f. f < 0 works iff there are no
    draws, f = 0 iff the "scored against" graph is not strongly connected, and f > 0 iff the
    difference constraints d_j - d_i <= -1 (wins, f = 1/2) and |d_i - d_j| <= 1 (draws) are
    feasible, i.e. their constraint graph has no negative cycle.
    """
    live = weights > 0
    i, j, pts = enc.i[live], enc.j[live], enc.points_i[live]
    if np.all(pts == 0.5):
        raise ValueError("only draws and prior_games=0: the draw parameter would be infinite")
    n = len(enc.agents)
    scored = np.zeros((n, n), dtype=bool)  # r -> c when r took points off c
    scored[i[pts > 0], j[pts > 0]] = True
    scored[j[pts < 1], i[pts < 1]] = True
    # constraint graph: edge u -> v of weight w stands for d_v - d_u <= w
    bound = np.full((n, n), np.inf)
    bound[scored] = 1.0
    winner = np.where(pts == 1, i, j)[pts != 0.5]
    loser = np.where(pts == 1, j, i)[pts != 0.5]
    bound[winner, loser] = -1.0
    for k in range(n):  # Floyd-Warshall; a negative diagonal means a negative cycle
        bound = np.minimum(bound, bound[:, k : k + 1] + bound[k : k + 1, :])
    if not (_reaches_all(scored) and _reaches_all(scored.T)) or np.all(np.diag(bound) >= 0):
        raise ValueError(
            "with prior_games=0 the maximum-likelihood ratings are infinite (e.g. an agent "
            "that never lost); use prior_games > 0"
        )
    if not np.any(pts == 0.5):
        raise ValueError("no draws and prior_games=0: the draw parameter would be 0")


def _reaches_all(adjacency: np.ndarray) -> bool:
    seen = np.zeros(len(adjacency), dtype=bool)
    seen[0] = True
    frontier = seen.copy()
    while frontier.any():
        frontier = adjacency[frontier].any(axis=0) & ~seen
        seen |= frontier
    return bool(seen.all())


def _per_game(x: np.ndarray, data: _Data) -> tuple[np.ndarray, ...]:
    """Per game g of `data`, unweighted: (idx, log P, score, E[f], (p_i, p_j, p_d)).

    idx[:, g] are the coordinates the game touches (theta_i, theta_j, log nu); with
    a = theta_i, b = theta_j, c = log nu + (a + b) / 2 and D = e^a + e^b + e^c the outcome's
    feature vector is f = (points_i, 1 - points_i, draw) and log P = f . (a, b, log nu) - log D.
    score[:, g] = f - E[f], the gradient of log P over those three coordinates.
    """
    i, j, pts, draw, _ = data
    phi_idx = len(x) - 1
    a, b = x[i], x[j]
    c = x[phi_idx] + 0.5 * (a + b)
    top = np.maximum(np.maximum(a, b), c)
    ea, eb, ec = np.exp(a - top), np.exp(b - top), np.exp(c - top)
    total = ea + eb + ec
    p_i, p_j, p_d = ea / total, eb / total, ec / total
    logp = pts * a + (1 - pts) * b + draw * x[phi_idx] - top - np.log(total)
    idx = np.stack([i, j, np.full_like(i, phi_idx)])
    # E[f] under the outcome distribution: a draw has f = (1/2, 1/2, 1)
    mean = np.stack([p_i + p_d / 2, p_j + p_d / 2, p_d])
    score = np.stack([pts, 1 - pts, draw]) - mean
    return idx, logp, score, mean, (p_i, p_j, p_d)


def _loglik(x: np.ndarray, data: _Data, *, derivatives: bool = False) -> tuple:
    """Davidson log-likelihood at x = (log-gammas of agents and virtual opponent, log-nu):
    (ll,), or (ll, gradient, Hessian) with `derivatives` (`_per_game` has the formulas)."""
    w = data[4]
    idx, logp, score, mean, (p_i, p_j, p_d) = _per_game(x, data)
    ll = float(np.sum(w * logp))
    if not derivatives:
        return (ll,)
    dim = len(x)
    grad = np.bincount(idx.ravel(), weights=(w * score).ravel(), minlength=dim)
    # log D is a log-sum-exp, so its Hessian is the covariance of the feature vector
    q = p_d / 4
    second = np.array([[p_i + q, q, 2 * q], [q, p_j + q, 2 * q], [2 * q, 2 * q, p_d]])
    cov = second - mean[:, None, :] * mean[None, :, :]
    flat = idx[:, None, :] * dim + idx[None, :, :]
    hess = np.bincount(flat.ravel(), weights=(-w * cov).ravel(), minlength=dim * dim)
    return ll, grad, hess.reshape(dim, dim)


def _newton(data: _Data, x0: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Maximise the concave log-likelihood over the `free` coordinates (Newton + backtracking)."""
    x = x0.copy()
    ll, grad, hess = _loglik(x, data, derivatives=True)
    for _ in range(_MAX_ITER):
        try:
            step = np.linalg.solve(-hess[np.ix_(free, free)], grad[free])
        except np.linalg.LinAlgError as exc:
            raise ConvergenceError("Davidson fit: singular Hessian") from exc
        slope = float(grad[free] @ step)
        t = 1.0
        for _ in range(60):
            trial = x.copy()
            trial[free] += t * step
            (ll_trial,) = _loglik(trial, data)
            # Armijo condition, with slack for rounding once the increase is at machine level
            if ll_trial >= ll + 1e-4 * t * slope - 1e-12 * abs(ll):
                break
            t /= 2
        else:
            raise ConvergenceError("Davidson fit: line search found no ascent step")
        x = trial
        if np.max(np.abs(t * step)) < _TOL:
            return x
        ll, grad, hess = _loglik(x, data, derivatives=True)
    raise ConvergenceError(f"Davidson fit did not converge in {_MAX_ITER} Newton steps")


def _solve(enc: _Encoded, weights: np.ndarray, prior_games: float) -> tuple[np.ndarray, np.ndarray]:
    """Fit on weighted games: (the maximiser x, the mask of the coordinates that were free)."""
    if prior_games <= 0:
        _check_identifiable(enc, weights)
    n = len(enc.agents)
    data = _with_prior(enc, weights, prior_games)
    draw_rate = float(np.sum(data[4] * data[3]) / np.sum(data[4]))
    x0 = np.zeros(n + 2)
    # start from the nu that matches the draw rate between equals: P(draw) = nu / (2 + nu)
    x0[-1] = math.log(max(2 * draw_rate / (1 - draw_rate), 1e-6))
    free = np.ones(n + 2, dtype=bool)
    free[n] = False  # the virtual opponent is pinned at 0 Elo
    if prior_games <= 0:
        free[0] = False  # without the anchor, pin one agent; ratings are centred afterwards
    return _newton(data, x0, free), free


def _fit_arrays(
    enc: _Encoded, weights: np.ndarray, prior_games: float
) -> tuple[np.ndarray, float, float]:
    """Fit on weighted games; return (centred elo array, nu, log-likelihood of real games)."""
    x, _ = _solve(enc, weights, prior_games)
    (ll,) = _loglik(x, (enc.i, enc.j, enc.points_i, enc.draw, weights))
    return _centred_elo(x, enc), math.exp(x[-1]), ll


@dataclasses.dataclass(frozen=True)
class DavidsonFit:
    """A fitted Davidson model: Elo ratings (mean 0) and the draw parameter nu."""

    elo: pd.Series
    draw_nu: float
    log_likelihood: float
    prior_games: float = 1.0

    def probabilities(self, a: str, b: str) -> tuple[float, float, float]:
        """(P(a wins), P(draw), P(b wins)) for a game between agents a and b."""
        half = (self.elo[a] - self.elo[b]) / (2 * ELO_PER_NAT)
        # divide numerator and denominator by sqrt(g_a g_b): g_a -> e^half, g_b -> e^-half
        ga, gb = math.exp(half), math.exp(-half)
        total = ga + gb + self.draw_nu
        return ga / total, self.draw_nu / total, gb / total

    def expected_score(self, a: str, b: str) -> float:
        """Expected points of agent a against agent b (win 1, draw 0.5)."""
        win, draw, _ = self.probabilities(a, b)
        return win + draw / 2


def fit_davidson(games: pd.DataFrame, *, prior_games: float = 1.0) -> DavidsonFit:
    """Maximum-likelihood Davidson (1970) ratings from all games at once (order-independent).

    Model: P(i beats j) = g_i / (g_i + g_j + nu sqrt(g_i g_j)), P(draw) = nu sqrt(g_i g_j) over
    the same denominator; elo_i = 400 log10(g_i), centred to mean 0.

    The weak prior adds, for every agent, `prior_games` virtual games against a virtual 0-Elo
    opponent, each scored as a draw (half a point; fitted as a quarter win, half a draw and a
    quarter loss so that it anchors nu as well as the ratings). It keeps an unbeaten agent
    finite and shrinks ratings towards 0 by about as much as that many drawn games would. The
    virtual games enter the fit but not `log_likelihood`, which covers the real games only.
    With `prior_games=0` the plain MLE is fitted, and a record that makes it infinite (a
    perfect record, no draws, only draws) raises ValueError. Raises ConvergenceError if
    Newton's method does not converge to 1e-9.
    """
    enc, x, _ = _fit_games(games, prior_games)
    (ll,) = _loglik(x, (enc.i, enc.j, enc.points_i, enc.draw, np.ones(len(enc.i))))
    series = pd.Series(_centred_elo(x, enc), index=pd.Index(enc.agents, name="agent"), name="elo")
    nu = math.exp(x[-1])
    return DavidsonFit(elo=series, draw_nu=nu, log_likelihood=ll, prior_games=float(prior_games))


def _fit_games(games: pd.DataFrame, prior_games: float) -> tuple[_Encoded, np.ndarray, np.ndarray]:
    """Validate and fit the games, unweighted: (encoding, maximiser x, free-coordinate mask)."""
    validate_games(games, require_games=True)
    if prior_games < 0:
        raise ValueError(f"prior_games must be >= 0, got {prior_games}")
    enc = _encode(games)
    x, free = _solve(enc, np.ones(len(enc.i)), prior_games)
    return enc, x, free


def _centred_elo(x: np.ndarray, enc: _Encoded) -> np.ndarray:
    elo = ELO_PER_NAT * x[: len(enc.agents)]
    return elo - elo.mean()


def davidson_ratings(
    games: pd.DataFrame,
    *,
    n_boot: int = 200,
    seed: int = 0,
    confidence: float = 0.95,
    prior_games: float = 1.0,
) -> pd.DataFrame:
    """Davidson Elo with percentile-bootstrap intervals, sorted by elo descending.

    Columns: elo, elo_low, elo_high, games. Each replicate resamples matches with replacement;
    where a `pair` column exists, whole colour-swapped pairs are resampled together, and with a
    `game` column (content ids) the pairs that played out identically are one unit
    (`analytics.repeats.resampling_units`). Replicates
    with no finite estimate (possible only with prior_games=0) are dropped from the interval.
    """
    fit = fit_davidson(games, prior_games=prior_games)
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    _check_confidence(confidence)
    enc = _encode(games)
    units = resampling_units(games)
    n_units = int(units.max()) + 1
    rng = np.random.default_rng(seed)
    boot = np.full((n_boot, len(enc.agents)), np.nan)
    for r in range(n_boot):
        weights = np.bincount(rng.integers(0, n_units, n_units), minlength=n_units)[units]
        try:
            boot[r] = _fit_arrays(enc, weights.astype(float), prior_games)[0]
        except (ValueError, ConvergenceError):
            continue
    failed = int(np.isnan(boot[:, 0]).sum())
    if failed:
        logger.warning("davidson_ratings: %d of %d bootstrap fits had no estimate", failed, n_boot)
    tail = (1 - confidence) / 2
    low = high = np.full(len(enc.agents), np.nan)
    if failed < n_boot:
        low, high = np.nanquantile(boot, [tail, 1 - tail], axis=0)
    return _ratings_table(games, fit.elo, low, high)


def davidson_analytic(
    games: pd.DataFrame, *, confidence: float = 0.95, prior_games: float = 1.0
) -> pd.DataFrame:
    """`davidson_ratings` without the bootstrap: the same table (columns elo, elo_low,
    elo_high, games; sorted by elo descending) and the same `fit_davidson` point estimates, with
    normal intervals elo +- z SE from the curvature of the log-likelihood at its maximum.

    One Newton fit and O(games) array work instead of one fit per replicate, for a board that
    is refitted every few seconds; the bootstrap stays the reference for the final board.

    SE comes from the cluster-robust sandwich H^-1 M H^-1. H is the Hessian of the penalised
    log-likelihood (the virtual prior games included) at the fit. M = K/(K-1) sum_u g_u g_u^T
    sums, over the K resampling units u of `analytics.repeats.resampling_units`, the outer
    products of g_u, the summed score contributions of the real games in unit u. The inverse
    Hessian alone would treat every row as an independent game; the sandwich is the analytic
    counterpart of the cluster bootstrap, so a colour-swapped pair counts as one unit and twenty
    identical repeats as one game, as they count in `davidson_ratings`. Ratings are centred,
    so an agent's variance is c^T Sigma c with c = e_k - 1/n over the agents; pinned
    coordinates (the virtual opponent, and agent 0 when prior_games=0) have none. Where H is
    singular the bounds are NaN. Raises as `fit_davidson` does.
    """
    _check_confidence(confidence)
    enc, x, free = _fit_games(games, prior_games)
    elo = _centred_elo(x, enc)
    se = _sandwich_se(enc, x, free, units=resampling_units(games), prior_games=prior_games)
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    index = pd.Index(enc.agents, name="agent")
    return _ratings_table(games, pd.Series(elo, index=index), elo - z * se, elo + z * se)


def _sandwich_se(
    enc: _Encoded, x: np.ndarray, free: np.ndarray, *, units: np.ndarray, prior_games: float
) -> np.ndarray:
    """Cluster-robust standard error of each centred elo (see `davidson_analytic`)."""
    n, dim = len(enc.agents), len(x)
    real = (enc.i, enc.j, enc.points_i, enc.draw, np.ones(len(enc.i)))
    _, _, hess = _loglik(x, _with_prior(enc, real[4], prior_games), derivatives=True)
    info = -hess[np.ix_(free, free)]
    eigval, eigvec = np.linalg.eigh(info)
    if not np.all(np.isfinite(eigval)) or eigval.min() <= 1e-12 * max(eigval.max(), 0.0):
        return np.full(n, np.nan)
    bread = (eigvec / eigval) @ eigvec.T
    idx, _, score, *_ = _per_game(x, real)
    k = int(units.max()) + 1
    flat = (units * dim + idx).ravel()  # bin (unit, coordinate): row u of per_unit is g_u
    per_unit = np.bincount(flat, weights=score.ravel(), minlength=k * dim).reshape(k, dim)
    per_unit = per_unit[:, free]
    meat = per_unit.T @ per_unit * (k / (k - 1) if k > 1 else 1.0)
    cov = np.zeros((dim, dim))
    cov[np.ix_(free, free)] = bread @ meat @ bread
    centre = np.eye(n) - 1.0 / n  # row k: e_k - 1/n
    var = np.einsum("ka,ab,kb->k", centre, cov[:n, :n], centre)
    return ELO_PER_NAT * np.sqrt(np.maximum(var, 0.0))


def _check_confidence(confidence: float) -> None:
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def _ratings_table(
    games: pd.DataFrame, elo: pd.Series, low: np.ndarray, high: np.ndarray
) -> pd.DataFrame:
    """The Davidson table: elo, elo_low, elo_high, games (both colours), by elo descending."""
    played = pd.concat([games["blue"], games["yellow"]]).value_counts()
    table = pd.DataFrame({"elo": elo, "elo_low": low, "elo_high": high}, index=elo.index)
    table["games"] = played.reindex(table.index).astype(int)
    return table.sort_values("elo", ascending=False, kind="stable")


def openskill_ratings(games: pd.DataFrame, *, model: PlackettLuce | None = None) -> pd.DataFrame:
    """Sequential OpenSkill (Plackett–Luce by default) ratings, sorted by ordinal descending.

    Games are processed by the `order` column when present, else in row order; a draw is a tie
    in ranks. Columns: mu, sigma, ordinal (mu - 3 sigma), games.
    """
    validate_games(games)
    model = model if model is not None else PlackettLuce()
    if "order" in games.columns:
        games = games.sort_values("order", kind="stable")
    ratings: dict[str, PlackettLuceRating] = {}
    played: dict[str, int] = {}
    columns = ("blue", "yellow", "points_blue")
    for blue, yellow, points in games[list(columns)].itertuples(index=False):
        for agent in (blue, yellow):
            ratings.setdefault(agent, model.rating(name=str(agent)))
            played[agent] = played.get(agent, 0) + 1
        # ranks: lower is better, equal ranks are a tie
        ranks = [0.0, 0.0] if points == 0.5 else ([0.0, 1.0] if points == 1.0 else [1.0, 0.0])
        [[ratings[blue]], [ratings[yellow]]] = model.rate(
            [[ratings[blue]], [ratings[yellow]]], ranks=ranks
        )
    rows = {
        agent: {"mu": r.mu, "sigma": r.sigma, "ordinal": r.mu - 3 * r.sigma}
        for agent, r in ratings.items()
    }
    table = pd.DataFrame.from_dict(
        rows, orient="index", columns=["mu", "sigma", "ordinal"], dtype=float
    )
    table["games"] = pd.Series(played, dtype=int)
    table.index.name = "agent"
    return table.sort_values("ordinal", ascending=False, kind="stable")
