"""How much of an expert's commands a DAgger clone reproduces, robot by robot.

    .venv/bin/python bench/clone_error.py CLONE [--rows 40000] [--seed 0]

Reads the clone's bundle and the labelled transitions its run left beside it
(CLONE.data.npz, `agents.marl.imitate.data_path`), runs the bundle on `rows` of them drawn at
random, and prints per robot the squared error against the expert's labels (summed over the
two wheels), the labels' variance (the error of always predicting their mean), and the share
of that variance the clone explains; then the error on the rows the expert drove (the first
round) and on those the student drove.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.base import TeamObservation
from agents.kinds import MlpTeam
from agents.marl.imitate import data_path, load_data
from agents.registry import make_team


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clone")
    parser.add_argument("--rows", type=int, default=40_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    team = make_team(args.clone)
    if not isinstance(team, MlpTeam):
        raise SystemExit(f"{args.clone} is not an mlp bundle")
    data = load_data(data_path(args.clone))
    n = len(data["obs"])
    rows = np.random.default_rng(args.seed).choice(n, min(args.rows, n), replace=False)
    labels = data["labels"][rows]
    pred = team.act_batch([TeamObservation(side="blue", step=0, obs=o) for o in data["obs"][rows]])
    err = ((pred - labels) ** 2).sum(-1)  # (rows, 3)
    var = labels.var(axis=0).sum(-1)  # (3,)
    print(f"{args.clone}: {len(rows)} of {n} labelled rows")
    print("robot  error  label variance  explained")
    for k in range(3):
        share = 1 - err[:, k].mean() / var[k]
        print(f"{k:>5}  {err[:, k].mean():5.3f}  {var[k]:14.3f}  {share:9.0%}")
    summary = json.loads((Path(args.clone) / "training" / "clone.json").read_text())
    expert = rows < summary["iterations"][0]["samples"]  # round 0: the expert drove
    print(f"error on the rows the expert drove: {err[expert].mean():.3f}; "
          f"the student: {err[~expert].mean():.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
