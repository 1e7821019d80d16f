"""`vsss demo`, `vsss match` and `vsss agents ...`: playing teams, and their bundles
(validate, pack, register, list)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from arena.config import ArenaConfig, Mode
from cli.common import check_workers, console, fail, open_league, print_whole

agents_app = typer.Typer(
    help="Agent bundles: validate, pack, register, list.", no_args_is_help=True
)


DEMO_NAME = "demo league"
DEMO_POLL_S = 1.0  # how often `vsss demo --serve` looks whether its league has ended


def demo(
    matches_per_pair: Annotated[int, typer.Option(help="matches per pairing")] = 10,
    steps: Annotated[
        int | None, typer.Option(help="match length in steps (default: the mode's)")
    ] = None,
    workers: Annotated[int | None, typer.Option(help="worker processes (default: cores)")] = None,
    seed: Annotated[int, typer.Option(help="tournament seed")] = 1,
    serve: Annotated[
        bool,
        typer.Option(
            "--serve",
            help="start the web service first and let its worker play the league in the "
            "background (the pages fill in live); Ctrl-C stops it",
        ),
    ] = False,
    host: Annotated[str, typer.Option(help="--serve: address to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="--serve: HTTP port", min=0, max=65535)] = 8000,
    viewer: Annotated[
        bool, typer.Option("--viewer/--no-viewer", help="--serve: the Rerun web viewer too")
    ] = True,
    wide: Annotated[bool, typer.Option("--wide", help="the board with the KPIs")] = False,
) -> None:
    """A demo league on the embedded database: a round robin between the built-in teams and
    every shipped bundle, then its leaderboard.

    With --serve the web service starts at once and plays the league in the background; a
    demo league of the same settings already stored is shown again (or resumed), not
    played anew. The board is printed when the league ends."""
    from agents.registry import BUILTINS, shipped_bundles

    if steps is not None and steps <= 0:
        raise typer.BadParameter("steps must be positive", param_hint="--steps")
    check_workers(workers)
    refs = sorted(BUILTINS) + [p.name for p in shipped_bundles()]
    settings = {"matches_per_pair": matches_per_pair, "seed": seed, "match_steps": steps}
    if serve:
        from cli.serve import serve as run_server

        def on_listening(url: str) -> None:
            try:
                tid = _demo_league(refs, settings)
            except typer.Exit:  # refused: the reason is printed; the pages stay up
                return
            console.print(
                f"demo league: tournament {tid}, playing in the background: "
                f"{url}/tournaments/{tid}",
                markup=False,
                soft_wrap=True,
            )
            _print_board_when_ended(tid, wide=wide)

        run_server(
            host=host,
            port=port,
            workers=workers,
            viewer=viewer,
            on_listening=on_listening,
        )
        return
    from cli.tournaments import play_tournament, print_leaderboard

    tid, planned = _schedule_demo(refs, settings)
    console.print(f"demo league: tournament {tid}, {len(refs)} agents, {planned} matches")
    play_tournament(tid, workers=workers)
    print_leaderboard(tid, wide=wide)
    console.print(f"more: vsss report tournament {tid}   vsss report match ID   vsss leaderboard")


def _schedule_demo(refs: list[str], settings: dict) -> tuple[int, int]:
    from cli.tournaments import schedule_or_fail

    return schedule_or_fail(refs, name=DEMO_NAME, format="round-robin", mode=Mode.MATCH, **settings)


def _demo_league(refs: list[str], settings: dict) -> int:
    """The newest stored demo league of these settings that did not fail or get cancelled,
    or a new one: a second `make demo` shows the first one's results (or resumes it)."""
    from sqlalchemy import select

    from cli.common import open_league
    from league.models import Tournament
    from league.tournaments import FINAL_STATUSES

    db = open_league()
    try:
        with db.session() as session:
            query = select(Tournament).where(Tournament.name == DEMO_NAME)
            for t in session.scalars(query.order_by(Tournament.id.desc())):
                same = all(t.config.get(key) == value for key, value in settings.items())
                same = same and len(t.config.get("agents", ())) == len(refs)
                if same and t.status not in FINAL_STATUSES[1:]:
                    return t.id
    finally:
        db.dispose()
    return _schedule_demo(refs, settings)[0]


