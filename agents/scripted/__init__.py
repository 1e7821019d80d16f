"""A rule-based VSSS team: goalkeeper, defender and attacker (see `team.ScriptedTeam`)."""

from agents.scripted.team import ScriptedTeam

__all__ = ["ScriptedTeam"]
