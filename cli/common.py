"""What every command group shares: the console, failing with a message, opening the league,
and the choices several commands offer."""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

import typer
from rich.console import Console

if TYPE_CHECKING:
    from league.db import Database

console = Console()


class ExecutorKind(enum.StrEnum):
    LOCAL = "local"
    RAY = "ray"


class Output(enum.StrEnum):
    TABLE = "table"
    CSV = "csv"
    JSON = "json"


def print_whole(renderable: object) -> None:
    """Print a table at its natural width, past the terminal's if need be (the `--wide`
    views: whole cells that a wide terminal or a pager shows, never cut to `…`)."""
    from rich.measure import Measurement

    width = Measurement.get(console, console.options.update_width(1000), renderable).maximum
    # a console of its own: print(width=...) would clamp it to the terminal's, and setting
    # the shared console's width would fix it for good (it follows the terminal otherwise)
    wide = Console(width=max(console.width, width), color_system=console.color_system)
    wide.print(renderable, crop=False)


def reflow(doc: str) -> str:
    """A docstring as paragraphs without their hard line breaks: typer's rich help joins
    the first paragraph's lines but prints the later ones' as they are, mid-sentence at any
    width. Paragraphs starting with `\\b` (click's "keep as is") are kept."""
    import inspect

    paragraphs = inspect.cleandoc(doc).split("\n\n")
    return "\n\n".join(p if p.startswith("\b") else " ".join(p.split()) for p in paragraphs)


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print `message` in red, whole however wide the terminal, and return the exit to raise
    (`raise fail(...)`): 2 for input the user can fix, 1 for a run that broke off."""
    console.print(message, style="red", markup=False, soft_wrap=True)
    return typer.Exit(code)


def one_line(err: BaseException) -> str:
    """An exception's first non-empty line (Ray's and others' span many)."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return lines[0] if lines else type(err).__name__


def open_league() -> Database:
    """The league database the settings name, migrated; a clear exit 2 if it cannot open."""
    from league.db import DatabaseError, open_database

    try:
        return open_database()
    except DatabaseError as err:
        raise fail(str(err)) from None


def check_workers(workers: int | None) -> None:
    if workers is not None and workers < 1:
        raise typer.BadParameter("workers must be at least 1", param_hint="--workers")
