"""Built-in teams by name, and `make_team` that turns a name or a bundle path into a Team.

`BUILTINS` and `make_builtin` live in `agents.builtin_teams` (the scripted bundle kind needs
them below the bundle loader) and are re-exported here, where callers look for them.
"""

from __future__ import annotations

from pathlib import Path

from agents.base import Team
from agents.builtin_teams import BUILTINS, make_builtin
from agents.bundle import load_team

__all__ = ["BUILTINS", "SHIPPED_DIR", "make_builtin", "make_team", "shipped_bundles"]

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
    return load_team(path)
