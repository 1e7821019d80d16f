"""docs/results.md and its figures from the experiments of `league.experiments`.

Every number in the document is computed here from the recorded games; the paper's figures
stand beside ours, quoted from ../shared/reference/phrl-paper.md (section III).
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from league.experiments import (
    PREDICTORS,
    RQ2_CHECKPOINTS,
    CoachPredictions,
    Gauntlet,
    PaperSetup,
    accuracy_ci,
    pooled,
    wdl_cells,
)

PAPER_RQ1 = {"wdl": "26 / 11 / 13 (52 % / 22 % / 26 %)", "possession": ("70.25 %", "17.14 %"),
             "passes": ("14.32", "not given"), "interceptions": ("no significant difference",) * 2,
             "goals": ("more than MATD3 (Fig. 2a)", "")}  # fmt: skip
PAPER_RQ3 = {"SPPN": ("2.40 ± 1.78 : 1.48 ± 1.05", "0.70 ± 0.06", "0.85 ± 0.04"),
             "NN": ("2.15 ± 1.22 : 1.55 ± 1.31", "0.59 ± 0.06", "0.80 ± 0.05"),
             "RN": ("1.85 ± 1.35 : 2.15 ± 1.39", "0.06 ± 0.11", "0.12 ± 0.06"),
             "SPPN+decel": ("not in the paper",) * 3}  # fmt: skip


# the column of each of `league.experiments.PREDICTORS` in the RQ3 table
PREDICTOR_NAMES = {"coach": "coach (ours)", "persistence": "persistence",
                   "decel": "constant deceleration"}  # fmt: skip


def _interval(stats: tuple[float, float, float], fmt: str = "{:.2f}") -> str:
    mean, lo, hi = (fmt.format(v) for v in stats)
    return f"{mean} [{lo}, {hi}]"


def _rq3_lines(rq3: dict[str, CoachPredictions], n: int) -> list[str]:
    """The RQ3 section: the score table, the accuracy table (each coach beside the baselines
    on its own pairs, with intervals over matches) and what the accuracies say. One training
    seed: the first P-HRL seed's controllers with each coach, against the first MATD3 seed."""
    t_p = " / ".join(str(t) for t in sorted({r.t_p for r in rq3.values()}))
    lines = ["## RQ3 (Table II): the coach's contribution, against MATD3", "",
             "Score: goals per match, mean ± standard deviation.", "",
             "| coach | score : opponent (ours) | score : opponent (paper) |",
             "| --- | --- | --- |"]  # fmt: skip
    for coach, r in rq3.items():
        ours, theirs = r.games.kpis["goals"], r.games.opponent_kpis["goals"]
        lines.append(f"| {coach} | {ours.mean():.2f} ± {ours.std():.2f} : {theirs.mean():.2f} "
                     f"± {theirs.std():.2f} | {PAPER_RQ3[coach][0]} |")  # fmt: skip
    lines += ["", f"Accuracy: the prediction of the zone (6 x 6) the ball is in T_p = {t_p} steps "
              f"later, made every T_p steps of {n} further games per coach against MATD3 "
              "(matches: those the pairs came from), beside two baselines on the same pairs: "
              "persistence (the ball stays in its zone) and constant deceleration (the ball "
              "rolls on along its velocity, slowing as the arena's ball does); each ranks its "
              "point's zone first and the zone nearest that point second. Intervals: 95 %, "
              "percentile bootstrap over whole matches (the pairs of one match are correlated), "
              "the same resampled matches for every predictor.",
              "", "| coach | matches | pairs | accuracy | "
              + " | ".join(PREDICTOR_NAMES[p] for p in PREDICTORS) + " | coach (paper) |",
              "| --- | ---: | ---: | --- |" + " --- |" * (len(PREDICTORS) + 1)]  # fmt: skip
    for coach, r in rq3.items():
        for k in (1, 2):
            cells = " | ".join(_interval(r.accuracy(p, k)) for p in PREDICTORS)
            lines.append(f"| {coach} | {r.matches} | {r.pairs} | top-{k} | {cells} | "
                         f"{PAPER_RQ3[coach][k]} |")  # fmt: skip
    lines += ["", "The coach against the better baseline on its pairs (by point estimate), as the "
              "difference of their accuracies with its interval over the same resampled "
              "matches:", ""]  # fmt: skip
    lines += [_versus_baseline(coach, r, k) for coach, r in rq3.items() for k in (1, 2)]
    return lines


