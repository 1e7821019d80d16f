"""Rule-based VSSS teams: `ScriptedTeam` (goalkeeper, defender and attacker, see
`team.ScriptedTeam`) and `ChaseTeam`, three ball chasers to measure it against. Both are
compiled by numba on first use (`jit`); `warm()` does that ahead of time."""

from agents.scripted.chase import ChaseTeam
from agents.scripted.team import ScriptedTeam

__all__ = ["ChaseTeam", "ScriptedTeam", "warm"]


def warm() -> None:
    """Compile the arena's kernels and both teams now (or load them from numba's cache;
    building a team does its part): `make` runs this once after installing, and the Docker
    image when it is built, so that no first match waits for the compiler."""
    from arena.warm import warm as warm_arena

    warm_arena()
    ScriptedTeam()
    ChaseTeam()
