"""The other team's kickoff: noticing it from the world state, and walling the centre off.

At a kickoff the ball rests on the centre spot with the kicking team's striker 0.10 m behind
it, facing the defenders' goal; the two defending field players stand at (-0.30, +-0.15), clear
of the centre circle, which leaves a 0.30 m gap straight down the middle. A striker that simply
drives on scores through that gap about 49 steps after the whistle (1.2 s). So at the whistle
both field players close the gap: side by side across the ball's line at `WALL_X_M`, too close
together for the ball to pass between them, then they push back at the ball. The wall stands
for `WINDOW_STEPS` (1 s) unless the ball is cleared or was never played; then the ordinary
roles take over.

Compiled plain floats (`jit`): robots are (6, 6) rows in the team's frame, own first; the
wall's memory is three counters of the team's (`team.Memory`): its clock (`steps`, -1 while
it is down), the steps since the whistle and whether the last state was a placement.
"""

from __future__ import annotations

from agents.scripted import control
from agents.scripted.control import Wheels
from agents.scripted.geometry import ROBOT_HALF_M, hypot
from arena.jit import jit

CENTRE_M = 0.05  # the ball this close to the centre spot, at rest: a kickoff placement
STILL_MPS = 0.02
KICKER_M = 0.16  # the kicking team's striker stands 0.10 m behind the ball
# where the wall is aimed; heading there from the kickoff spots the two robots stand across the
# ball's line near x = -0.25, 0.025 m apart, 14 steps after the whistle, as the ball arrives
WALL_X_M = -0.22
# robot centres either side of the ball's line: a 0.003 m gap between the two robots, well
# under the ball's 0.043 m diameter
WALL_Y_M = ROBOT_HALF_M + 0.0015
SET_STEPS = 12  # after this the wall pushes back, placed or not
WINDOW_STEPS = 40  # the longest the wall stands (the team's `wall_window_steps`)
LOOK_STEPS = 3  # when the wall comes down if no opponent is heading for the ball
APPROACH_MPS = 0.3  # a striker going for the ball at full power: 0.45 m/s by then
QUIET_STEPS = 10  # when the wall comes down if the ball is not coming at it
UNPLAYED_VX_MPS = -0.2
CLEARED_X_M = 0.15  # the ball back this far into the other half: the kickoff is over
# who kicks off, by `kickoff_kicker`
NOBODY, US, THEM = 0, 1, 2


@jit
def kickoff_kicker(robots, ball) -> int:
    """US or THEM when the state is a kickoff placement (the ball at rest on the centre spot,
    one team's striker next to it, none of the other's), else NOBODY. Rows in the team's
    frame: own robots first."""
    if hypot(ball[0], ball[1]) > CENTRE_M or hypot(ball[2], ball[3]) > STILL_MPS:
        return NOBODY
    ours = theirs = False
    for i in range(len(robots)):
        if hypot(robots[i, 0] - ball[0], robots[i, 1] - ball[1]) < KICKER_M:
            if i < 3:
                ours = True
            else:
                theirs = True
    if ours == theirs:
        return NOBODY
    return US if ours else THEM


@jit
def approach_mps(robot, ball) -> float:
    """How fast `robot` is closing on the ball."""
    dx, dy = ball[0] - robot[0], ball[1] - robot[1]
    dist = hypot(dx, dy)
    if dist < 1e-9:
        return 0.0
    return (robot[3] * dx + robot[4] * dy) / dist


@jit
def wall_over(robots, ball, steps: int, whistle: int, window_steps: int) -> bool:
    if steps >= window_steps or ball[0] > CLEARED_X_M:
        return True
    # looks at the kickoff a moment after the whistle: a striker that does not go for the
    # ball, or a ball not kicked at the wall, needs no wall (but later a ball held up by
    # the wall is no reason to take it down)
    if whistle == LOOK_STEPS:  # all() over a generator does not compile
        for i in range(3, 6):  # noqa: SIM110
            if approach_mps(robots[i], ball) > APPROACH_MPS:
                return False
        return True
    return whistle == QUIET_STEPS and ball[2] > UNPLAYED_VX_MPS


@jit
def wall_update(robots, ball, steps: int, whistle: int, placed: bool, window_steps: int):
    """Once per step before `wall_plan`: puts the wall up at the other team's kickoff and
    takes it down when the kickoff is over. The wall's (steps, whistle, placed) after it."""
    kicker = kickoff_kicker(robots, ball)
    if kicker != NOBODY and not placed:  # a new placement
        steps = 0 if kicker == THEM else -1
        whistle = 0
    elif steps >= 0:
        # the clock runs from when the ball leaves the spot, whenever the striker moves
        steps = 0 if kicker == THEM else steps + 1
        whistle += 1
        if wall_over(robots, ball, steps, whistle, window_steps):
            steps = -1
    return steps, whistle, kicker != NOBODY


@jit
def wall_plan(index: int, robot, steps: int) -> Wheels:
    """Robot 1 walls off the left of the ball's line, robot 2 the right."""
    ty = WALL_Y_M if index == 1 else -WALL_Y_M
    placed = abs(robot[1] - ty) < 0.015 and abs(robot[0] - WALL_X_M) < 0.03
    if placed or steps > SET_STEPS:
        # push back along the own line (forwards or backwards, whichever way it faces)
        return control.push_toward(robot, robot[0] + 0.5, ty)
    return control.go_to_pose(robot, WALL_X_M, ty, 0.0)
