"""The training curve of a run, drawn from its records (training/metrics.csv, eval.csv)."""

from __future__ import annotations

import csv
from pathlib import Path


def _read(path: Path) -> dict[str, list[float]]:
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: [_number(r[k]) for r in rows] for k in rows[0]}


def _number(text: str | None) -> float:
    """A CSV cell as a float; a cell left empty (a column added later) is NaN."""
    return float(text) if text not in (None, "") else float("nan")


def _read_evals(path: Path) -> dict[str, dict[str, list[float]]]:
    """eval.csv by opponent (rows written before the `opponent` column are scripted)."""
    if not path.exists():
        return {}
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict[str, dict[str, list[float]]] = {}
    for row in rows:
        series = out.setdefault(row.get("opponent") or "scripted", {})
        for key, value in row.items():
            if key != "opponent":
                series.setdefault(key, []).append(float(value))
    return out


def _arena(records: Path) -> str:
    """The game the run trained in, from its resumable state (rsoccer before the option)."""
    import json

    try:
        config = json.loads((records / "state.json").read_text())["config"]
    except (OSError, ValueError, KeyError):
        return "rsoccer mode"
    return f"{config.get('arena', 'rsoccer')} arena"


def plot_training(run: str | Path, out: str | Path | None = None) -> Path:
    """Draw the run's curves into a PNG (default: RUN/training/curve.png) and return its path.

    Top: mean episode return and goals per episode (last 100 episodes) against env steps.
    Bottom: the periodic evaluations (wins and losses per match against each evaluation
    opponent). A P-HRL run gets a third panel: its SPPN's held-out top-1 and top-2 accuracy.
    """
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    records = Path(run) / "training"
    metrics = _read(records / "metrics.csv")
    if not metrics:
        raise ValueError(f"{records / 'metrics.csv'} has no rows: nothing to plot")
    evals = _read_evals(records / "eval.csv")
    coach = "sppn_top1" in metrics
    fig, axes = plt.subplots(3 if coach else 2, 1, figsize=(8, 9 if coach else 6.5), sharex=True)
    top, bottom = axes[0], axes[1]
    steps = metrics["step"]
    top.plot(steps, metrics["return"], color="tab:blue", label="episode return")
    top.set_ylabel("mean return (last 100 episodes)")
    goals = top.twinx()
    goals.plot(steps, metrics["goals_for"], color="tab:green", label="goals for / episode")
    goals.plot(steps, metrics["goals_against"], color="tab:red", label="goals against / episode")
    goals.set_ylabel("goals per episode")
    lines = top.get_lines() + goals.get_lines()
    top.legend(lines, [line.get_label() for line in lines], loc="lower right", fontsize=8)
    top.set_title(f"{Path(run).name}: training ({_arena(records)})")
    colours = {"scripted": "tab:purple", "random": "tab:orange", "chase": "tab:brown"}
    for opponent, series in evals.items():
        n = series["matches"]
        colour = colours.get(opponent, "tab:gray")
        for key, style in (("wins", "-"), ("losses", ":")):
            rate = [v / m for v, m in zip(series[key], n, strict=True)]
            bottom.plot(series["step"], rate, style, marker="o", color=colour,
                        label=f"{key} vs {opponent}")  # fmt: skip
    if evals:
        bottom.set_ylabel("share of eval matches")
        bottom.set_ylim(-0.02, 1.02)
        bottom.legend(fontsize=8)
        bottom.set_title("evaluation: 2000-step match-mode games (perturbed openings since "
                         "2026-12-17)", fontsize=10)  # fmt: skip
    if coach:
        acc = axes[2]
        for key, label in (("sppn_top1", "top-1"), ("sppn_top2", "top-2")):
            acc.plot(steps, metrics[key], label=f"SPPN {label} (held-out D2)")
        acc.set_ylabel("accuracy")
        acc.set_ylim(-0.02, 1.02)
        acc.legend(fontsize=8)
        acc.set_title("the coach's zone prediction, T_p = 30 steps ahead", fontsize=10)
    axes[-1].set_xlabel("env steps")
    fig.tight_layout()
    path = Path(out) if out is not None else records / "curve.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
