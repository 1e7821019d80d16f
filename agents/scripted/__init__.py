"""Rule-based VSSS teams: `ScriptedTeam` (goalkeeper, defender and attacker, see
`team.ScriptedTeam`) and `ChaseTeam`, three ball chasers to measure it against. Both are
compiled by numba on first use (`jit`); `warm()` does that ahead of time."""

from agents.scripted.chase import ChaseTeam
from agents.scripted.team import ScriptedTeam

__all__ = ["ChaseTeam", "ScriptedTeam", "warm"]


def warm() -> None:
    """Compile both teams now (or load them from numba's cache): `make` runs this once after
    installing, so that the first match does not wait for the compiler."""
    import numpy as np

    from agents.base import TeamObservation
    from arena.state import WorldState

    robots = np.zeros((6, 6))
    robots[:, 0] = np.linspace(-0.6, 0.6, 6)
    state = WorldState(step=0, sim_time_s=0.0, ball=np.zeros(4), robots=robots)
    observation = TeamObservation(side="blue", step=0, obs=np.zeros((3, 40)), state=state)
    for team in (ScriptedTeam(), ChaseTeam()):
        team.act(observation)
        team.reset_batch([0])
        team.act_batch([observation])
