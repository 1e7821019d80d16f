"""Rule-based VSSS teams: `ScriptedTeam` (goalkeeper, defender and attacker, see
`team.ScriptedTeam`) and `ChaseTeam`, three ball chasers to measure it against. Both are
compiled by numba on first use (`jit`); `warm()` does that ahead of time."""

from agents.scripted.chase import ChaseTeam
from agents.scripted.team import ScriptedTeam

__all__ = ["ChaseTeam", "ScriptedTeam", "warm"]


def warm() -> None:
    """Compile both teams now (or load them from numba's cache; building a team does it):
    `make` runs this once after installing, so that the first match does not wait for the
    compiler."""
    ScriptedTeam()
    ChaseTeam()
