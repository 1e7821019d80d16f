"""Low-level control of one differential-drive robot: wheel commands from a wanted forward
speed and turn rate, go-to-point and go-to-pose controllers (driving backwards when that is
quicker, since the robot is symmetric), and a detector that gets a stuck robot free.

Wheel commands are [left, right] fractions of top speed in the team's frame. A turn command w
makes the wheels (v - w, v + w): the robot spins at about 29.7 w rad/s.
"""

from __future__ import annotations

import functools
import math
import operator
from collections import deque
from collections.abc import Iterable

from agents.scripted.geometry import DT_S, MAX_SPEED_MPS, wrap

Wheels = tuple[float, float]

TURN_GAIN = 0.55  # turn command per radian of heading error
TURN_DAMPING = 0.006  # turn command per rad/s of measured spin
ARRIVED_M = 0.015
BRAKE_MPS2 = 4.0  # planned deceleration when arriving (the drive manages 7.6 m/s^2)
# StuckGuard's defaults (the scripted team's guards, and `batch`'s)
GUARD_WINDOW = 20
GUARD_ESCAPE_STEPS = 12
GUARD_MIN_MOVE_M = 0.025
GUARD_MIN_SHARE = 0.15


def wheels(v: float, w: float) -> Wheels:
    """(left, right) for forward speed v and turn w, giving up speed (not turn) to stay in
    [-1, 1]."""
    w = max(-1.0, min(1.0, w))
    room = 1.0 - abs(w)
    v = max(-room, min(room, v))
    return v - w, v + w


def turn_command(robot: list[float], err: float) -> float:
    """A damped turn command that removes a heading error of `err` radians."""
    return TURN_GAIN * err - TURN_DAMPING * robot[5]


def turn_to(robot: list[float], heading: float, *, symmetric: bool = True) -> Wheels:
    """Turn in place to `heading` (either end of the robot when `symmetric`)."""
    err = wrap(heading - robot[2])
    if symmetric and abs(err) > math.pi / 2:
        err = wrap(err + math.pi)
    return wheels(0.0, turn_command(robot, err))


def go_to_point(
    robot: list[float],
    tx: float,
    ty: float,
    *,
    speed: float = 1.0,
    slow_radius_m: float = 0.12,
    reverse: bool = True,
) -> Wheels:
    """Drive toward (tx, ty), slowing within `slow_radius_m`; drives backwards when the point
    is behind the robot (and `reverse`)."""
    dx, dy = tx - robot[0], ty - robot[1]
    dist = math.hypot(dx, dy)
    if dist < ARRIVED_M:
        return 0.0, 0.0
    err = wrap(math.atan2(dy, dx) - robot[2])
    direction = 1.0
    if reverse and abs(err) > math.pi / 2:
        direction, err = -1.0, wrap(err + math.pi)
    align = max(0.0, math.cos(err))
    # slow down in time to stop at the point: v^2 = 2 a d, and linearly within slow_radius_m
    braking = math.sqrt(2.0 * BRAKE_MPS2 * dist) / MAX_SPEED_MPS
    v = direction * min(speed, braking, dist / slow_radius_m) * align * align
    return wheels(v, turn_command(robot, err))


def go_to_pose(
    robot: list[float],
    tx: float,
    ty: float,
    heading: float,
    *,
    speed: float = 1.0,
    lead: float = 0.5,
    max_lead_m: float = 0.2,
) -> Wheels:
    """Arrive at (tx, ty) moving along `heading` (either way round: the robot is symmetric).

    A carrot on the line through the target, behind it by a share `lead` of the distance, pulls
    the robot onto that line before it reaches the target; on arrival it turns to the heading.
    """
    dist = math.hypot(tx - robot[0], ty - robot[1])
    if dist < ARRIVED_M:
        return turn_to(robot, heading)
    hx, hy = math.cos(heading), math.sin(heading)
    back = min(lead * dist, max_lead_m)
    cx, cy = tx - hx * back, ty - hy * back
    # the carrot only helps while the robot is still behind it along the heading
    if (robot[0] - cx) * hx + (robot[1] - cy) * hy > 0.0:
        cx, cy = tx, ty
    return go_to_point(robot, cx, cy, speed=speed)


def push_toward(robot: list[float], tx: float, ty: float, speed: float = 1.0) -> Wheels:
    """Full speed through (tx, ty), no slowing down (to push the ball)."""
    return go_to_point(robot, tx, ty, speed=speed, slow_radius_m=1e-3)


def left_sum(values: Iterable[float]) -> float:
    """The sum added up left to right, as CPython 3.11's `sum` does (3.12's compensates the
    rounding): the same on every version, and the same as `batch`'s running of the guards."""
    return functools.reduce(operator.add, values, 0.0)  # ((0.0 + v0) + v1) + ...


def spin(direction: float) -> Wheels:
    """Spin in place: counter-clockwise for direction > 0."""
    d = 1.0 if direction > 0 else -1.0
    return -d, d


class StuckGuard:
    """Notices a robot that is told to move but makes (almost) no progress, against a wall or
    another robot, for `window` steps, then backs it off with a turn for `escape_steps` steps.

    No progress: it moved less than `min_move_m`, or less than `min_share` of the way its
    mean forward command would have taken it.
    """

    def __init__(
        self,
        window: int = GUARD_WINDOW,
        escape_steps: int = GUARD_ESCAPE_STEPS,
        min_move_m: float = GUARD_MIN_MOVE_M,
        min_share: float = GUARD_MIN_SHARE,
    ):
        self.window = window
        self.escape_steps = escape_steps
        self.min_move_m = min_move_m
        self.min_share = min_share
        self.reset()

    def reset(self) -> None:
        self._poses: deque[tuple[float, float, float]] = deque(maxlen=self.window)
        self._efforts: deque[float] = deque(maxlen=self.window)
        self._escape_left = 0
        self._escape: Wheels = (0.0, 0.0)

    @property
    def escaping(self) -> bool:
        return self._escape_left > 0

    def filter(self, robot: list[float], command: Wheels, *, enabled: bool = True) -> Wheels:
        """`command`, or an escape manoeuvre when the robot has been stuck (unless not
        `enabled`, which also ends an escape under way)."""
        if not enabled:
            self._escape_left = 0
            self._poses.clear()
            self._efforts.clear()
            return command
        if self._escape_left > 0:
            self._escape_left -= 1
            return self._escape
        self._poses.append((robot[0], robot[1], robot[2]))
        self._efforts.append(0.5 * (command[0] + command[1]))
        if len(self._poses) < self.window:
            return command
        effort = left_sum(self._efforts) / self.window
        x0, y0, th0 = self._poses[0]
        moved = math.hypot(robot[0] - x0, robot[1] - y0)
        expected = abs(effort) * MAX_SPEED_MPS * self.window * DT_S
        if abs(effort) < 0.25 or moved > max(self.min_move_m, self.min_share * expected):
            return command
        # back away from where it was pushing, turning to get round the obstacle
        back = -math.copysign(0.8, effort)
        self._escape = wheels(back, 0.35 if wrap(robot[2] - th0) >= 0 else -0.35)
        self._escape_left = self.escape_steps
        self._poses.clear()
        self._efforts.clear()
        return self._escape
