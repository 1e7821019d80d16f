"""Low-level control of one differential-drive robot: wheel commands from a wanted forward
speed and turn rate, go-to-point and go-to-pose controllers (driving backwards when that is
quicker, since the robot is symmetric), and a detector that gets a stuck robot free.

Wheel commands are [left, right] fractions of top speed in the team's frame. A turn command w
makes the wheels (v - w, v + w): the robot spins at about 29.7 w rad/s. Compiled plain floats
(`jit`); a robot is a (6,) row [x, y, theta, vx, vy, omega].
"""

from __future__ import annotations

import math

import numpy as np

from agents.scripted.geometry import DT_S, MAX_SPEED_MPS, hypot, pmax, pmin, wrap
from arena.jit import jit

Wheels = tuple[float, float]

TURN_GAIN = 0.55  # turn command per radian of heading error
TURN_DAMPING = 0.006  # turn command per rad/s of measured spin
ARRIVED_M = 0.015
BRAKE_MPS2 = 4.0  # planned deceleration when arriving (the drive manages 7.6 m/s^2)
HALF_PI = math.pi / 2
# StuckGuard's defaults (the scripted team's guards)
GUARD_WINDOW = 20
GUARD_ESCAPE_STEPS = 12
GUARD_MIN_MOVE_M = 0.025
GUARD_MIN_SHARE = 0.15
# a guard's counters, `GuardMemory.counts`
COUNT, HEAD, ESCAPE_LEFT = 0, 1, 2


@jit
def wheels(v: float, w: float) -> Wheels:
    """(left, right) for forward speed v and turn w, giving up speed (not turn) to stay in
    [-1, 1]."""
    w = pmax(-1.0, pmin(1.0, w))
    room = 1.0 - abs(w)
    v = pmax(-room, pmin(room, v))
    return v - w, v + w


@jit
def turn_command(robot, err: float) -> float:
    """A damped turn command that removes a heading error of `err` radians."""
    return TURN_GAIN * err - TURN_DAMPING * robot[5]


@jit
def turn_to(robot, heading: float, symmetric: bool = True) -> Wheels:
    """Turn in place to `heading` (either end of the robot when `symmetric`)."""
    err = wrap(heading - robot[2])
    if symmetric and abs(err) > HALF_PI:
        err = wrap(err + math.pi)
    return wheels(0.0, turn_command(robot, err))


@jit
def go_to_point(
    robot,
    tx: float,
    ty: float,
    speed: float = 1.0,
    slow_radius_m: float = 0.12,
    reverse: bool = True,
) -> Wheels:
    """Drive toward (tx, ty), slowing within `slow_radius_m`; drives backwards when the point
    is behind the robot (and `reverse`)."""
    dx, dy = tx - robot[0], ty - robot[1]
    dist = hypot(dx, dy)
    if dist < ARRIVED_M:
        return 0.0, 0.0
    err = wrap(math.atan2(dy, dx) - robot[2])
    direction = 1.0
    if reverse and abs(err) > HALF_PI:
        direction, err = -1.0, wrap(err + math.pi)
    align = pmax(0.0, math.cos(err))
    # slow down in time to stop at the point: v^2 = 2 a d, and linearly within slow_radius_m
    braking = math.sqrt(2.0 * BRAKE_MPS2 * dist) / MAX_SPEED_MPS
    v = direction * pmin(pmin(speed, braking), dist / slow_radius_m) * align * align
    return wheels(v, turn_command(robot, err))


@jit
def go_to_pose(
    robot,
    tx: float,
    ty: float,
    heading: float,
    speed: float = 1.0,
    lead: float = 0.5,
    max_lead_m: float = 0.2,
) -> Wheels:
    """Arrive at (tx, ty) moving along `heading` (either way round: the robot is symmetric).

    A carrot on the line through the target, behind it by a share `lead` of the distance, pulls
    the robot onto that line before it reaches the target; on arrival it turns to the heading.
    """
    dist = hypot(tx - robot[0], ty - robot[1])
    if dist < ARRIVED_M:
        return turn_to(robot, heading)
    hx, hy = math.cos(heading), math.sin(heading)
    back = pmin(lead * dist, max_lead_m)
    cx, cy = tx - hx * back, ty - hy * back
    # the carrot only helps while the robot is still behind it along the heading
    if (robot[0] - cx) * hx + (robot[1] - cy) * hy > 0.0:
        cx, cy = tx, ty
    return go_to_point(robot, cx, cy, speed)


@jit
def push_toward(robot, tx: float, ty: float, speed: float = 1.0) -> Wheels:
    """Full speed through (tx, ty), no slowing down (to push the ball)."""
    return go_to_point(robot, tx, ty, speed, 1e-3)


