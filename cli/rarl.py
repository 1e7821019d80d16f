"""`vsss train rarl`: two saved training runs trained in turn against each other."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import console


def rarl_command(
    first: Annotated[Path, typer.Option(help="the run that trains first (a --out of vsss train)")],
    second: Annotated[Path, typer.Option(help="the run it trains against, then in turn")],
    stages: Annotated[int, typer.Option(help="stages in all, the runs alternating")] = 2,
    steps: Annotated[int, typer.Option(help="env steps per stage")] = 25_000,
) -> None:
    """Mutual training, as the paper's after convergence (RARL, Pinto et al. 2017): FIRST
    trains against SECOND's frozen policy, then SECOND against FIRST's, and so on; each run
    records its stages."""
    from agents.rarl import Stage, alternate

    def report(stage: Stage) -> None:
        console.print(f"stage {stage.index + 1}/{stages}: {stage.learner.name} trained "
                      f"{stage.from_step}->{stage.to_step} against {stage.opponent.name} "
                      f"({stage.wall_s:.0f} s)", markup=False)  # fmt: skip

    try:
        alternate(first, second, stages=stages, steps=steps, on_stage=report)
    except ValueError as err:
        console.print(str(err), style="red", markup=False, soft_wrap=True)
        raise typer.Exit(2) from None
