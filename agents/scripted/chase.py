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


class ChaseTeam(BaseTeam):
    """Three ball chasers, from the privileged world state (deterministic, stateless)."""

    name = "chase"
    privileged = True

    def act(self, observation: TeamObservation) -> np.ndarray:
        state = observation.state
        if state is None:
            raise ValueError("ChaseTeam is privileged: it needs TeamObservation.state")
        bx, by = float(state.ball[0]), float(state.ball[1])
        out = np.array(
            [control.push_toward(robot, bx, by) for robot in state.robots[:3].tolist()],
            dtype=np.float32,
        )
        return np.clip(np.nan_to_num(out), -1.0, 1.0)