def _print_board_when_ended(tid: int, *, wide: bool) -> None:
    """Wait for the tournament to end (the worker plays it), then print its board."""
    from cli.common import open_league
    from cli.tournaments import print_leaderboard
    from league.models import Tournament
    from league.tournaments import FINAL_STATUSES

    db = open_league()
    try:
        while True:
            with db.session() as session:
                t = session.get(Tournament, tid)
                status, done, planned = t.status, t.finished, t.planned
            if status in FINAL_STATUSES:
                break
            time.sleep(DEMO_POLL_S)
    finally:
        db.dispose()
    console.print(f"demo league: {status}, {done}/{planned} matches")
    print_leaderboard(tid, wide=wide)
    console.print("the pages stay up: Ctrl-C stops the service")


def match_command(
    blue: Annotated[str, typer.Argument(help="built-in team name or bundle path")],
    yellow: Annotated[str, typer.Argument(help="built-in team name or bundle path")],
    seed: Annotated[int, typer.Option(help="match seed")] = 7,
    steps: Annotated[int | None, typer.Option(help="match length (default: the mode's)")] = None,
    mode: Annotated[Mode, typer.Option(help="match or official")] = Mode.MATCH,
    step_budget_ms: Annotated[float, typer.Option(help="per-step time budget per team")] = 25.0,
    max_faults: Annotated[int, typer.Option(help="faults before a team forfeits")] = 20,
    rerun: Annotated[
        str | None, typer.Option(help="stream it live to Rerun: spawn, a URL or a .rrd file")
    ] = None,
) -> None:
    """Play one match between two teams and print the score and the teams' statistics."""
    from agents.manifest import BundleError
    from agents.play import play_match, team_summary
    from agents.registry import make_team

    if steps is not None and steps <= 0:
        raise typer.BadParameter("steps must be positive", param_hint="--steps")
    if seed < 0:
        raise typer.BadParameter("seed must be non-negative", param_hint="--seed")
    teams = {}
    for side, spec in (("blue", blue), ("yellow", yellow)):
        try:
            teams[side] = make_team(spec)
        except (BundleError, ValueError) as err:
            console.print(f"[red]cannot load {side} team {spec!r}:[/] {err}")
            raise typer.Exit(2) from None
    cfg = ArenaConfig(mode=mode, match_steps=steps)
    on_step = _live_viewer(rerun, cfg, f"{blue}-vs-{yellow}-{seed}", teams) if rerun else None
    try:
        report = play_match(
            teams["blue"],
            teams["yellow"],
            cfg=cfg,
            seed=seed,
            step_budget_s=step_budget_ms / 1e3,
            max_faults=max_faults,
            on_step=on_step,
        )
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None
    if on_step is not None:
        on_step.recording.flush()
    ended = "full time" if report.ended == "full_time" else f"{report.forfeited} forfeited"
    console.print(
        f"[blue]{blue}[/] {report.score[0]} - {report.score[1]} [yellow]{yellow}[/]  "
        f"({mode.value}, seed {seed}, {report.steps} steps, {ended}, {report.wall_s:.1f} s)"
    )
    summary = team_summary(report)
    table = Table("", f"blue ({blue})", f"yellow ({yellow})")
    for key in ("goals", "possession", "passes", "interceptions", "shots", "touches", "faults"):
        b, y = summary["blue"][key], summary["yellow"][key]
        cell = (lambda v: f"{v:.0%}") if key == "possession" else (lambda v: str(int(v)))
        table.add_row(key, cell(b), cell(y))
    console.print(table)


def coach_view(teams: dict) -> dict:
    """{side: {"subtasks", "zones"}} for the teams that expose a coach's last decision."""
    out = {}
    for side, team in teams.items():
        state = getattr(team, "coach_state", None)
        if state is not None:
            out[side] = {"subtasks": state.subtasks, "zones": state.zone_probs}
    return out


def _live_viewer(target: str, cfg: ArenaConfig, recording_id: str, teams: dict | None = None):
    """An on_step hook that logs every step of the match to a Rerun recording, with the
    coach's decisions of a team that has one (P-HRL's `coach_state`)."""
    from arena.replay import ReplayLogger, open_recording

    try:
        recording = open_recording(target, recording_id=recording_id)
    except (ImportError, RuntimeError, ValueError) as err:
        console.print(f"[red]cannot reach a Rerun viewer: {err}[/]")
        raise typer.Exit(2) from None
    logger = ReplayLogger(recording, cfg)
    logger.log_field()

    def on_step(_: int, result) -> None:
        state = result.state
        logger.log_frame(
            state.step,
            ball_xy=state.ball[:2],
            robots=state.robots[:, :3],
            score=state.score,
            events=result.events,
            coach=coach_view(teams or {}),
        )

    on_step.recording = recording
    return on_step


