"""The `vsss` command line."""

from __future__ import annotations

import collections
import time
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from arena.config import ArenaConfig, Mode

app = typer.Typer(
    help="vsss-league: VSSS 3v3 simulation, agents and tournaments.", no_args_is_help=True
)
console = Console()


@app.callback()
def main() -> None:
    """vsss-league: VSSS 3v3 simulation, agents and tournaments."""


@app.command()
def demo(
    seed: Annotated[int, typer.Option(help="match seed")] = 0,
    mode: Annotated[Mode, typer.Option(help="rsoccer, match or official")] = Mode.MATCH,
    steps: Annotated[
        int | None, typer.Option(help="match length in steps (default: the mode's)")
    ] = None,
) -> None:
    """Play one match, a chaser team (blue) against Ornstein-Uhlenbeck noise (yellow)."""
    from agents.simple import ChaserTeam, RandomTeam
    from arena.match import Match

    if steps is not None and steps <= 0:
        raise typer.BadParameter("steps must be positive", param_hint="--steps")
    cfg = ArenaConfig(mode=mode, match_steps=steps)
    match = Match(cfg)
    blue, yellow = ChaserTeam(), RandomTeam(seed)
    result = match.reset(seed=seed)
    counts: collections.Counter[str] = collections.Counter(e.kind for e in result.events)
    started = time.perf_counter()
    while not result.done:
        result = match.step(blue.act(result.state, "blue"), yellow.act(result.state, "yellow"))
        counts.update(e.kind for e in result.events)
    wall_s = time.perf_counter() - started
    state = result.state
    blue_steps, yellow_steps = match.possession_steps
    console.print(
        f"[bold]{mode.value}[/] seed {seed}: {state.step} steps "
        f"({state.sim_time_s:.1f} s simulated, {wall_s:.2f} s wall)"
    )
    console.print(
        f"score  [blue]blue (chaser)[/] {state.score[0]} - {state.score[1]} "
        f"[yellow]yellow (random)[/]"
    )
    console.print(
        f"possession (clock time)  blue {blue_steps / state.step:.0%}  "
        f"yellow {yellow_steps / state.step:.0%}"
    )
    table = Table("event", "count")
    for kind, n in sorted(counts.items()):
        table.add_row(kind, str(n))
    console.print(table)


if __name__ == "__main__":
    app()
