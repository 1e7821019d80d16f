"""`ChaseTeam`: all three robots drive straight at the ball, a yardstick for `ScriptedTeam`.

No roles, no aim and no goalkeeper: each robot heads for the ball at full speed with the same
go-to-point controller the scripted team uses (driving backwards when that is quicker). From
its own kickoff the striker, placed just behind the ball and facing the opponent goal, pushes
the ball straight at that goal; a benchmark team that leaves the centre open concedes it.
"""

from __future__ import annotations

import numpy as np

from agents.base import BaseTeam, TeamObservation
from agents.scripted import control
from arena.jit import jit
from arena.observe import ACTION_SHAPE


class ChaseTeam(BaseTeam):
    """Three ball chasers, from the privileged world state (deterministic, stateless)."""

    name = "chase"
    privileged = True

    def __init__(self) -> None:
        # `chase`'s arguments are always these types (see team.ScriptedTeam), and it is
        # compiled when the team is built, not in its first timed act
        self._robots = np.zeros((6, 6))
        self._out = np.zeros(ACTION_SHAPE, dtype=np.float32)
        chase(self._robots, 0.0, 0.0, self._out)

    def act(self, observation: TeamObservation) -> np.ndarray:
        state = observation.state
        if state is None:
            raise ValueError("ChaseTeam is privileged: it needs TeamObservation.state")
        self._robots[:] = state.robots
        chase(self._robots, float(state.ball[0]), float(state.ball[1]), self._out)
        return self._out.copy()


@jit
def chase(robots, bx: float, by: float, out) -> None:
    """Each own robot (rows 0 to 2) pushing through the ball, wheels bounded into `out`."""
    for r in range(3):
        left, right = control.push_toward(robots[r], bx, by)
        out[r, 0] = control.bounded(left)
        out[r, 1] = control.bounded(right)
