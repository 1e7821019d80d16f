"""Built-in teams by name, and `make_team` that turns a name or a bundle path into a Team."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.base import RandomTeam, StillTeam, Team


def _scripted(**params: Any) -> Team:
    from agents.scripted import ScriptedTeam

    return ScriptedTeam(**params)


# name -> (factory taking the manifest's params, one-line description)
BUILTINS: dict[str, tuple[Callable[..., Team], str]] = {
    "still": (lambda **params: StillTeam(**params), "never moves"),
    "random": (lambda **params: RandomTeam(**params), "rSoccer's Ornstein-Uhlenbeck noise"),
    "scripted": (_scripted, "rule-based: keeper, defender, attacker"),
}


def make_builtin(name: str, params: dict[str, Any] | None = None) -> Team:
    """A built-in team by name; `params` are its keyword arguments."""
    try:
        factory, _ = BUILTINS[name]
    except KeyError:
        known = ", ".join(sorted(BUILTINS))
        raise ValueError(f"unknown built-in team {name!r}: expected one of {known}") from None
    try:
        return factory(**(params or {}))
    except TypeError as err:
        raise ValueError(f"bad parameters for built-in team {name!r}: {err}") from None


SHIPPED_DIR = Path(__file__).parent / "bundles"


def shipped_bundles() -> list[Path]:
    """The bundle directories shipped in agents/bundles/, by name."""
    if not SHIPPED_DIR.is_dir():
        return []
    return sorted(p for p in SHIPPED_DIR.iterdir() if (p / "agent.toml").is_file())


def make_team(spec: str | Path) -> Team:
    """A built-in team's name, a shipped bundle's directory name, or the path of a bundle
    (directory or .zip), as a Team."""
    if isinstance(spec, str) and spec in BUILTINS:
        return make_builtin(spec)
    path = Path(spec)
    shipped = SHIPPED_DIR / str(spec)
    if not path.exists() and isinstance(spec, str) and (shipped / "agent.toml").is_file():
        path = shipped
    if not path.exists():
        known = ", ".join(sorted(BUILTINS))
        raise ValueError(f"{spec!s} is neither a built-in team ({known}) nor a bundle path")
    from agents.bundle import load_team

    return load_team(path)
