"""The three role behaviours: goalkeeper, defender and attacker, plus the ball-pushing skill
they share. Each takes plain-float rows (robot: x, y, theta, vx, vy, omega; ball: x, y, vx, vy)
in the team's frame and returns (left, right) wheel commands."""

from __future__ import annotations

import math
from collections.abc import Callable

from agents.scripted import control
from agents.scripted.control import Wheels
from agents.scripted.geometry import (
    GOAL_AREA_DEPTH_M,
    GOAL_AREA_HALF_WIDTH_M,
    GOAL_HALF_WIDTH_M,
    HALF_LENGTH_M,
    ROBOT_HALF_M,
    clamp,
    clamp_to_field,
    crossing_y,
    from_local,
    intercept_point,
    to_local,
    unit,
)

BEHIND_M = 0.10  # where the robot lines up behind the ball before a push
CLEARANCE_M = 0.10  # how wide of the ball a robot passes when going round it
WALL_BALL_Y_M = 0.55  # a ball this far off the centre line is against a side wall
WALL_PUSH_MAX_X_M = -0.35  # in the own third, where a waiting ball draws opponents to goal
KEEPER_X_M = -0.70
KEEPER_MAX_Y_M = GOAL_HALF_WIDTH_M - 0.025
AIM_YS_M = (-0.12, 0.0, 0.12)  # candidate aim points across the opponent's goal mouth
SWITCH_MARGIN_M = 0.12  # how much better placed the defender must be to take over the attack


def _segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float):
    """Distance from point p to the segment a-b."""
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 < 1e-12 else clamp(((px - ax) * dx + (py - ay) * dy) / length2, 0.0, 1.0)
    return math.hypot(px - ax - t * dx, py - ay - t * dy)


def line_up_cost(robot: list[float], ball: list[float], tx: float, ty: float) -> float:
    """Roughly how far a robot is from pushing the ball toward (tx, ty): the distance to the
    point behind the ball, plus a detour when it stands on the wrong side."""
    ux, uy = unit(tx - ball[0], ty - ball[1])
    s, _ = to_local(robot[0], robot[1], ball[0], ball[1], ux, uy)
    bx, by = from_local(-BEHIND_M, 0.0, ball[0], ball[1], ux, uy)
    detour = 0.0 if s < -0.03 else 0.15 + 0.5 * s
    return math.hypot(bx - robot[0], by - robot[1]) + detour


def field_waypoint(x: float, y: float) -> tuple[float, float]:
    """A field player's waypoint: on the field and out of the own goal area (the keeper's)."""
    x, y = clamp_to_field(x, y)
    if in_goal_area([x, y], margin=0.06):
        x = -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + 0.06
    return x, y


def keeper_waypoint(x: float, y: float) -> tuple[float, float]:
    """The keeper's waypoint: on the field, or inside its own goal to get behind the ball."""
    if x < -HALF_LENGTH_M + 0.06 and abs(y) < GOAL_HALF_WIDTH_M - 0.045:
        return max(x, -HALF_LENGTH_M - 0.04), y
    return clamp_to_field(x, y)


def along_wall(
    bx: float, by: float, ux: float, uy: float, place: Callable[[float, float], tuple]
) -> tuple[float, float]:
    """The direction to push a ball at (bx, by) that is wanted along (ux, uy).

    A ball against a side wall may have its spot behind it (against the push) out of reach
    beyond the wall: a robot sent there stops at the nearest reachable spot, is never lined up,
    and waits beside the ball until the free-ball rule restarts play, while the other team's
    robots gather at the own goal. So in the own third, push from that reachable spot
    instead, if that still sends the ball forward: it then slides along the wall. (Further up
    the field waiting costs less than pushing the ball along the wall into a corner.)
    """
    if bx > WALL_PUSH_MAX_X_M or abs(by) < WALL_BALL_Y_M:
        return ux, uy
    ideal = from_local(-BEHIND_M, 0.0, bx, by, ux, uy)
    cx, cy = place(*ideal)
    if math.hypot(cx - ideal[0], cy - ideal[1]) < 0.01:
        return ux, uy
    vx, vy = unit(bx - cx, by - cy)
    if vx > 0.3 and vx * ux + vy * uy > 0.5:
        return vx, vy
    return ux, uy


def push_ball(
    robot: list[float], ball: list[float], tx: float, ty: float, *, keeper: bool = False
) -> Wheels:
    """Get behind the ball on the line from (tx, ty) through it, then push it toward (tx, ty).

    From the wrong side the robot goes round the ball (on its own side of the line), so that
    it never pushes the ball back the way it came. A field player's waypoints stay out of the
    own goal area; the keeper's may go into its goal.
    """
    place = keeper_waypoint if keeper else field_waypoint
    rx, ry = robot[0], robot[1]
    bx, by = intercept_point(ball, rx, ry)
    ux, uy = unit(tx - bx, ty - by)
    ux, uy = along_wall(bx, by, ux, uy, place)
    s, p = to_local(rx, ry, bx, by, ux, uy)
    if -0.2 < s < -0.03 and abs(p) < 0.3 * -s + 0.012:  # lined up: drive through the ball
        ax, ay = from_local(0.15, 0.0, bx, by, ux, uy)
        return control.push_toward(robot, ax, ay)
    wx, wy = place(*from_local(-BEHIND_M, 0.0, bx, by, ux, uy))
    heading = math.atan2(uy, ux)
    if s < -0.04 and _segment_distance(bx, by, rx, ry, wx, wy) > 0.07:
        return control.go_to_pose(robot, wx, wy, heading)
    # beside or ahead of the ball: go round it on the robot's own side
    side = 1.0 if p >= 0.0 else -1.0
    wx, wy = from_local(-BEHIND_M, side * CLEARANCE_M, bx, by, ux, uy)
    if _segment_distance(bx, by, rx, ry, wx, wy) < 0.08:  # the way there clips the ball
        wx, wy = from_local(max(s, -0.02), side * (CLEARANCE_M + 0.04), bx, by, ux, uy)
    wx, wy = place(wx, wy)
    return control.go_to_point(robot, wx, wy, slow_radius_m=0.04)


