"""`vsss tournament ...`, `vsss leaderboard` and `vsss report ...`: the league's results.

They work on the database the settings name (`VSSS_DATABASE_URL`, default
./data/league.db under `VSSS_DATA_DIR`), migrating it on open.
"""

from __future__ import annotations

import enum
import json
import math
from typing import Annotated, Any

import pandas as pd
import typer
from rich import box
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from arena.config import Mode
from arena.variation import PROFILES
from cli.common import (
    ExecutorKind,
    Output,
    check_workers,
    console,
    fail,
    open_league,
    print_whole,
)

tournament_app = typer.Typer(help="Create, run and follow tournaments.", no_args_is_help=True)
report_app = typer.Typer(help="KPIs of a match or a tournament.", no_args_is_help=True)


Variation = enum.StrEnum("Variation", {name.upper(): name for name in PROFILES})


class Format(enum.StrEnum):
    ROUND_ROBIN = "round-robin"
    GAUNTLET = "gauntlet"
    SPRT = "sprt"


def schedule_or_fail(refs: list[str], **kwargs: Any) -> tuple[int, int]:
    """`league.tournaments.schedule` on the settings' database, paths allowed; returns
    (tournament id, matches planned), or exits 2 with the reason it was refused."""
    from league.tournaments import LeagueError, schedule

    db = open_league()
    try:
        return schedule(db, refs, allow_paths=True, **kwargs)
    except LeagueError as err:
        raise fail(str(err)) from None
    finally:
        db.dispose()


@tournament_app.command("create")
def tournament_create(
    agents: Annotated[str, typer.Option(help="comma-separated agents: names, built-ins, paths")],
    matches_per_pair: Annotated[int, typer.Option(help="matches per pairing")] = 10,
    format: Annotated[Format, typer.Option(help="round-robin, gauntlet or sprt")] = (
        Format.ROUND_ROBIN
    ),
    seed: Annotated[int, typer.Option(help="tournament seed (all match seeds derive)")] = 1,
    mode: Annotated[Mode, typer.Option(help="rsoccer, match or official")] = Mode.MATCH,
    steps: Annotated[int | None, typer.Option(help="match length (default: the mode's)")] = None,
    name: Annotated[str | None, typer.Option(help="a name to show")] = None,
    variation: Annotated[
        Variation | None,
        typer.Option(
            help="opening perturbations and noise: deterministic, standard or noisy (default: "
            "standard; deterministic in rsoccer mode)"
        ),
    ] = None,
    elo0: Annotated[float, typer.Option(help="sprt: Elo of H0")] = 0.0,
    elo1: Annotated[float, typer.Option(help="sprt: Elo of H1")] = 5.0,
    alpha: Annotated[float, typer.Option(help="sprt: false positive rate")] = 0.05,
    beta: Annotated[float, typer.Option(help="sprt: false negative rate")] = 0.05,
    max_pairs: Annotated[int, typer.Option(help="sprt: cap on colour-swapped pairs")] = 500,
) -> None:
    """Plan a tournament (matches are played by `vsss tournament run`)."""
    tid, planned = schedule_or_fail(
        agents.split(","),
        name=name,
        format=format.value,
        matches_per_pair=matches_per_pair,
        seed=seed,
        mode=mode,
        match_steps=steps,
        variation=None if variation is None else variation.value,
        elo0=elo0,
        elo1=elo1,
        alpha=alpha,
        beta=beta,
        max_pairs=max_pairs,
    )
    what = f"{planned} matches planned" if format != Format.SPRT else "pairs until decided"
    console.print(f"tournament [bold]{tid}[/] created: {what}")
    console.print(f"run it with: vsss tournament run {tid}")


