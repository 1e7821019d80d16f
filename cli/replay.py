"""`vsss replay MATCH_ID`: a stored match as a Rerun recording, or its re-simulation check."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import console, open_league


def replay_command(
    match_id: Annotated[int, typer.Argument(help="match id")],
    out: Annotated[Path | None, typer.Option("-o", "--out", help="the .rrd file to write")] = None,
    spawn: Annotated[bool, typer.Option(help="open a Rerun viewer and stream to it")] = False,
    connect: Annotated[str | None, typer.Option(help="stream to a viewer at this URL")] = None,
    verify: Annotated[
        bool,
        typer.Option(
            help="re-simulate the match and check it against its trajectory (exit 0 "
            "identical, 1 a mismatch or no replay, 3 recorded by an older arena)"
        ),
    ] = False,
) -> None:
    """Write a recorded match as a Rerun .rrd (default match-ID.rrd), stream it to a viewer,
    or `--verify` it by re-simulation."""
    from league.replays import ReplayError, load_stored_match, verify_match
    from league.settings import get_settings

    if sum((out is not None, spawn, connect is not None)) > 1:
        raise typer.BadParameter("give at most one of --out, --spawn and --connect")
    data_dir = get_settings().data_dir
    db = open_league()
    try:
        if verify:
            result = verify_match(db, match_id, data_dir=data_dir)
            if result.outdated:  # played by an older arena: nothing to compare it with
                console.print("[yellow]NOT RE-SIMULATED[/] " + result.message, soft_wrap=True)
                raise typer.Exit(3)
            console.print(
                ("[green]verified[/] " if result.ok else "[red]MISMATCH[/] ") + result.message
            )
            if not result.ok:
                raise typer.Exit(1)
            return
        try:
            stored = load_stored_match(db, match_id, data_dir=data_dir)
        except ReplayError as err:
            console.print(f"[red]{err}[/]")
            raise typer.Exit(2) from None
    finally:
        db.dispose()
    _send(stored, out=out, spawn=spawn, connect=connect)


def _send(stored, *, out: Path | None, spawn: bool, connect: str | None) -> None:
    from arena.replay import open_recording, record_trajectory, write_rrd
    from league.replays import coach_track

    coach = coach_track(stored)
    recording_id = f"match-{stored.match_id}"
    if spawn or connect:
        try:
            recording = open_recording("spawn" if spawn else connect, recording_id=recording_id)
        except (ImportError, RuntimeError, ValueError) as err:
            console.print(f"[red]cannot reach a Rerun viewer: {err}[/]")
            raise typer.Exit(2) from None
        record_trajectory(recording, stored.trajectory, stored.events, stored.cfg, coach=coach)
        recording.flush()
        console.print(f"match {stored.match_id} sent to the viewer")
        return
    path = out or Path(f"match-{stored.match_id}.rrd")
    write_rrd(path, stored.trajectory, stored.events, stored.cfg, recording_id=recording_id,
              coach=coach)  # fmt: skip
    console.print(
        f"match {stored.match_id} ({stored.blue} vs {stored.yellow}, {stored.trajectory.steps} "
        f"steps) -> {path} ({path.stat().st_size / 1e6:.2f} MB); open it with: rerun {path}",
        soft_wrap=True,
    )
