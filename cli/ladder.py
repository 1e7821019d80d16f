"""`vsss ladder run`: a worker that plays the standing ladder (`league.ladder`).

The ladder is a tournament of format "ladder", one per mode and variation profile
(match/standard by default), that never ends: every agent registered by upload or shipped
joins it unless its owner opted out, and the worker plays the colour-swapped pairs that
narrow the ratings' intervals most, new agents' placement pairs first. This command is
`vsss worker` with the ladder on: tournaments users schedule are still played, first.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

import typer

from arena.config import Mode
from cli.common import ExecutorKind, console
from cli.serve import RAY_ADDRESS_ENV, run_worker

if TYPE_CHECKING:
    from league.db import Database

ladder_app = typer.Typer(help="The standing ladder: every agent rated.", no_args_is_help=True)


def _variations() -> list[str]:
    from arena.variation import PROFILES

    return list(PROFILES)


def describe(db: Database, *, mode: str, variation: str) -> str:
    """What `vsss ladder run` tells the user it plays: the ladder (made if need be), its
    roster and games, and how the worker chooses the pairs (one paragraph; rich wraps it to
    the terminal's width)."""
    from sqlalchemy import func, select

    from league import ladder
    from league.models import Match

    with db.session() as session:
        found = ladder.ensure_ladder(session, mode=mode, variation=variation)
        roster = ladder.roster(session, found)
        games = session.scalar(
            select(func.count(Match.id)).where(
                Match.tournament_id == found.id, Match.status == "finished"
            )
        )
        tid = found.id
    agents = f"{len(roster)} agent{'' if len(roster) == 1 else 's'}"
    return (
        f"Ladder {mode}/{variation} (tournament {tid}): {agents} on its roster, "
        f"{int(games or 0)} games played. The worker plays each new agent's "
        f"{ladder.PLACEMENT_PAIRS} placement pairs first, then the colour-swapped pairs that "
        "narrow the ratings' intervals most, and tournaments users schedule before "
        f"either. The board: `vsss leaderboard --tournament {tid}`, or the home page of "
        "`vsss serve`. Ctrl-C stops it after the batches in flight."
    )


@ladder_app.command("run")
def ladder_run(
    ctx: typer.Context,
    mode: Annotated[Mode, typer.Option(help="the ladder's mode")] = Mode.MATCH,
    variation: Annotated[
        str, typer.Option(help="the ladder's variation profile: deterministic, standard, noisy")
    ] = "standard",
    once: Annotated[
        bool, typer.Option("--once", help="play what is runnable now, then exit")
    ] = False,
    workers: Annotated[
        int | None,
        typer.Option(help="worker processes (default: cores), or Ray batches in flight"),
    ] = None,
    executor: Annotated[
        ExecutorKind, typer.Option(help="local worker processes, or Ray tasks")
    ] = ExecutorKind.LOCAL,
    address: Annotated[
        str | None,
        typer.Option(envvar=RAY_ADDRESS_ENV, help="ray: the cluster (default: a local instance)"),
    ] = None,
    poll: Annotated[float, typer.Option(help="seconds between looks when idle")] = 1.0,
    batch_size: Annotated[int, typer.Option(help="matches per lockstep batch")] = 10,
) -> None:
    """Play the standing ladder: every agent on it is rated continuously, the pairs chosen
    where they teach the board most (new agents' placement pairs first). The ladder of
    --mode and --variation is made if there is none (and the default one, match/standard,
    as every worker makes it); every open ladder is played. Tournaments that users schedule
    are played first, the ladders in the gaps, as `vsss worker` does. SIGTERM or Ctrl-C
    stops it after the batches in flight; a second one at once."""
    if variation not in _variations():
        raise typer.BadParameter(
            f"unknown profile {variation!r}: expected one of {', '.join(_variations())}",
            param_hint="--variation",
        )

    def tell(db: Database) -> None:
        console.print(describe(db, mode=mode.value, variation=variation), markup=False)

    run_worker(
        ctx, workers=workers, executor=executor, address=address, poll=poll, once=once,
        batch_size=batch_size, ladder=True, on_start=tell,
    )  # fmt: skip
