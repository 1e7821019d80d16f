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
    phrl: Annotated[
        str | None, typer.Option(help="P-HRL bundles, one per training seed, comma-separated")
    ] = None,
    matd3: Annotated[
        str | None,
        typer.Option(help="MATD3 bundles, one per seed, paired with --phrl's in order"),
    ] = None,
    phrl_nn: Annotated[
        Path | None, typer.Option(help="RQ3's NN coach on the first --phrl's controllers")
    ] = None,
    phrl_rn: Annotated[
        Path | None, typer.Option(help="RQ3's RN coach on the first --phrl's controllers")
    ] = None,
    phrl_sd: Annotated[
        Path | None,
        typer.Option(help="RQ3's SPPN-over-deceleration coach on the first --phrl's controllers"),
    ] = None,
    maddpg: Annotated[Path | None, typer.Option(help="RQ2's new opponent")] = None,
) -> None:
    """RQ1 (P-HRL vs MATD3), RQ2 (adapting to MADDPG after 0, 5, 10 matches) and RQ3 (the
    SPPN, NN and RN coaches, and the SPPN mixed with constant deceleration), each as league
    tournaments, written with figures to OUT; RQ1 and RQ2 for every training seed (--phrl and
    --matd3 give one bundle per seed)."""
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
    given = {"phrl": _paths(phrl), "matd3": _paths(matd3), "phrl_nn": phrl_nn,
             "phrl_rn": phrl_rn, "phrl_sd": phrl_sd, "maddpg": maddpg}  # fmt: skip
    try:
        setup = PaperSetup(matches=matches, seed=seed, workers=workers, match_steps=steps,
                           variation=variation,
                           **{k: v for k, v in given.items() if v is not None})  # fmt: skip
    except ValueError as err:
        console.print(f"{err} (--phrl and --matd3)", style="red", markup=False)
        raise typer.Exit(2) from None
    missing = [p for p in setup.bundles if not p.exists()]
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


def _paths(text: str | None) -> tuple[Path, ...] | None:
    """A comma-separated list of bundle paths (None: the option was not given)."""
    if text is None:
        return None
    return tuple(Path(p.strip()) for p in text.split(",") if p.strip())
