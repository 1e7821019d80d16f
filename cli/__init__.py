"""The `vsss` command line: the top layer, one module per command group.

- `play`: `vsss demo`, `vsss match`, `vsss agents validate|pack|list`
- `names`: `vsss agents owners|transfer` (who may register under a name)
- `tournaments`: `vsss tournament ...`, `vsss leaderboard`, `vsss report ...`
- `train`: `vsss train ...`, `vsss evaluate`; `coach`: `vsss train phrl-adapt`; `rarl`:
  `vsss train rarl`
- `users`: `vsss users ...`
- `replay`: `vsss replay`
- `experiment`: `vsss experiment paper`
- `serve`: `vsss serve` (the web service) and `vsss worker` (the tournament daemon)
- `ladder`: `vsss ladder run` (a worker that plays the standing ladder)

It may import every other package; nothing imports it.
"""

from __future__ import annotations

import inspect

import typer

from cli import (
    coach,
    experiment,
    ladder,
    names,
    play,
    rarl,
    replay,
    serve,
    tournaments,
    train,
    users,
)
from cli.common import reflow

app = typer.Typer(
    help="vsss-league: VSSS 3v3 simulation, agents and tournaments.", no_args_is_help=True
)


@app.callback()
def main() -> None:
    """vsss-league: VSSS 3v3 simulation, agents and tournaments."""


app.command("demo")(play.demo)
app.command("match")(play.match_command)
play.agents_app.command("owners")(names.agents_owners)
play.agents_app.command("transfer")(names.agents_transfer)
app.add_typer(play.agents_app, name="agents")
app.add_typer(tournaments.tournament_app, name="tournament")
app.add_typer(tournaments.report_app, name="report")
app.command("leaderboard")(tournaments.leaderboard_command)
train.train_app.command("phrl-adapt")(coach.phrl_adapt_command)
train.train_app.command("rarl")(rarl.rarl_command)
app.add_typer(train.train_app, name="train")
app.command("evaluate")(train.evaluate_command)
app.add_typer(experiment.experiment_app, name="experiment")
app.command("replay")(replay.replay_command)
app.add_typer(users.users_app, name="users")
app.command("worker")(serve.worker_command)
app.command("serve")(serve.serve_command)
app.add_typer(ladder.ladder_app, name="ladder")


def _reflow_help(group: typer.Typer) -> None:
    """Every command's help as clean paragraphs (`cli.common.reflow`), however its docstring
    breaks its lines."""
    for command in group.registered_commands:
        doc = command.help or inspect.getdoc(command.callback)
        if doc:
            command.help = reflow(doc)
    for sub in group.registered_groups:
        _reflow_help(sub.typer_instance)


_reflow_help(app)
