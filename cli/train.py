"""`vsss train maddpg|matd3|phrl`: train a learning team and write it as a bundle."""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from cli.common import check_workers, console, open_league

train_app = typer.Typer(help="Train learning teams (MADDPG, MATD3, P-HRL).", no_args_is_help=True)


class Opponent(enum.StrEnum):
    SCRIPTED = "scripted"
    RANDOM = "random"
    STILL = "still"
    MIXED = "mixed"


def _train(
    algo: str,
    *,
    steps: int,
    seed: int,
    out: Path,
    opponent: Opponent | None,
    resume: bool,
    update_every: int,
    warmup: int,
    eval_every: int,
    eval_matches: int,
    threads: int,
    name: str | None,
    rerun: str | None = None,
    actor_hidden: int = 0,
    bc_weight: float = 0.0,
    q_filter: bool = True,
    demo_steps: int = 0,
    demo_batch: int = 256,
    demo_noise: float = 0.1,
    envs: int | None = None,
    arena: str = "match",
    rsoccer_share: float = 0.25,
    init: Path | None = None,
    critic_warmup: int = 0,
    td3bc_alpha: float = 0.0,
    gamma: float = 0.95,
    subtask_weight: float | None = None,
    coach: str | None = None,
) -> None:
    from agents.marl.algo import AlgoConfig
    from agents.marl.train import TrainConfig, Trainer

    trainer_cls, extra = Trainer, {}
    try:
        for flag, value in (("--subtask-weight", subtask_weight), ("--coach", coach)):
            if value is not None and (algo != "phrl" or resume):
                raise ValueError(f"{flag} is P-HRL's, for a new run (a resumed run keeps "
                                 "its own)")  # fmt: skip
        if algo == "phrl":  # P-HRL: the coach on a MADDPG learner
            from agents.phrl.train import PhrlConfig, PhrlTrainer

            trainer_cls = PhrlTrainer
            if not resume:
                weight = 1.0 if subtask_weight is None else subtask_weight
                extra = {"phrl": PhrlConfig(subtask_weight=weight, coach=coach or "sppn")}
        if resume:
            trainer = trainer_cls.resume(
                out, steps=steps, opponent=None if opponent is None else opponent.value, envs=envs
            )
        else:
            if out.exists() and any(out.iterdir()):
                raise ValueError(f"{out} is not empty: pass --resume to continue its run")
            features = "rsoccer"
            if init is not None:  # the learner's actors take the clone's shape and inputs
                width, features = _init_actor(init)
                actor_hidden = actor_hidden or width
            cfg = TrainConfig(
                algo=AlgoConfig(
                    algo="maddpg" if algo == "phrl" else algo,
                    actor_hidden=actor_hidden,
                    features=features,
                    bc_weight=bc_weight,
                    q_filter=q_filter,
                    td3bc_alpha=td3bc_alpha,
                    gamma=gamma,
                ),
                steps=steps,
                seed=seed,
                opponent=(opponent or Opponent.SCRIPTED).value,
                update_every=update_every,
                warmup_steps=warmup,
                eval_every=eval_every,
                eval_matches=eval_matches,
                threads=threads,
                demo_steps=demo_steps,
                demo_batch=demo_batch,
                demo_noise=demo_noise,
                envs=1 if envs is None else envs,
                arena=arena,
                rsoccer_share=rsoccer_share,
                init="" if init is None else str(init),
                critic_warmup=critic_warmup,
            )
            trainer = trainer_cls(cfg, out, name=name or out.name, **extra)
    except ValueError as err:
        console.print(f"[red]{err}[/]", soft_wrap=True)
        raise typer.Exit(2) from None
    columns = (
        TextColumn(f"[bold]{algo}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(
            "{task.fields[rate]:>6} steps/s  return {task.fields[ret]}  "
            "goals {task.fields[goals]}  {task.fields[eval]}"
        ),  # fmt: skip
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("train", total=trainer.cfg.steps, completed=trainer.step, rate="",
                            ret="", goals="", eval="")  # fmt: skip

        def show(row: dict) -> None:
            if "eval_matches" in row:
                e = row
                text = (f"eval vs {e['eval_opponent']} "
                        f"{e['eval_wins']}/{e['eval_draws']}/{e['eval_losses']}")  # fmt: skip
                bar.update(task, eval=text)
                console.log(f"step {row['step']}: {text}, goals "
                            f"{e['eval_goals_for']}:{e['eval_goals_against']}")  # fmt: skip
                return
            bar.update(
                task,
                completed=row["step"],
                rate=f"{row['steps_per_s']:.0f}",
                ret=f"{row['return']:+.2f}",
                goals=f"{row['goals_for']:.2f}:{row['goals_against']:.2f}",
            )

        recording = _metrics_recording(rerun) if rerun else None
        if recording is not None:
            trainer.progress = lambda row: (show(row), _log_metrics(recording, row))
        else:
            trainer.progress = show
        path = trainer.run()
    if recording is not None:
        recording.flush()
    console.print(f"bundle written: {path} ({trainer.step} steps, {trainer.wall_s:.0f} s)")


def _init_actor(init: Path) -> tuple[int, str]:
    """The hidden width and input features of the clone `--init` names (the learner's actors
    must match them)."""
    from agents.manifest import BundleError
    from agents.marl.train import init_team

    try:
        team = init_team(init)
        return int(team.layers[0][0].shape[2]), team.features
    except BundleError as err:
        raise ValueError(f"--init: {err}") from None


def _metrics_recording(target: str):
    """A Rerun recording of the training metrics: `spawn` a viewer, a gRPC URL, or a file."""
    try:
        import rerun as rr
    except ImportError:
        console.print("[red]--rerun needs the Rerun SDK: pip install rerun-sdk[/]")
        raise typer.Exit(2) from None
    recording = rr.RecordingStream("vsss-train")
    if target == "spawn":
        recording.spawn()
    elif target.startswith(("rerun+http://", "rerun://", "http://")):
        recording.connect_grpc(target)
    else:
        recording.save(target)
    return recording


def _log_metrics(recording, row: dict) -> None:
    """Each metric as a scalar series on the `step` timeline: train/* and eval/*."""
    import rerun as rr

    recording.set_time("step", sequence=int(row["step"]))
    for key, value in row.items():
        if key == "step" or not isinstance(value, int | float):
            continue
        if key.startswith("eval_"):
            path = f"eval/{row.get('eval_opponent', 'scripted')}/{key[5:]}"
        else:
            path = f"train/{key}"
        recording.log(path, rr.Scalars(float(value)))


class TrainArena(enum.StrEnum):
    MATCH = "match"
    RSOCCER = "rsoccer"


def _command(algo: str):

    def command(
        steps: Annotated[int, typer.Option(help="env steps in all")] = 1_000_000,
        seed: Annotated[int, typer.Option(help="seed of the run")] = 0,
        out: Annotated[Path, typer.Option(help="bundle directory to write")] = Path(f"{algo}-run"),
        opponent: Annotated[
            Opponent | None,
            typer.Option(help="who drives yellow (default scripted; on --resume, the run's)"),
        ] = None,
        resume: Annotated[bool, typer.Option(help="continue the run saved in --out")] = False,
        update_every: Annotated[int, typer.Option(help="env steps per gradient update")] = 4,
        warmup: Annotated[int, typer.Option(help="random-action steps before learning")] = 10_000,
        eval_every: Annotated[int, typer.Option(help="steps between evaluations (0: none)")] = (
            25_000
        ),
        eval_matches: Annotated[
            int, typer.Option(help="perturbed matches per opponent per evaluation")
        ] = 40,
        threads: Annotated[int, typer.Option(help="torch threads for the updates")] = 1,
        name: Annotated[str | None, typer.Option(help="bundle name (default: --out's)")] = None,
        rerun: Annotated[
            str | None, typer.Option(help="metrics to Rerun: spawn, a gRPC URL or a .rrd file")
        ] = None,
        actor_hidden: Annotated[
            int, typer.Option(help="actor hidden size (0: the critic's, 64)")
        ] = 0,
        bc_weight: Annotated[
            float, typer.Option(help="behaviour-cloning weight on demonstrations (0: none)")
        ] = 0.0,
        q_filter: Annotated[
            bool, typer.Option(help="clone a demonstration only where the critic prefers it")
        ] = True,
        demo_steps: Annotated[
            int, typer.Option(help="scripted-team demonstration steps collected first")
        ] = 0,
        demo_batch: Annotated[int, typer.Option(help="demonstrations per update")] = 256,
        demo_noise: Annotated[
            float, typer.Option(help="noise std on the demonstrated wheel commands")
        ] = 0.1,
        envs: Annotated[
            int | None,
            typer.Option(
                help="matches collected at once, in one vector env (default 1: the single "
                "env; on --resume, the run's)"
            ),
        ] = None,
        arena: Annotated[
            TrainArena,
            typer.Option(
                help="the game: match (kickoffs, perturbed openings) or rsoccer "
                "(the paper's: random placements, a goal ends the episode)"
            ),
        ] = TrainArena.MATCH,
        rsoccer_share: Annotated[
            float, typer.Option(help="with --arena match: the share of --envs playing rsoccer")
        ] = 0.25,
        init: Annotated[
            Path | None,
            typer.Option(help="start from this clone (`vsss train clone`): actors and data"),
        ] = None,
        critic_warmup: Annotated[
            int, typer.Option(help="critic-only updates before the actors learn")
        ] = 0,
        td3bc_alpha: Annotated[
            float, typer.Option(help="TD3+BC: scale the Q term to alpha / mean|Q| (0: off)")
        ] = 0.0,
        gamma: Annotated[float, typer.Option(help="discount")] = 0.95,
        # a default rather than an annotation: the annotations are read in the module's scope
        subtask_weight: float | None = typer.Option(  # noqa: B008
            None,
            help="Eq. 1's subtask reward weight (default 1, the paper's)",
            hidden=algo != "phrl",
        ),  # fmt: skip
        coach: str | None = typer.Option(  # noqa: B008
            None,
            help="the coach's predictor: sppn (default, the paper's), sppn-decel (the SPPN "
            "mixed with constant deceleration) or nn (the paper's ablation)",
            hidden=algo != "phrl",
        ),  # fmt: skip
    ) -> None:
        _train(algo, steps=steps, seed=seed, out=out, opponent=opponent, resume=resume,
               update_every=update_every, warmup=warmup, eval_every=eval_every,
               eval_matches=eval_matches, threads=threads, name=name, rerun=rerun,
               actor_hidden=actor_hidden, bc_weight=bc_weight, q_filter=q_filter,
               demo_steps=demo_steps, demo_batch=demo_batch, demo_noise=demo_noise,
               envs=envs, arena=arena.value, rsoccer_share=rsoccer_share, init=init,
               critic_warmup=critic_warmup, td3bc_alpha=td3bc_alpha, gamma=gamma,
               subtask_weight=subtask_weight, coach=coach)  # fmt: skip

    command.__doc__ = (
        f"Train a {algo.upper()} team (three blue robots), by default in the evaluated game "
        "(--arena match); --arena rsoccer is the paper's setting."
    )
    if algo == "phrl":
        command.__doc__ = (
            "Train a P-HRL team (paper Algorithm 1): the coach's predictor (the SPPN unless "
            "--coach) and the subtask-conditioned MADDPG controllers of the three blue robots "
            "in parallel, by default in the evaluated game (--arena match); --arena rsoccer is "
            "the paper's setting."
        )
    return command


train_app.command("maddpg")(_command("maddpg"))
train_app.command("matd3")(_command("matd3"))
train_app.command("phrl")(_command("phrl"))


@train_app.command("clone")
def clone_command(
    expert: Annotated[str, typer.Option(help="the team to clone: built-in or bundle")] = (
        "scripted"
    ),
    out: Annotated[Path, typer.Option(help="bundle directory to write")] = Path("clone-run"),
    opponents: Annotated[
        str, typer.Option(help="comma-separated teams driving yellow, one drawn per match")
    ] = "scripted,chase,random",
    iterations: Annotated[
        int, typer.Option(help="DAgger iterations (the expert drives the first)")
    ] = (8),
    matches: Annotated[int, typer.Option(help="2000-step matches collected per iteration")] = 16,
    variation: Annotated[str, typer.Option(help="opening variation of every game")] = "standard",
    hidden: Annotated[int, typer.Option(help="actor hidden size")] = 256,
    features: Annotated[
        str, typer.Option(help="actor inputs: egocentric (row + robot's view) or rsoccer")
    ] = "egocentric",
    epochs: Annotated[float, typer.Option(help="passes over the data per iteration")] = 3.0,
    noise: Annotated[float, typer.Option(help="noise std on the driver's wheel commands")] = 0.1,
    beta: Annotated[float, typer.Option(help="expert-driving probability: beta ** iteration")] = (
        0.0
    ),
    weight_decay: Annotated[float, typer.Option(help="Adam weight decay")] = 0.0,
    eval_matches: Annotated[int, typer.Option(help="matches per opponent per evaluation")] = 40,
    seed: Annotated[int, typer.Option(help="seed of the run")] = 0,
    threads: Annotated[int, typer.Option(help="torch threads")] = 1,
    name: Annotated[str | None, typer.Option(help="bundle name (default: --out's)")] = None,
) -> None:
    """Clone a team into three MLP actors with DAgger, in perturbed match-mode games, keeping
    the iteration that plays best (the start for `vsss train matd3 --init`)."""
    from agents.marl.imitate import CloneConfig, Cloner

    try:
        if out.exists() and any(out.iterdir()):
            raise ValueError(f"{out} is not empty: choose another --out")
        teams = tuple(o.strip() for o in opponents.split(",") if o.strip())
        for team in (expert, *teams):
            _check_team(team)
        cfg = CloneConfig(expert=expert, opponents=teams, iterations=iterations,
                          matches=matches, variation=variation, hidden=hidden,
                          features=features, epochs=epochs,
                          noise=noise, beta=beta, weight_decay=weight_decay,
                          eval_matches=eval_matches, seed=seed, threads=threads)  # fmt: skip
        cloner = Cloner(cfg, out, name=name or out.name)
    except ValueError as err:
        console.print(str(err), style="red", soft_wrap=True, markup=False)
        raise typer.Exit(2) from None

    def show(row: dict) -> None:
        scores = ", ".join(f"{k} {r['goals_for']}:{r['goals_against']}"
                           for k, r in row["results"].items())  # fmt: skip
        console.print(f"iteration {row['iteration']}: {row['samples']} samples, "
                      f"mse {row['fit_mse']:.3f}; {scores}", markup=False)  # fmt: skip

    cloner.progress = show
    path = cloner.run()
    console.print(f"bundle written: {path} ({cloner.wall_s:.0f} s)", markup=False)


def _check_team(spec: str) -> None:
    """A team the run will build: refused before any game is played if it does not load."""
    from agents.manifest import BundleError
    from agents.registry import make_team

    try:
        make_team(spec)
    except (BundleError, OSError) as err:
        raise ValueError(f"{spec}: {err}") from None


class TableFormat(enum.StrEnum):
    MARKDOWN = "markdown"
    CSV = "csv"


def evaluate_command(
    agent: Annotated[str, typer.Argument(help="agent: name, built-in, or bundle path")],
    against: Annotated[str, typer.Option(help="comma-separated opponents")] = "random,scripted",
    matches: Annotated[int, typer.Option(help="matches per opponent")] = 100,
    seed: Annotated[int, typer.Option(help="tournament seed")] = 1,
    steps: Annotated[int | None, typer.Option(help="match length (default 2000)")] = None,
    workers: Annotated[int | None, typer.Option(help="worker processes")] = None,
    format: Annotated[TableFormat, typer.Option(help="markdown or csv")] = TableFormat.MARKDOWN,
) -> None:
    """Play a gauntlet of `match`-mode games (recorded in the league) and print the agent's
    W/D/L and goal difference against each opponent, with 95 % intervals."""
    from analytics.matchups import matchup_table
    from cli.tournaments import play_tournament, schedule_or_fail
    from league.models import Agent, Match, TournamentEntry
    from league.queries import games_frame

    refs = [agent, *(a for a in against.split(",") if a.strip())]
    check_workers(workers)
    tid, planned = schedule_or_fail(
        refs, name=f"evaluation of {agent}", format="gauntlet", matches_per_pair=matches,
        seed=seed, match_steps=steps,
    )  # fmt: skip
    console.print(f"evaluation: tournament {tid}, {planned} matches")
    play_tournament(tid, workers=workers)
    db = open_league()
    with db.session() as session:
        first = session.query(TournamentEntry).filter_by(tournament_id=tid, seat=0).one()
        label = session.get(Agent, first.agent_id).label
        games = games_frame(session, tournament_id=tid)
        failed = session.query(Match).filter_by(tournament_id=tid, status="failed")
        failure = failed.order_by(Match.ordinal).first()
        n_failed = failed.count()
    db.dispose()
    if games.empty:  # every match failed (a bundle changed on disk, a broken team, ...)
        reason = failure.error if failure is not None else "none was played"
        console.print(f"evaluation: no match finished ({n_failed} failed); the first: {reason}",
                      style="red", soft_wrap=True, markup=False)  # fmt: skip
        raise typer.Exit(1)
    table = matchup_table(games, label)
    if format is TableFormat.CSV:
        typer.echo(table.to_csv(index=False), nl=False)
        return
    lines = [
        f"| {label} vs | W/D/L | win rate [95 % CI] | loss rate [95 % CI] | goals | "
        "goal diff / match [95 % CI] |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in table.itertuples(index=False):
        lines.append(
            f"| {r.opponent} | {r.wins}/{r.draws}/{r.losses} | {r.win_rate:.0%} "
            f"[{r.win_low:.0%}, {r.win_high:.0%}] | {r.loss_rate:.0%} [{r.loss_low:.0%}, "
            f"{r.loss_high:.0%}] | {r.goals_for}:{r.goals_against} | {r.goal_diff:+.2f} "
            f"[{r.goal_diff_low:+.2f}, {r.goal_diff_high:+.2f}] |"
        )
    typer.echo("\n".join(lines))
