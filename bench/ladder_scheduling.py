"""How many matches the ladder's scheduler saves over a round robin: a simulation, no physics.

    .venv/bin/python bench/ladder_scheduling.py [--seeds 5] [--agents 12] [--pairs N] [--quick]

Synthetic agents with known true Elo (N(0, 200)) play colour-swapped pairs whose games are
drawn from the Davidson model (nu 0.7: 26 % draws between equals). Two schedules get the same
budget, in rounds of `--pairs` pairs (default agents // 2: a pool of that many workers):

- `info-<objective>`: `analytics.ladder.next_pairs(games, agents, count=pairs)` after
  every round, for each objective of `analytics.ladder.OBJECTIVES` (default policy: weighted);
- `round-robin`: the circle method's rounds, cycled (`--pairs` pairs at a time), so every
  pairing meets equally often.

After every round the board is refitted with `davidson_analytic`. Printed per schedule (mean
over the seeds, each seed drawing its own true ratings):

(a) the matches (games) until every agent's 95 % interval is within +-50 Elo, per seed and
    their mean, and the mean over the seeds of the ratio info / round-robin (the target: about
    0.5); runs stop at `--max-matches` (printed `>max`: no mean, and left out of the ratio);
(b) the Spearman rank correlation of the fitted ratings with the true ones after N matches;

and the cost of one `next_pairs` call at league scale (300 agents, 6000 games).

Measured 2026-12-17 on a 2-core VM shared with other jobs, so the timing is loose (the same
call took 616 ms and 2000 ms in other runs that day); `.venv/bin/python
bench/ladder_scheduling.py --seeds 5`:

    12 agents, true Elo ~ N(0, 200), nu 0.7, 5 seeds, 6 pairs a round
    (a) matches until every 95 % interval is within +-50 Elo
    schedule            mean  ratio   per seed
    round-robin         2990   1.00    3444  1692  3468  3480  2868
    info-weighted       2542   0.87    2700  1764  3024  2592  2628
    info-variance       2580   0.89    3180  1932  2784  2352  2652
    info-fisher          nan   1.34    >max  3000  5736  3684  2460
    (b) Spearman rank correlation with the true order after N matches (mean)
    schedule           N=120   N=240   N=480   N=960
    round-robin        0.702   0.797   0.842   0.934
    info-weighted      0.853   0.867   0.888   0.937
    info-variance      0.785   0.863   0.954   0.947
    info-fisher        0.860   0.941   0.945   0.962
    next_pairs at league scale (300 agents, 6000 games, count=8): 1373 ms
    simulation wall time: 514.9 s

The default policy (weighted) needs 0.87 of round robin's matches, well short of the 0.5
target. With agents // 2 pairs a round every round is a perfect matching (no agent plays twice
in a batch), so both schedules give every agent the same number of games and the scheduler can
only choose opponents. The fisher objective (which ignores the covariances) is worse than
round robin, one seed not done by 6000 matches. With fewer pairs a round the scheduler also
chooses who plays: `--seeds 5 --pairs 3 --objectives weighted` gave round-robin 2990 (the same
games), info-weighted 2213 (per seed 2934 1812 2310 1926 2082), ratio 0.77; Spearman 0.810,
0.785, 0.908, 0.948 at N = 120, 240, 480, 960 (round robin as above).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import pandas as pd

from analytics.ladder import OBJECTIVES, next_pairs
from analytics.ratings import ELO_PER_NAT, davidson_analytic

NU = 0.7
SPREAD_ELO = 200.0
TARGET_ELO = 50.0
Schedule = Callable[[pd.DataFrame, list[str], int], list[tuple[str, str]]]


def play_pair(a: float, b: float, rng: np.random.Generator) -> tuple[float, float]:
    """Points of the first agent (blue first, yellow second) in a colour-swapped pair."""
    half = (a - b) / (2 * ELO_PER_NAT)
    win, loss = np.exp(half), np.exp(-half)
    total = win + loss + NU
    u = rng.random(2)
    points = np.where(u < win / total, 1.0, np.where(u < (win + NU) / total, 0.5, 0.0))
    return float(points[0]), float(points[1])


def round_robin_rounds(agents: list[str]) -> list[list[tuple[str, str]]]:
    """The circle method: n - 1 rounds (n even) of disjoint pairs covering every pairing."""
    seats = list(agents) + ([None] if len(agents) % 2 else [])
    rounds = []
    for _ in range(len(seats) - 1):
        half = len(seats) // 2
        pairs = [(seats[k], seats[-1 - k]) for k in range(half)]
        rounds.append([(a, b) for a, b in pairs if a is not None and b is not None])
        seats = [seats[0], seats[-1], *seats[1:-1]]
    return rounds


def frame(rows: list[tuple[str, str, float, int]]) -> pd.DataFrame:
    blue, yellow, points, pair = zip(*rows, strict=True) if rows else ((), (), (), ())
    pts = np.array(points, dtype=float)
    return pd.DataFrame(
        {
            "blue": pd.Series(blue, dtype=object),
            "yellow": pd.Series(yellow, dtype=object),
            "goals_blue": (pts == 1.0).astype(int),
            "goals_yellow": (pts == 0.0).astype(int),
            "points_blue": pts,
            "pair": list(pair),
        }
    )


def simulate(
    schedule: str,
    true_elo: dict[str, float],
    *,
    max_matches: int,
    marks: list[int],
    seed: int,
    count: int,
) -> tuple[int | None, dict[int, float]]:
    """(matches until every interval is within TARGET_ELO or None, Spearman at each mark),
    playing rounds of `count` pairs and refitting the board after every round."""
    rng = np.random.default_rng(seed)
    agents = list(true_elo)
    rounds = round_robin_rounds(agents)
    truth = pd.Series(true_elo)
    rows: list[tuple[str, str, float, int]] = []
    order = [p for r in rounds for p in r]
    reached, spearman, step = None, {}, 0
    while len(rows) < max_matches and (reached is None or len(rows) < max(marks)):
        if schedule == "round-robin":
            batch = [order[(step + k) % len(order)] for k in range(count)]
        else:
            objective = schedule.removeprefix("info-")
            batch = next_pairs(frame(rows), agents, count=count, objective=objective)
        step += count
        for a, b in batch:
            first, second = play_pair(true_elo[a], true_elo[b], rng)
            pair = len(rows) // 2
            rows += [(a, b, first, pair), (b, a, 1.0 - second, pair)]
        table = davidson_analytic(frame(rows))
        half = (table["elo_high"] - table["elo_low"]) / 2
        if reached is None and len(table) == len(agents) and (half <= TARGET_ELO).all():
            reached = len(rows)
        for mark in marks:
            if mark not in spearman and len(rows) >= mark:
                spearman[mark] = float(table["elo"].rank().corr(truth[table.index].rank()))
    return reached, spearman


def league_scale_cost(rng: np.random.Generator, *, agents: int = 300, games: int = 6000) -> float:
    """Seconds of one next_pairs call (count=8) on a league of that size (best of 3)."""
    elo = {f"a{k}": float(rng.normal(0, SPREAD_ELO)) for k in range(agents)}
    names = list(elo)
    rows = []
    for p in range(games // 2):
        a, b = rng.choice(names, 2, replace=False)
        first, second = play_pair(elo[a], elo[b], rng)
        rows += [(a, b, first, p), (b, a, 1.0 - second, p)]
    played = frame(rows)
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        next_pairs(played, names, count=8)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--agents", type=int, default=12)
    parser.add_argument("--max-matches", type=int, default=6000)
    parser.add_argument("--objectives", default=",".join(OBJECTIVES))
    parser.add_argument("--pairs", type=int, help="pairs per round (default agents // 2)")
    parser.add_argument("--quick", action="store_true", help="2 seeds, 8 agents, one objective")
    args = parser.parse_args()
    if args.quick:
        args.seeds, args.agents, args.objectives = 2, 8, OBJECTIVES[0]
    count = args.pairs or args.agents // 2
    marks = [120, 240, 480, 960]
    schedules = ["round-robin"] + [f"info-{o}" for o in args.objectives.split(",")]
    reached: dict[str, list[int | None]] = {s: [] for s in schedules}
    rho: dict[str, list[dict[int, float]]] = {s: [] for s in schedules}
    start = time.perf_counter()
    for seed in range(args.seeds):
        draw = np.random.default_rng([seed, 1])
        true_elo = {
            f"agent{k:02d}": float(x) for k, x in enumerate(draw.normal(0, SPREAD_ELO, args.agents))
        }
        for s in schedules:
            r, sp = simulate(
                s, true_elo, max_matches=args.max_matches, marks=marks, seed=seed, count=count
            )
            reached[s].append(r)
            rho[s].append(sp)
    print(
        f"{args.agents} agents, true Elo ~ N(0, {SPREAD_ELO:.0f}), nu {NU}, {args.seeds} seeds, "
        f"{count} pairs a round"
    )
    print(f"(a) matches until every 95 % interval is within +-{TARGET_ELO:.0f} Elo")
    base = reached["round-robin"]
    print(f"{'schedule':<16} {'mean':>7} {'ratio':>6}   per seed")
    for s in schedules:
        values = reached[s]
        mean = np.mean([v if v is not None else np.nan for v in values])
        ratios = [v / b if v and b else np.nan for v, b in zip(values, base, strict=True)]
        per = " ".join(f"{v if v is not None else '>max':>5}" for v in values)
        print(f"{s:<16} {mean:7.0f} {np.nanmean(ratios):6.2f}   {per}")
    print("(b) Spearman rank correlation with the true order after N matches (mean)")
    print(f"{'schedule':<16} " + " ".join(f"{f'N={m}':>7}" for m in marks))
    for s in schedules:
        cells = [np.nanmean([d.get(m, np.nan) for d in rho[s]]) for m in marks]
        print(f"{s:<16} " + " ".join(f"{c:7.3f}" for c in cells))
    sim_s = time.perf_counter() - start
    cost = league_scale_cost(np.random.default_rng(99))
    print(f"next_pairs at league scale (300 agents, 6000 games, count=8): {cost * 1e3:.0f} ms")
    print(f"simulation wall time: {sim_s:.1f} s")


if __name__ == "__main__":
    main()
