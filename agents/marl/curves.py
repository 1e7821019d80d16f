"""The training curve of a run, drawn from its records (training/metrics.csv, eval.csv)."""

from __future__ import annotations

import csv
from pathlib import Path


def _read(path: Path) -> dict[str, list[float]]:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def plot_training(run: str | Path, out: str | Path | None = None) -> Path:
    """Draw the run's curves into a PNG (default: RUN/training/curve.png) and return its path.

    Top: mean episode return and goals per episode (last 100 episodes) against env steps.
    Bottom: the periodic evaluation against the scripted team (wins, draws, losses and goals
    per match).
    """
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    records = Path(run) / "training"
    metrics = _read(records / "metrics.csv")
    if not metrics:
        raise ValueError(f"{records / 'metrics.csv'} has no rows: nothing to plot")
    evals = _read(records / "eval.csv") if (records / "eval.csv").exists() else {}
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    steps = metrics["step"]
    top.plot(steps, metrics["return"], color="tab:blue", label="episode return")
    top.set_ylabel("mean return (last 100 episodes)")
    goals = top.twinx()
    goals.plot(steps, metrics["goals_for"], color="tab:green", label="goals for / episode")
    goals.plot(steps, metrics["goals_against"], color="tab:red", label="goals against / episode")
    goals.set_ylabel("goals per episode")
    lines = top.get_lines() + goals.get_lines()
    top.legend(lines, [line.get_label() for line in lines], loc="lower right", fontsize=8)
    top.set_title(f"{Path(run).name}: training (rsoccer mode)")
    if evals:
        n = evals["matches"]
        for key, colour in (("wins", "tab:green"), ("draws", "tab:gray"), ("losses", "tab:red")):
            bottom.plot(evals["step"], [v / m for v, m in zip(evals[key], n, strict=True)],
                        marker="o", color=colour, label=key)  # fmt: skip
        per_match = [g / m for g, m in zip(evals["goals_for"], n, strict=True)]
        bottom.plot(evals["step"], per_match, "--", color="tab:blue", label="goals for / match")
        bottom.set_ylabel("share of eval matches")
        bottom.legend(fontsize=8)
        bottom.set_title("evaluation: 2000-step matches against scripted", fontsize=10)
    bottom.set_xlabel("env steps")
    fig.tight_layout()
    path = Path(out) if out is not None else records / "curve.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
