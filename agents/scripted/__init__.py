"""Rule-based VSSS teams: `ScriptedTeam` (goalkeeper, defender and attacker, see
`team.ScriptedTeam`) and `ChaseTeam`, three ball chasers to measure it against."""

from agents.scripted.chase import ChaseTeam
from agents.scripted.team import ScriptedTeam

__all__ = ["ChaseTeam", "ScriptedTeam"]