def play_tournament(
    tid: int,
    *,
    workers: int | None = None,
    executor: str = "local",
    address: str | None = None,
    batch_size: int = 10,
    show_progress: bool = True,
    retry_failed: bool = False,
) -> None:
    """Play a tournament with a progress bar, then print how it ended (exit 2 if it cannot
    run, 1 if the run broke off)."""
    from league.runner import RunInterrupted, TournamentError
    from league.settings import get_settings
    from league.tournaments import LeagueError, run

    db = open_league()
    columns = (
        TextColumn("[bold]tournament {task.fields[tid]}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TextColumn("failed {task.fields[failed]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    try:
        with Progress(*columns, console=console, disable=not show_progress) as bar:
            task = bar.add_task("run", total=None, tid=tid, rate="", failed=0)

            def update(p) -> None:
                rate = f"{p.matches_per_s * 60:.0f} matches/min" if p.matches_per_s else ""
                bar.update(task, total=p.planned, completed=p.finished, rate=rate, failed=p.failed)

            tournament = run(
                db, tid, data_dir=get_settings().data_dir, workers=workers, executor=executor,
                address=address, batch_size=batch_size, retry_failed=retry_failed,
                on_progress=update,
            )  # fmt: skip
    except (LeagueError, TournamentError) as err:
        raise fail(str(err)) from None
    except RunInterrupted as err:
        raise fail(str(err), code=1) from None
    finally:
        db.dispose()
    console.print(
        f"tournament {tid}: {tournament.status}, {tournament.finished}/{tournament.planned} "
        f"matches ({tournament.failed} failed)"
    )
    if tournament.result:
        print_sprt(tournament.result)


@tournament_app.command("run")
def tournament_run(
    tid: Annotated[int, typer.Argument(help="tournament id")],
    workers: Annotated[int | None, typer.Option(help="worker processes (default: cores)")] = None,
    executor: Annotated[ExecutorKind, typer.Option(help="local or ray")] = ExecutorKind.LOCAL,
    address: Annotated[str | None, typer.Option(help="ray: auto or ray://host:port")] = None,
    batch_size: Annotated[int, typer.Option(help="matches per lockstep batch")] = 10,
    retry_failed: Annotated[
        bool, typer.Option(help="play its failed matches again (once their cause is fixed)")
    ] = False,
) -> None:
    """Play a tournament's pending matches; safe to kill and run again."""
    check_workers(workers)
    if batch_size < 1:
        raise typer.BadParameter("batch size must be at least 1", param_hint="--batch-size")
    play_tournament(
        tid,
        workers=workers,
        executor=executor.value,
        address=address,
        batch_size=batch_size,
        retry_failed=retry_failed,
    )
    print_leaderboard(tid)


@tournament_app.command("status")
def tournament_status(tid: Annotated[int, typer.Argument(help="tournament id")]) -> None:
    """Status, progress and ETA of a tournament."""
    from league.models import Tournament
    from league.store import count_matches
    from league.tournaments import progress_of

    db = open_league()
    try:
        with db.session() as session:
            t = session.get(Tournament, tid)
            if t is None:
                raise fail(f"no tournament with id {tid}")
            counts = count_matches(session, tid)
            labels = [e.agent.label for e in t.entries]
            progress = progress_of(t)
    finally:
        db.dispose()
    console.print(f"[bold]{t.id}[/] {t.name} ({t.format}, seed {t.seed}): [bold]{t.status}[/]")
    console.print(f"agents: {', '.join(labels)}")
    console.print(
        f"matches: {counts['finished']} finished, {counts['failed']} failed, "
        f"{counts['running']} running, {counts['pending']} pending (of {t.planned} planned)"
    )
    if progress.eta_s is not None:
        rate = progress.matches_per_s * 60
        console.print(f"rate {rate:.0f} matches/min, ETA {progress.eta_s:.0f} s")
    if t.result:
        print_sprt(t.result)
    print_repeats(tid)


@tournament_app.command("cancel")
def tournament_cancel(tid: Annotated[int, typer.Argument(help="tournament id")]) -> None:
    """Cancel a pending or running tournament; its played matches stay recorded.

    A runner playing it stops after its batches in flight."""
    from league.tournaments import LeagueError, cancel

    db = open_league()
    try:
        status = cancel(db, tid, user=None)
    except LeagueError as err:
        raise fail(str(err)) from None
    finally:
        db.dispose()
    console.print(f"tournament {tid}: {status}")


@tournament_app.command("list")
def tournament_list() -> None:
    """All tournaments, newest first."""
    from sqlalchemy import select

    from league.models import Tournament

    db = open_league()
    table = Table(box=box.SIMPLE_HEAD)
    for name in ("id", "name", "format", "status", "done", "failed", "planned", "created"):
        table.add_column(name, no_wrap=name != "name")
    with db.session() as session:
        for t in session.scalars(select(Tournament).order_by(Tournament.id.desc())):
            table.add_row(
                str(t.id),
                t.name,
                t.format,
                t.status,
                str(t.finished),
                str(t.failed),
                str(t.planned),
                f"{t.created_at:%Y-%m-%d %H:%M}",
            )
    console.print(table)
    db.dispose()


def print_repeats(tid: int, *, table: bool = False) -> None:
    """Distinct games per pairing: a warning for each pairing that replayed games (and with
    `table`, every pairing's count)."""
    from league.leaderboard import distinct_games

    db = open_league()
    try:
        with db.session() as session:
            pairings = distinct_games(session, tournament_id=tid)
    finally:
        db.dispose()
    if pairings.empty:
        return
    total, distinct = int(pairings["games"].sum()), int(pairings["distinct"].sum())
    console.print(f"distinct games: {distinct} of {total} finished")
    if table:
        console.print(_table(pairings, title="distinct games per pairing"))
    for r in pairings[pairings["repeated"] > 0].itertuples(index=False):
        console.print(
            f"warning: {r.agent_a} vs {r.agent_b} played {r.games} games but only {r.distinct} "
            "distinct ones: its intervals count the distinct games (replay it under the "
            "standard variation for more)",
            style="yellow", markup=False, soft_wrap=True,
        )  # fmt: skip


def print_sprt(result: dict[str, Any]) -> None:
    decision = {"H1": "H1 accepted", "H0": "H0 accepted", None: "undecided"}[result["decision"]]

    def num(key: str, fmt: str) -> str:  # None: stored open (no data, or infinite)
        value = result.get(key)
        return "n/a" if value is None else format(value, fmt)

    console.print(
        f"SPRT {result['agent']} vs {result['opponent']}: {decision}, LLR {num('llr', '.2f')} "
        f"in [{num('lower', '.2f')}, {num('upper', '.2f')}], {result['pairs']} pairs "
        f"{result['pentanomial']}, Elo {num('elo', '+.1f')} "
        f"[{num('elo_low', '+.1f')}, {num('elo_high', '+.1f')}]",
        markup=False,  # the brackets are intervals, not rich markup
        soft_wrap=True,
    )


def _emit(frame: pd.DataFrame, output: Output, *, title: str) -> None:
    if output is Output.CSV:
        typer.echo(frame.to_csv(index=False), nl=False)
    elif output is Output.JSON:
        typer.echo(frame.to_json(orient="records", indent=2))
    else:
        console.print(_table(frame, title=title))


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 10 else f"{value:.0f}"
    return str(value)


def _table(frame: pd.DataFrame, *, title: str) -> Table:
    table = Table(*map(str, frame.columns), title=title)
    for row in frame.itertuples(index=False):
        table.add_row(*(_cell(v) for v in row))
    return table


def print_leaderboard(
    tournament: int | None, output: Output = Output.TABLE, *, wide: bool = False
) -> None:
    """A leaderboard: every recorded match's, or one tournament's."""
    from league.leaderboard import leaderboard

    db = open_league()
    with db.session() as session:
        board = leaderboard(session, tournament_id=tournament)
    db.dispose()
    if output is not Output.TABLE:
        _emit(board, output, title="")
        return
    title = f"tournament {tournament}" if tournament is not None else "all recorded matches"
    if board.empty:
        console.print(f"no finished matches ({title})")
        return
    table = board_table(board, title=f"leaderboard, {title}", wide=wide)
    (print_whole if wide else console.print)(table)
    note = "Elo: Bradley-Terry-Davidson fit on all results, 95 % bootstrap interval; "
    note += "points: 1 a win, 1/2 a draw"
    if wide:
        note += "; poss.: clock-time possession; KPI means per match (CIs: --format csv|json)"
    else:
        note += " (KPIs: --wide)"
    console.print(note, markup=False)


def board_table(board: pd.DataFrame, *, title: str, wide: bool = False) -> Table:
    """The leaderboard as a rich table: rank, agent, Elo with its interval, W/D/L and points,
    which fit 80 columns; `wide` adds the score, goals and KPI means."""
    table = Table(title=title, box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False)
    table.add_column("#", justify="right", no_wrap=True)
    table.add_column("agent", no_wrap=True)
    table.add_column("Elo [95 % CI]", justify="right", no_wrap=True)
    table.add_column("W/D/L", justify="right", no_wrap=True)
    table.add_column("points", justify="right", no_wrap=True)
    extra = ("score", "GF:GA", "poss.", "passes", "int.") if wide else ()
    for name in extra:
        table.add_column(name, justify="right", no_wrap=True)
    for rank, r in enumerate(board.itertuples(index=False), start=1):
        cells = [
            str(rank),
            r.agent,
            f"{r.elo:+.0f} [{r.elo_low:+.0f}, {r.elo_high:+.0f}]",
            f"{r.wins}/{r.draws}/{r.losses}",
            f"{r.wins + r.draws / 2:g}",
        ]
        if wide:
            cells += [
                f"{r.score:.0%}",
                f"{r.goals_for}:{r.goals_against}",
                _mean(r.possession, pct=True),
                _mean(r.passes),
                _mean(r.interceptions),
            ]
        table.add_row(*cells)
    return table


def matrix_table(
    frame: pd.DataFrame, ranks: dict[str, int], *, title: str, fmt: str, wide: bool = False
) -> Table:
    """A head-to-head matrix (agents by agents) in the board's order: its columns headed by
    rank numbers, so that nine agents fit 80 columns (`wide`: by name)."""
    order = sorted(frame.index, key=lambda agent: ranks.get(agent, len(ranks) + 1))
    frame = frame.reindex(index=order, columns=order)
    table = Table(
        title=title, box=box.SIMPLE_HEAD, padding=0, pad_edge=False, min_width=len(title) + 2
    )
    table.add_column("", no_wrap=True)
    for agent in order:
        table.add_column(
            agent if wide else str(ranks.get(agent, "")), justify="right", no_wrap=True
        )
    for agent, row in frame.iterrows():
        label = agent if wide else f"{ranks.get(agent, '')} {agent}"
        table.add_row(label, *("" if pd.isna(v) else format(v, fmt) for v in row))
    return table


def _mean(value: float | None, *, pct: bool = False) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.0%}" if pct else f"{value:.1f}"


def leaderboard_command(
    tournament: Annotated[int | None, typer.Option(help="one tournament (default: all)")] = None,
    format: Annotated[Output, typer.Option(help="table, csv or json")] = Output.TABLE,
    wide: Annotated[bool, typer.Option("--wide", help="add the score, goals and KPIs")] = False,
) -> None:
    """Ratings with 95 % intervals, W/D/L and points of every agent that played (goals and
    KPIs with --wide)."""
    print_leaderboard(tournament, format, wide=wide)


@report_app.command("match")
def report_match(
    match_id: Annotated[int, typer.Argument(help="match id")],
    format: Annotated[Output, typer.Option(help="table, csv or json")] = Output.TABLE,
) -> None:
    """A match's result and KPIs, per team and per robot."""
    from league.models import Match
    from league.queries import events_frame, robot_kpi_frame, team_kpi_frame

    db = open_league()
    with db.session() as session:
        m = session.get(Match, match_id)
        if m is None:
            raise fail(f"no match with id {match_id}")
        info = {
            "match_id": m.id,
            "tournament_id": m.tournament_id,
            "blue": m.blue.label,
            "yellow": m.yellow.label,
            "status": m.status,
            "score": [m.score_blue, m.score_yellow],
            "ended": m.ended,
            "winner": m.winner,
            "seed": m.seed,
            "steps": m.steps,
            "error": m.error,
        }
        teams = team_kpi_frame(session).query("match_id == @match_id")
        robots = robot_kpi_frame(session, match_id)
        events = events_frame(session, match_id)
    db.dispose()
    teams = teams.drop(columns=["id", "match_id", "agent_id"], errors="ignore")
    if format is Output.JSON:
        out = {
            **info,
            "teams": json.loads(teams.to_json(orient="records")),
            "robots": json.loads(robots.to_json(orient="records")),
            "events": json.loads(events.to_json(orient="records")),
        }
        typer.echo(json.dumps(out, indent=2))
        return
    if format is Output.CSV:
        _emit(teams, format, title="")
        return
    score = f"{m.score_blue} - {m.score_yellow}" if m.status == "finished" else m.status
    console.print(f"match {m.id}: [blue]{info['blue']}[/] {score} [yellow]{info['yellow']}[/]")
    if m.error:
        console.print(f"[red]failed:[/] {m.error}")
        return
    console.print(f"seed {m.seed}, {m.steps} steps, {m.ended}")
    by_kpi = teams.drop(columns=["zones"], errors="ignore").set_index("side").T
    console.print(_table(by_kpi.reset_index(names="kpi"), title="teams"))
    console.print(_table(robots, title="robots"))
    kinds = events["kind"].value_counts().rename_axis("event").reset_index(name="count")
    console.print(_table(kinds, title="events"))


@report_app.command("tournament")
def report_tournament(
    tid: Annotated[int, typer.Argument(help="tournament id")],
    format: Annotated[Output, typer.Option(help="table, csv or json")] = Output.TABLE,
    wide: Annotated[
        bool, typer.Option("--wide", help="KPIs on the board, agent names on the columns")
    ] = False,
) -> None:
    """A tournament's leaderboard and its head-to-head tables (the columns numbered by the
    board's ranks; KPIs with --wide)."""
    from analytics.ratings import head_to_head
    from league.leaderboard import distinct_games, leaderboard
    from league.models import Tournament
    from league.queries import games_frame

    db = open_league()
    with db.session() as session:
        t = session.get(Tournament, tid)
        if t is None:
            raise fail(f"no tournament with id {tid}")
        board = leaderboard(session, tournament_id=tid)
        games = games_frame(session, tournament_id=tid)
        repeats = distinct_games(session, tournament_id=tid)
        header = {"tournament_id": t.id, "name": t.name, "format": t.format, "status": t.status}
        result = t.result
    db.dispose()
    points, goals = head_to_head(games) if not games.empty else (pd.DataFrame(), pd.DataFrame())
    if format is Output.JSON:
        out = {
            **header,
            "result": result,
            "leaderboard": json.loads(board.to_json(orient="records")),
            "head_to_head_points": json.loads(points.to_json()),
            "head_to_head_goal_diff": json.loads(goals.to_json()),
            "distinct_games": json.loads(repeats.to_json(orient="records")),
        }
        typer.echo(json.dumps(out, indent=2))
        return
    if format is Output.CSV:
        _emit(board, format, title="")
        return
    console.print(f"[bold]{t.id}[/] {header['name']} ({t.format}): {t.status}")
    print_leaderboard(tid, wide=wide)
    if not points.empty:
        ranks = {agent: i for i, agent in enumerate(board["agent"], start=1)}
        for frame, title, fmt in (
            (points, "mean points", ".1f"),
            (goals, "goal difference", "+.1f"),
        ):
            table = matrix_table(frame, ranks, title=f"{title}, row vs column", fmt=fmt, wide=wide)
            (print_whole if wide else console.print)(table)
    if result:
        print_sprt(result)
    print_repeats(tid, table=wide)
