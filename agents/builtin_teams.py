"""The built-in teams by name: the table the `scripted` bundle kind and `make_team` share.

Kept apart from `agents.registry`, which also loads bundles, so that the scripted kind can
build a built-in team without importing the bundle loader that imports the kinds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from agents.base import RandomTeam, StillTeam, Team


def _scripted(**params: Any) -> Team:
    # imported on use: the rule-based teams are the built-ins with modules of their own
    from agents.scripted import ScriptedTeam

    return ScriptedTeam(**params)


def _chase(**params: Any) -> Team:
    from agents.scripted import ChaseTeam

    return ChaseTeam(**params)


# name -> (factory taking the manifest's params, one-line description)
BUILTINS: dict[str, tuple[Callable[..., Team], str]] = {
    "still": (lambda **params: StillTeam(**params), "never moves"),
    "random": (lambda **params: RandomTeam(**params), "rSoccer's Ornstein-Uhlenbeck noise"),
    "scripted": (_scripted, "rule-based: keeper, defender, attacker"),
    "chase": (_chase, "all three robots drive straight at the ball (a yardstick)"),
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