def _versus_baseline(coach: str, r: CoachPredictions, k: int) -> str:
    """One line: the coach's top-k accuracy minus the better baseline's, and what it says."""
    best = max(PREDICTORS[1:], key=lambda p: r.accuracy(p, k)[0])
    own, base = r.accuracy("coach", k)[0], r.accuracy(best, k)[0]
    diff = r.hits("coach", k).astype(np.float64) - r.hits(best, k)
    stats = accuracy_ci(diff, r.episodes)
    if stats[1] > 0:
        verdict = "the coach predicts better"
    elif stats[2] < 0:
        verdict = "the baseline predicts better"
    else:
        verdict = "no clear difference (the interval holds 0)"
    return (f"- {coach}, top-{k}: {own:.2f} against {base:.2f} for {PREDICTOR_NAMES[best]}, "
            f"{_interval(stats, '{:+.2f}')}: {verdict}.")  # fmt: skip


def _plot_rq1(rq1: list[Gauntlet], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(13, 3.2))
    for ax, kpi in zip(axes, ("goals", "possession", "passes", "interceptions"), strict=True):
        for key, label in ((kpi, "P-HRL"), (f"opponent_{kpi}", "MATD3")):
            values = np.concatenate([g.per_match(key) for g in rq1])
            ax.hist(values, bins=12, alpha=0.55, label=label)
        ax.set_title(f"{kpi} per match")
    axes[0].legend()
    fig.suptitle(f"all {len(rq1)} seed pairs' games", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_rq2(results: dict[str, dict[int, list[Gauntlet]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(RQ2_CHECKPOINTS), figsize=(12, 3.4), sharey=True)
    for ax, n in zip(axes, RQ2_CHECKPOINTS, strict=True):
        for method, by_n in results.items():
            diff = np.sort(np.concatenate([g.goal_diff for g in by_n[n]]))
            ax.step(diff, np.arange(1, len(diff) + 1) / len(diff), where="post", label=method)
        ax.set_title(f"after {n} matches")
        ax.set_xlabel("goal difference vs MADDPG")
    axes[0].set_ylabel("CDF (all seeds' games)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _rate_cells(gauntlets: list[Gauntlet]) -> str:
    """Pooled W / D / L: counts, and each rate with its interval over seeds and pairs."""
    cells = []
    for key in ("win", "draw", "loss"):
        count = int(sum(g.per_match(key).sum() for g in gauntlets))
        rate, lo, hi = pooled(gauntlets, key)
        cells.append(f"{count} ({rate:.0%} [{lo:.0%}, {hi:.0%}])")
    return " / ".join(cells)


def _rq1_lines(rq1: list[Gauntlet], n: int) -> list[str]:
    """The RQ1 section: each seed pair's games, then all of them pooled."""
    lines = ["## RQ1: P-HRL against MATD3", "",
             f"{len(rq1)} training seeds of each method, P-HRL's seed i against MATD3's seed i, "
             f"{n} games a pair. Per seed pair the interval is over its colour-swapped pairs; "
             "pooled, over the seeds and their pairs.", "",
             "| seed pair | P-HRL | MATD3 | distinct games | W / D / L | goal difference per "
             "match |", "| ---: | --- | --- | ---: | --- | --- |"]  # fmt: skip
    for i, g in enumerate(rq1):
        diff = _interval(pooled([g], "goal_diff"), "{:+.2f}")
        lines.append(f"| {i} | `{g.label}` | `{g.opponent}` | {g.distinct} | "
                     f"{wdl_cells(g.table)} | {diff} |")  # fmt: skip
    lines += ["", "Pooled over the seed pairs:", "",
              "| | P-HRL (ours) | MATD3 (ours) | P-HRL (paper) | MATD3 (paper) |",
              "| --- | --- | --- | --- | --- |",
              f"| W / D / L | {_rate_cells(rq1)} | | {PAPER_RQ1['wdl']} | |",
              f"| goal difference per match | {_interval(pooled(rq1, 'goal_diff'), '{:+.2f}')} | "
              "| | |"]  # fmt: skip
    for kpi, fmt, scale, unit in (("goals", "{:.2f}", 1.0, ""), ("possession", "{:.1f}", 100.0,
                                  " %"), ("passes", "{:.2f}", 1.0, ""),
                                  ("interceptions", "{:.2f}", 1.0, "")):  # fmt: skip
        ours, theirs = (_interval(tuple(v * scale for v in pooled(rq1, key)), fmt) + unit
                        for key in (kpi, f"opponent_{kpi}"))  # fmt: skip
        paper = PAPER_RQ1[kpi]
        lines.append(f"| {kpi} per match | {ours} | {theirs} | {paper[0]} | {paper[1]} |")
    return [*lines, "", "![RQ1 KPIs per match](results/rq1-kpis.png)"]


def _rq2_lines(rq2: dict[str, dict[int, list[Gauntlet]]], n: int) -> list[str]:
    seeds = len(next(iter(next(iter(rq2.values())).values())))
    lines = ["## RQ2: adapting to a new opponent (MADDPG)", "",
             "P-HRL trains only its coach on the matches against MADDPG (`vsss train "
             "phrl-adapt`); MATD3 resumes its whole training run against the MADDPG bundle, "
             "2000 env steps per match, its replay buffer refilled. Each checkpoint of each of "
             f"the {seeds} training seeds is then evaluated over {n} games against MADDPG.", "",
             "| method | after matches | W / D / L (all seeds) | goal difference per seed | "
             "pooled goal difference per match |", "| --- | ---: | --- | --- | --- |"]  # fmt: skip
    for method, by_n in rq2.items():
        for k in RQ2_CHECKPOINTS:
            games = by_n[k]
            per_seed = ", ".join(f"{g.goal_diff.mean():+.2f}" for g in games)
            lines.append(f"| {method} | {k} | {_rate_cells(games)} | {per_seed} | "
                         f"{_interval(pooled(games, 'goal_diff'), '{:+.2f}')} |")  # fmt: skip
    return [*lines, "", "![RQ2 goal difference CDFs](results/rq2-goal-difference.png)", "",
            "The paper (Fig. 3a): P-HRL scores more than MATD3 and improves slightly across the "
            "checkpoints; its adapted SPPN reaches 66.17 % top-1 and 82.35 % top-2."]  # fmt: skip


def write_report(
    setup: PaperSetup,
    rq1: list[Gauntlet],
    rq2: dict[str, dict[int, list[Gauntlet]]],
    rq3: dict[str, CoachPredictions],
    out: Path,
    *,
    notes: str = "",
) -> Path:
    """Write the results document and its figures (next to it, in results/)."""
    figures = out.parent / "results"
    figures.mkdir(parents=True, exist_ok=True)
    _plot_rq1(rq1, figures / "rq1-kpis.png")
    _plot_rq2(rq2, figures / "rq2-goal-difference.png")
    n = setup.matches
    every = [*rq1, *(g for by_n in rq2.values() for gs in by_n.values() for g in gs),
             *(r.games for r in rq3.values())]  # fmt: skip
    counts = sorted({g.distinct for g in every})
    distinct = (f"all {n} in every one" if counts == [n] else
                f"from {counts[0]} to {counts[-1]} of {n}: where games repeat, the intervals "
                "are narrower than the evidence")  # fmt: skip
    lines = [
        "# The paper's experiments on our arena",
        "",
        f"Written by `vsss experiment paper --matches {n} --seed {setup.seed} --variation "
        f"{setup.variation}` on {dt.date.today().isoformat()}, with {setup.seeds} training "
        f"seed(s) of each method. Every comparison is a gauntlet tournament in the league "
        f"database ({n} games of {setup.arena.steps_per_match} steps in `match` mode under the "
        f"`{setup.variation}` variation profile, colours swapped in pairs); intervals are 95 %: "
        "Wilson for one seed's W / D / L rates, a bootstrap over colour-swapped pairs for one "
        "seed's means, a bootstrap over seeds and, within each, its pairs for figures pooled "
        "over seeds, and for the coaches' prediction accuracies a bootstrap over whole matches. "
        "The paper's figures are from its section III.",
        "",
        f"Distinct games (different trajectories) per comparison: {distinct}.",
        "",
        *_rq1_lines(rq1, n),
        "",
        *_rq2_lines(rq2, n),
        "",
        *_rq3_lines(rq3, n),
    ]
    if notes:
        lines += ["", "## Where our arena differs, and why we think it does", "", notes.strip()]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out