def choose_aim(ball: list[float], opponents: list[list[float]], previous: float) -> float:
    """The y across the opponent goal mouth whose shooting lane is clearest of opponents
    (the previous choice gets a small bonus so the aim does not dither)."""
    bx, by = ball[0], ball[1]
    # each opponent's `_segment_distance` to each lane from the ball, written out: the
    # opponent's offset from the ball and the lane's terms are worked out once
    offsets = [(o[0] - bx, o[1] - by) for o in opponents]
    best_y, best_score = previous, -1.0
    for y in AIM_YS_M:
        dx, dy = HALF_LENGTH_M - bx, y - by
        length2 = dx * dx + dy * dy
        gap = None
        for ex, ey in offsets:
            if length2 < 1e-12:
                t = 0.0
            else:  # clamp(..., 0.0, 1.0)
                t = (ex * dx + ey * dy) / length2
                t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            d = math.hypot(ex - t * dx, ey - t * dy)
            if gap is None or d < gap:  # min(): the first, unless a later one is smaller
                gap = d
        score = min(gap, 0.15) + (0.02 if y == previous else 0.0) - 0.05 * abs(y)
        if score > best_score:
            best_y, best_score = y, score
    return best_y


def attacker(robot: list[float], ball: list[float], aim_y: float) -> Wheels:
    """Push the ball toward the aim point in the opponent's goal; while the keeper has the ball
    in its area, wait outside it on the side the keeper clears to."""
    if in_goal_area(ball, margin=0.05):
        side = 1.0 if ball[1] >= 0.0 else -1.0
        return control.go_to_point(robot, -0.40, side * 0.35, slow_radius_m=0.08)
    return push_ball(robot, ball, HALF_LENGTH_M + 0.05, aim_y)


def defender(robot: list[float], ball: list[float], intercept: bool) -> Wheels:
    """Between the ball and the own goal; when told to intercept, clear the ball forward."""
    if intercept:
        return push_ball(robot, ball, HALF_LENGTH_M, clamp(ball[1], -0.3, 0.3))
    gx, gy = -HALF_LENGTH_M, 0.0
    ux, uy = unit(ball[0] - gx, ball[1] - gy)
    dist = math.hypot(ball[0] - gx, ball[1] - gy)
    d = min(0.35, 0.6 * dist)
    px, py = gx + ux * d, gy + uy * d
    px = clamp(px, -0.55, max(-0.55, ball[0] - 0.15))
    px, py = clamp_to_field(px, py)
    if math.hypot(px - robot[0], py - robot[1]) < 0.03:
        return control.turn_to(robot, math.atan2(ball[1] - robot[1], ball[0] - robot[0]))
    return control.go_to_point(robot, px, py, slow_radius_m=0.08)


def in_goal_area(ball: list[float], margin: float = 0.03) -> bool:
    return (
        ball[0] < -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + margin
        and abs(ball[1]) < GOAL_AREA_HALF_WIDTH_M + margin
    )


def keeper_target_y(ball: list[float]) -> float:
    """Where on the goal line the keeper stands: where the ball's predicted path meets the
    keeper's front face, else the ball's y, kept within the goal mouth."""
    y = crossing_y(ball, KEEPER_X_M + ROBOT_HALF_M)
    if y is None or abs(y) > GOAL_HALF_WIDTH_M + 0.15:
        y = ball[1]
    return clamp(y, -KEEPER_MAX_Y_M, KEEPER_MAX_Y_M)


def goalkeeper(robot: list[float], ball: list[float]) -> Wheels:
    """Guard the goal line; clear the ball out of the goal area toward the side and forward,
    going into the goal to get behind a ball that has slipped past the keeper's line."""
    rx, ry = robot[0], robot[1]
    bx, by = ball[0], ball[1]
    dx, dy = bx - rx, by - ry
    if dx > 0.02 and math.hypot(dx, dy) < 0.075 and abs(dy) > 0.015:
        return control.spin(-dy)  # the touching face sweeps the ball toward +x
    slow = math.hypot(ball[2], ball[3]) < 0.25 or ball[2] > 0.0
    behind_line = bx < KEEPER_X_M + 0.02 and abs(by) < GOAL_HALF_WIDTH_M + 0.03
    if behind_line or (dx > -0.01 and in_goal_area(ball) and slow):
        side = 1.0 if by >= 0.0 else -1.0
        return push_ball(robot, ball, -0.3, side * 0.6, keeper=True)
    ty = keeper_target_y(ball)
    if abs(ty - ry) < 0.02 and abs(rx - KEEPER_X_M) < 0.03:
        return control.turn_to(robot, math.pi / 2)
    return control.go_to_point(robot, KEEPER_X_M, ty, slow_radius_m=0.05)