@jit
def spin(direction: float) -> Wheels:
    """Spin in place: counter-clockwise for direction > 0."""
    d = 1.0 if direction > 0 else -1.0
    return -d, d


@jit
def bounded(value: float) -> float:
    """`value` in [-1, 1], NaN as 0: np.clip(np.nan_to_num(float32)), as the team's actions
    always were (clamping before the float32 rounding gives the same floats, since that
    rounding is monotonic and keeps 1.0)."""
    if value != value:
        return 0.0
    return -1.0 if value < -1.0 else 1.0 if value > 1.0 else value


@jit
def guard_filter(
    robot,
    left: float,
    right: float,
    enabled: bool,
    poses,
    efforts,
    counts,
    escape,
    escape_steps: int,
    min_move_m: float,
    min_share: float,
) -> Wheels:
    """One stuck guard's step (`StuckGuard.filter`) on its memory: the (window, 3) poses and
    (window,) efforts of a ring whose next slot is counts[HEAD] and whose last counts[COUNT]
    entries are held, the steps of escape left (counts[ESCAPE_LEFT]) and the (2,) escape."""
    if not enabled:
        counts[ESCAPE_LEFT] = 0
        counts[COUNT] = 0
        return left, right
    if counts[ESCAPE_LEFT] > 0:
        counts[ESCAPE_LEFT] -= 1
        return escape[0], escape[1]
    window = len(efforts)
    head = counts[HEAD]
    poses[head, 0], poses[head, 1], poses[head, 2] = robot[0], robot[1], robot[2]
    efforts[head] = 0.5 * (left + right)
    counts[HEAD] = (head + 1) % window
    counts[COUNT] = min(counts[COUNT] + 1, window)
    if counts[COUNT] < window:
        return left, right
    oldest = counts[HEAD]  # the ring is full: the next slot holds the oldest entry
    total = 0.0
    for k in range(window):  # left to right, as CPython 3.11's sum (3.12's compensates)
        total += efforts[(oldest + k) % window]
    effort = total / window
    x0, y0, th0 = poses[oldest, 0], poses[oldest, 1], poses[oldest, 2]
    moved = hypot(robot[0] - x0, robot[1] - y0)
    expected = abs(effort) * MAX_SPEED_MPS * window * DT_S
    if abs(effort) < 0.25 or moved > pmax(min_move_m, min_share * expected):
        return left, right
    # back away from where it was pushing, turning to get round the obstacle
    back = -math.copysign(0.8, effort)
    escape[0], escape[1] = wheels(back, 0.35 if wrap(robot[2] - th0) >= 0 else -0.35)
    counts[ESCAPE_LEFT] = escape_steps
    counts[COUNT] = 0
    return escape[0], escape[1]


class StuckGuard:
    """Notices a robot that is told to move but makes (almost) no progress, against a wall or
    another robot, for `window` steps, then backs it off with a turn for `escape_steps` steps.

    No progress: it moved less than `min_move_m`, or less than `min_share` of the way its
    mean forward command would have taken it. (The scripted team keeps its guards' memory in
    arrays and runs `guard_filter` on them; this holds one guard's, for a single robot.)
    """

    def __init__(
        self,
        window: int = GUARD_WINDOW,
        escape_steps: int = GUARD_ESCAPE_STEPS,
        min_move_m: float = GUARD_MIN_MOVE_M,
        min_share: float = GUARD_MIN_SHARE,
    ):
        if window < 1 or escape_steps < 0:
            raise ValueError("a stuck guard needs a window of at least 1 step")
        self.escape_steps = int(escape_steps)
        self.min_move_m = float(min_move_m)
        self.min_share = float(min_share)
        self._poses = np.zeros((window, 3))
        self._efforts = np.zeros(window)
        self._counts = np.zeros(3, dtype=np.int64)
        self._escape = np.zeros(2)

    def reset(self) -> None:
        self._counts[:] = 0

    @property
    def escaping(self) -> bool:
        return bool(self._counts[ESCAPE_LEFT] > 0)

    def filter(self, robot, command: Wheels, *, enabled: bool = True) -> Wheels:
        """`command`, or an escape manoeuvre when the robot has been stuck (unless not
        `enabled`, which also ends an escape under way)."""
        return guard_filter(
            np.asarray(robot, dtype=np.float64),
            float(command[0]),
            float(command[1]),
            bool(enabled),
            self._poses,
            self._efforts,
            self._counts,
            self._escape,
            self.escape_steps,
            self.min_move_m,
            self.min_share,
        )
