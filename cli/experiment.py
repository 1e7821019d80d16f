"""`vsss experiment paper`: the reference paper's experiments on our arena, to docs/results.md."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import console, fail

experiment_app = typer.Typer(help="Reproduce published experiments.", no_args_is_help=True)


@experiment_app.command("paper")
def paper_command(
    matches: Annotated[int, typer.Option(help="games per comparison (the paper's 50)")] = 50,
    seed: Annotated[int, typer.Option(help="tournament seed")] = 1,
    out: Annotated[Path, typer.Option(help="the results document")] = Path("docs/results.md"),
    workdir: Annotated[Path, typer.Option(help="adapted and fine-tuned bundles")] = Path(
        "runs/experiments"
    ),
    notes: Annotated[
        Path | None, typer.Option(help="a markdown discussion to append to the document")
    ] = None,
    workers: Annotated[int | None, typer.Option(help="worker processes")] = None,
    steps: Annotated[int | None, typer.Option(help="match length (default 2000)")] = None,
    variation: Annotated[
        str, typer.Option(help="variation profile: deterministic, standard or noisy")
    ] = "standard",
) -> None:
    """RQ1 (P-HRL vs MATD3), RQ2 (adapting to MADDPG after 0, 5, 10 matches) and RQ3 (the
    SPPN, NN and RN coaches), each as league tournaments, written with figures to OUT."""
    from agents.manifest import BundleError
    from league.db import DatabaseError
    from league.experiments import PaperSetup, rq1, rq2, rq3
    from league.experiments_report import write_report
    from league.runner import RunInterrupted, TournamentError
    from league.tournaments import LeagueError

    if matches < 2 or matches % 2:
        console.print("--matches must be an even number of at least 2 (colour-swapped pairs)",
                      style="red", markup=False)  # fmt: skip
        raise typer.Exit(2)
    from arena.variation import PROFILES

    if variation not in PROFILES:
        console.print(f"unknown variation profile {variation!r}: expected one of "
                      f"{', '.join(PROFILES)}", style="red", markup=False)  # fmt: skip
        raise typer.Exit(2)
    setup = PaperSetup(matches=matches, seed=seed, workers=workers, match_steps=steps,
                       variation=variation)  # fmt: skip
    missing = [p for p in (setup.phrl, setup.phrl_nn, setup.phrl_rn, setup.matd3, setup.maddpg)
               if not p.exists()]  # fmt: skip
    if missing:
        console.print(f"missing bundle(s): {', '.join(map(str, missing))}", style="red",
                      markup=False)  # fmt: skip
        raise typer.Exit(2)
    try:
        text = notes.read_text() if notes else ""
        console.print("RQ1: P-HRL vs MATD3", markup=False)
        first = rq1(setup)
        console.print("RQ2: adapting to MADDPG", markup=False)
        second = rq2(setup, workdir)
        console.print("RQ3: the coaches", markup=False)
        third = rq3(setup)
    except RunInterrupted as err:
        raise fail(str(err), code=1) from None
    except (LeagueError, TournamentError, DatabaseError, ValueError, BundleError, OSError) as err:
        raise fail(str(err)) from None
    path = write_report(setup, first, second, third, out, notes=text)
    console.print(f"results written: {path}", markup=False)
