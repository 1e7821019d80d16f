"""docs/results.md and its figures from the experiments of `league.experiments`.

Every number in the document is computed here from the recorded games; the paper's figures
stand beside ours, quoted from ../shared/reference/phrl-paper.md (section III).
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import numpy as np

from league.experiments import (
    PREDICTORS,
    RQ2_CHECKPOINTS,
    CoachPredictions,
    Gauntlet,
    PaperSetup,
    accuracy_ci,
    mean_ci,
    wdl_cells,
)

PAPER_RQ1 = {"wdl": "26 / 11 / 13 (52 % / 22 % / 26 %)", "possession": ("70.25 %", "17.14 %"),
             "passes": ("14.32", "not given"), "interceptions": ("no significant difference",) * 2,
             "goals": ("more than MATD3 (Fig. 2a)", "")}  # fmt: skip
PAPER_RQ3 = {"SPPN": ("2.40 ± 1.78 : 1.48 ± 1.05", "0.70 ± 0.06", "0.85 ± 0.04"),
             "NN": ("2.15 ± 1.22 : 1.55 ± 1.31", "0.59 ± 0.06", "0.80 ± 0.05"),
             "RN": ("1.85 ± 1.35 : 2.15 ± 1.39", "0.06 ± 0.11", "0.12 ± 0.06")}  # fmt: skip


def _ci(values: Any, fmt: str = "{:.2f}", scale: float = 1.0) -> str:
    mean, lo, hi = (v * scale for v in mean_ci(np.asarray(values, dtype=np.float64)))
    return f"{fmt.format(mean)} [{fmt.format(lo)}, {fmt.format(hi)}]"


# the column of each of `league.experiments.PREDICTORS` in the RQ3 table
PREDICTOR_NAMES = {"coach": "coach (ours)", "persistence": "persistence",
                   "decel": "constant deceleration"}  # fmt: skip


def _interval(stats: tuple[float, float, float], fmt: str = "{:.2f}") -> str:
    mean, lo, hi = (fmt.format(v) for v in stats)
    return f"{mean} [{lo}, {hi}]"


def _rq3_lines(rq3: dict[str, CoachPredictions], n: int) -> list[str]:
    """The RQ3 section: the score table, the accuracy table (each coach beside the baselines
    on its own pairs, with intervals over matches) and what the accuracies say."""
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


def _plot_rq1(g: Gauntlet, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(13, 3.2))
    for ax, kpi in zip(axes, ("goals", "possession", "passes", "interceptions"), strict=True):
        for frame, label in ((g.kpis, "P-HRL"), (g.opponent_kpis, "MATD3")):
            ax.hist(frame[kpi], bins=12, alpha=0.55, label=label)
        ax.set_title(f"{kpi} per match")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_rq2(results: dict[str, dict[int, Gauntlet]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(RQ2_CHECKPOINTS), figsize=(12, 3.4), sharey=True)
    for ax, n in zip(axes, RQ2_CHECKPOINTS, strict=True):
        for method, by_n in results.items():
            diff = np.sort(by_n[n].goal_diff)
            ax.step(diff, np.arange(1, len(diff) + 1) / len(diff), where="post", label=method)
        ax.set_title(f"after {n} matches")
        ax.set_xlabel("goal difference vs MADDPG")
    axes[0].set_ylabel("CDF")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(
    setup: PaperSetup,
    rq1: Gauntlet,
    rq2: dict[str, dict[int, Gauntlet]],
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
    every = [rq1, *(g for by_n in rq2.values() for g in by_n.values()),
             *(r.games for r in rq3.values())]  # fmt: skip
    counts = sorted({g.distinct for g in every})
    distinct = (f"all {n} in every one" if counts == [n] else
                f"from {counts[0]} to {counts[-1]} of {n}: where games repeat, the intervals "
                "are narrower than the evidence")  # fmt: skip
    lines = [
        "# The paper's experiments on our arena",
        "",
        f"Written by `vsss experiment paper --matches {n} --seed {setup.seed} --variation "
        f"{setup.variation}` on {dt.date.today().isoformat()}. Every comparison is a gauntlet "
        f"tournament in the league database ({n} games of {setup.arena.steps_per_match} steps "
        f"in `match` mode under the `{setup.variation}` variation profile, colours swapped in "
        "pairs); intervals are 95 %: Wilson for W / D / L rates, bootstrap for means, and for "
        "the coaches' prediction accuracies a bootstrap over whole matches. The paper's figures "
        "are from its section III.",
        "",
        f"Distinct games (different trajectories) per comparison: {distinct}.",
        "",
        "## RQ1: P-HRL against MATD3",
        "",
        f"`{rq1.label}` against `{rq1.opponent}`.",
        "",
        "| | P-HRL (ours) | MATD3 (ours) | P-HRL (paper) | MATD3 (paper) |",
        "| --- | --- | --- | --- | --- |",
        f"| W / D / L | {wdl_cells(rq1.table)} | | {PAPER_RQ1['wdl']} | |",
    ]
    for kpi, fmt, scale, unit in (("goals", "{:.2f}", 1.0, ""), ("possession", "{:.1f}", 100.0,
                                  " %"), ("passes", "{:.2f}", 1.0, ""),
                                  ("interceptions", "{:.2f}", 1.0, "")):  # fmt: skip
        ours = _ci(rq1.kpis[kpi], fmt, scale) + unit
        theirs = _ci(rq1.opponent_kpis[kpi], fmt, scale) + unit
        paper = PAPER_RQ1[kpi]
        lines.append(f"| {kpi} per match | {ours} | {theirs} | {paper[0]} | {paper[1]} |")
    lines += ["", "![RQ1 KPIs per match](results/rq1-kpis.png)", "",
              "## RQ2: adapting to a new opponent (MADDPG)", "",
              "P-HRL trains only its coach on the matches against MADDPG (`vsss train "
              "phrl-adapt`); MATD3 resumes its whole training run against the MADDPG bundle, "
              "2000 env steps per match. Each checkpoint is then evaluated over "
              f"{n} games against MADDPG.", "",
              "| method | after matches | W / D / L | goal difference per match |",
              "| --- | ---: | --- | --- |"]  # fmt: skip
    for method, by_n in rq2.items():
        for k in RQ2_CHECKPOINTS:
            g = by_n[k]
            lines.append(
                f"| {method} | {k} | {wdl_cells(g.table)} | {_ci(g.goal_diff, '{:+.2f}')} |"
            )
    lines += ["", "![RQ2 goal difference CDFs](results/rq2-goal-difference.png)", "",
              "The paper (Fig. 3a): P-HRL scores more than MATD3 and improves slightly across the "
              "checkpoints; its adapted SPPN reaches 66.17 % top-1 and 82.35 % top-2.", "",
              *_rq3_lines(rq3, n)]  # fmt: skip
    if notes:
        lines += ["", "## Where our arena differs, and why we think it does", "", notes.strip()]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out