@agents_app.command("validate")
def agents_validate(path: Annotated[Path, typer.Argument(help="bundle directory or .zip")]) -> None:
    """Check a bundle completely (files, manifest, weights, a 50-step smoke run)."""
    from agents.bundle import validate_bundle
    from agents.manifest import BundleError

    try:
        bundle = validate_bundle(path)
    except BundleError as err:
        console.print(f"[red]invalid ({type(err).__name__}):[/] {err}")
        raise typer.Exit(1) from None
    m = bundle.manifest
    console.print(f"[green]valid[/] {m.name} {m.version} ({m.kind}) by {m.author}")
    console.print(f"sha256 {bundle.sha256}")


@agents_app.command("pack")
def agents_pack(
    directory: Annotated[Path, typer.Argument(help="bundle directory")],
    out: Annotated[Path, typer.Option("-o", "--out", help="the .zip to write")],
) -> None:
    """Validate a bundle directory and pack it into a deterministic .zip."""
    from agents.bundle import pack_bundle
    from agents.manifest import BundleError

    try:
        bundle = pack_bundle(directory, out)
    except BundleError as err:
        console.print(f"[red]not packed ({type(err).__name__}):[/] {err}")
        raise typer.Exit(1) from None
    console.print(f"packed {bundle.manifest.name} {bundle.manifest.version} -> {out}")
    console.print(f"sha256 {bundle.sha256}")


@agents_app.command("register")
def agents_register(
    ctx: typer.Context,
    path: Annotated[Path, typer.Argument(help="bundle directory or .zip")],
    ladder: Annotated[
        bool,
        typer.Option(
            "--ladder/--no-ladder",
            help="join the standing ladder, rated automatically (--no-ladder: stay off it)",
        ),
    ] = True,
) -> None:
    """Validate a bundle completely and register it in the league as the operator's agent,
    on the standing ladder unless --no-ladder is given. A bundle registered before is the
    same agent, and keeps its own ladder setting."""
    from sqlalchemy import func, select

    from league.models import Agent
    from league.registration import AgentRefError, register_bundle

    db = open_league()
    try:
        with db.session() as session:
            newest = session.scalar(select(func.max(Agent.id))) or 0
            try:
                agent = register_bundle(session, path, ladder=ladder)
            except AgentRefError as err:
                raise fail(str(err)) from None
            created = agent.id > newest
            label, agent_id, joined = agent.label, agent.id, bool(agent.ladder)
    finally:
        db.dispose()
    verb = "registered" if created else "already registered:"
    place = "on the ladder" if joined else "off the ladder"
    source = ctx.get_parameter_source("ladder")  # by name: typer vendors its own click
    if not created and joined != ladder and source is not None and source.name != "DEFAULT":
        # the flag was given and not applied: say so rather than let it pass for done
        flag = "--ladder" if ladder else "--no-ladder"
        place += f" (its setting kept: {flag} applies to a new agent only)"
    console.print(f"{verb} {label} (agent {agent_id}), {place}", markup=False)


@agents_app.command("list")
def agents_list(
    wide: Annotated[bool, typer.Option("--wide", help="add each bundle's folder")] = False,
) -> None:
    """The built-in teams and the bundles shipped with vsss-league."""
    from agents.bundle import load_bundle
    from agents.manifest import BundleError
    from agents.registry import BUILTINS, shipped_bundles

    table = Table(box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("name", no_wrap=True)
    table.add_column("kind", no_wrap=True)
    if wide:
        table.add_column("source", no_wrap=True)
    table.add_column("description", overflow="fold")
    for name, (_, description) in sorted(BUILTINS.items()):
        table.add_row(name, "built-in", *([""] if wide else []), description)
    bundles = shipped_bundles()
    for path in bundles:
        try:
            m = load_bundle(path).manifest
        except BundleError as err:
            row = (path.name, "?", f"[red]invalid: {escape(str(err))}[/]")
        else:
            row = (m.name, m.kind, escape(m.description))
        table.add_row(*row[:2], *([str(path)] if wide else []), row[2])
    if wide:
        print_whole(table)
        return
    console.print(table)
    if bundles:
        folder = bundles[0].parent
        console.print(f"shipped bundles: {folder}/NAME (--wide for each)", markup=False)
