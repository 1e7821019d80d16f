"""The three role behaviours: goalkeeper, defender and attacker, plus the ball-pushing skill
they share. Each takes a robot row (x, y, theta, vx, vy, omega) and the ball (x, y, vx, vy)
in the team's frame and returns (left, right) wheel commands; compiled plain floats (`jit`).
"""

from __future__ import annotations

import math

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
    hypot,
    intercept_point,
    pmax,
    pmin,
    to_local,
    unit,
)
from arena.jit import jit

BEHIND_M = 0.10  # where the robot lines up behind the ball before a push
CLEARANCE_M = 0.10  # how wide of the ball a robot passes when going round it
WALL_BALL_Y_M = 0.55  # a ball this far off the centre line is against a side wall
# in the own third, where a waiting ball draws opponents to goal (the team's
# `wall_push_max_x_m`)
WALL_PUSH_MAX_X_M = -0.35
KEEPER_X_M = -0.70
KEEPER_MAX_Y_M = GOAL_HALF_WIDTH_M - 0.025
AIM_YS_M = (-0.12, 0.0, 0.12)  # candidate aim points across the opponent's goal mouth
SWITCH_MARGIN_M = 0.12  # how much better placed the defender must be to take over the attack


@jit
def _segment_distance(px: float, py: float, ax: float, ay: float, bx: float, by: float):
    """Distance from point p to the segment a-b."""
    dx, dy = bx - ax, by - ay
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 < 1e-12 else clamp(((px - ax) * dx + (py - ay) * dy) / length2, 0.0, 1.0)
    return hypot(px - ax - t * dx, py - ay - t * dy)


@jit
def line_up_cost(robot, ball, tx: float, ty: float) -> float:
    """Roughly how far a robot is from pushing the ball toward (tx, ty): the distance to the
    point behind the ball, plus a detour when it stands on the wrong side."""
    ux, uy = unit(tx - ball[0], ty - ball[1])
    s, _ = to_local(robot[0], robot[1], ball[0], ball[1], ux, uy)
    bx, by = from_local(-BEHIND_M, 0.0, ball[0], ball[1], ux, uy)
    detour = 0.0 if s < -0.03 else 0.15 + 0.5 * s
    return hypot(bx - robot[0], by - robot[1]) + detour


@jit
def in_goal_area(x: float, y: float, margin: float = 0.03) -> bool:
    return (
        x < -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + margin and abs(y) < GOAL_AREA_HALF_WIDTH_M + margin
    )


@jit
def field_waypoint(x: float, y: float) -> tuple[float, float]:
    """A field player's waypoint: on the field and out of the own goal area (the keeper's)."""
    x, y = clamp_to_field(x, y)
    if in_goal_area(x, y, 0.06):
        x = -HALF_LENGTH_M + GOAL_AREA_DEPTH_M + 0.06
    return x, y


@jit
def keeper_waypoint(x: float, y: float) -> tuple[float, float]:
    """The keeper's waypoint: on the field, or inside its own goal to get behind the ball."""
    if x < -HALF_LENGTH_M + 0.06 and abs(y) < GOAL_HALF_WIDTH_M - 0.045:
        return pmax(x, -HALF_LENGTH_M - 0.04), y
    return clamp_to_field(x, y)


@jit
def place(keeper: bool, x: float, y: float) -> tuple[float, float]:
    """The keeper's waypoint or a field player's."""
    return keeper_waypoint(x, y) if keeper else field_waypoint(x, y)


@jit
def along_wall(
    bx: float, by: float, ux: float, uy: float, keeper: bool, wall_push_max_x_m: float
) -> tuple[float, float]:
    """The direction to push a ball at (bx, by) that is wanted along (ux, uy).

    A ball against a side wall may have its spot behind it (against the push) out of reach
    beyond the wall: a robot sent there stops at the nearest reachable spot, is never lined up,
    and waits beside the ball until the free-ball rule restarts play, while the other team's
    robots gather at the own goal. So in the own third, push from that reachable spot
    instead, if that still sends the ball forward: it then slides along the wall. (Further up
    the field waiting costs less than pushing the ball along the wall into a corner.)
    """
    if bx > wall_push_max_x_m or abs(by) < WALL_BALL_Y_M:
        return ux, uy
    ix, iy = from_local(-BEHIND_M, 0.0, bx, by, ux, uy)
    cx, cy = place(keeper, ix, iy)
    if hypot(cx - ix, cy - iy) < 0.01:
        return ux, uy
    vx, vy = unit(bx - cx, by - cy)
    if vx > 0.3 and vx * ux + vy * uy > 0.5:
        return vx, vy
    return ux, uy


@jit
def push_ball(robot, ball, tx: float, ty: float, keeper: bool, wall_push_max_x_m: float) -> Wheels:
    """Get behind the ball on the line from (tx, ty) through it, then push it toward (tx, ty).

    From the wrong side the robot goes round the ball (on its own side of the line), so that
    it never pushes the ball back the way it came. A field player's waypoints stay out of the
    own goal area; the keeper's may go into its goal.
    """
    rx, ry = robot[0], robot[1]
    bx, by = intercept_point(ball, rx, ry)
    ux, uy = unit(tx - bx, ty - by)
    ux, uy = along_wall(bx, by, ux, uy, keeper, wall_push_max_x_m)
    s, p = to_local(rx, ry, bx, by, ux, uy)
    if -0.2 < s < -0.03 and abs(p) < 0.3 * -s + 0.012:  # lined up: drive through the ball
        ax, ay = from_local(0.15, 0.0, bx, by, ux, uy)
        return control.push_toward(robot, ax, ay)
    lx, ly = from_local(-BEHIND_M, 0.0, bx, by, ux, uy)
    wx, wy = place(keeper, lx, ly)
    heading = math.atan2(uy, ux)
    if s < -0.04 and _segment_distance(bx, by, rx, ry, wx, wy) > 0.07:
        return control.go_to_pose(robot, wx, wy, heading)
    # beside or ahead of the ball: go round it on the robot's own side
    side = 1.0 if p >= 0.0 else -1.0
    wx, wy = from_local(-BEHIND_M, side * CLEARANCE_M, bx, by, ux, uy)
    if _segment_distance(bx, by, rx, ry, wx, wy) < 0.08:  # the way there clips the ball
        wx, wy = from_local(pmax(s, -0.02), side * (CLEARANCE_M + 0.04), bx, by, ux, uy)
    wx, wy = place(keeper, wx, wy)
    return control.go_to_point(robot, wx, wy, 1.0, 0.04)


@jit
def choose_aim(ball, robots, previous: float) -> float:
    """The y across the opponent goal mouth whose shooting lane is clearest of the opponents
    (rows 3 to 5 of `robots`); the previous choice gets a small bonus so the aim does not
    dither."""
    bx, by = ball[0], ball[1]
    best_y, best_score = previous, -1.0
    for y in AIM_YS_M:
        dx, dy = HALF_LENGTH_M - bx, y - by
        length2 = dx * dx + dy * dy
        gap = math.inf
        for i in range(3, 6):  # each opponent's `_segment_distance` to the lane, written out
            ex, ey = robots[i, 0] - bx, robots[i, 1] - by
            if length2 < 1e-12:
                t = 0.0
            else:  # clamp(..., 0.0, 1.0)
                t = (ex * dx + ey * dy) / length2
                t = 0.0 if t < 0.0 else 1.0 if t > 1.0 else t
            d = hypot(ex - t * dx, ey - t * dy)
            if i == 3 or d < gap:  # min(): the first, unless a later one is smaller
                gap = d
        score = pmin(gap, 0.15) + (0.02 if y == previous else 0.0) - 0.05 * abs(y)
        if score > best_score:
            best_y, best_score = y, score
    return best_y


@jit
def attacker(robot, ball, aim_y: float, wall_push_max_x_m: float) -> Wheels:
    """Push the ball toward the aim point in the opponent's goal; while the keeper has the ball
    in its area, wait outside it on the side the keeper clears to."""
    if in_goal_area(ball[0], ball[1], 0.05):
        side = 1.0 if ball[1] >= 0.0 else -1.0
        return control.go_to_point(robot, -0.40, side * 0.35, 1.0, 0.08)
    return push_ball(robot, ball, HALF_LENGTH_M + 0.05, aim_y, False, wall_push_max_x_m)


@jit
def defender(robot, ball, intercept: bool, wall_push_max_x_m: float) -> Wheels:
    """Between the ball and the own goal; when told to intercept, clear the ball forward."""
    if intercept:
        ty = clamp(ball[1], -0.3, 0.3)
        return push_ball(robot, ball, HALF_LENGTH_M, ty, False, wall_push_max_x_m)
    gx, gy = -HALF_LENGTH_M, 0.0
    ux, uy = unit(ball[0] - gx, ball[1] - gy)
    dist = hypot(ball[0] - gx, ball[1] - gy)
    d = pmin(0.35, 0.6 * dist)
    px, py = gx + ux * d, gy + uy * d
    px = clamp(px, -0.55, pmax(-0.55, ball[0] - 0.15))
    px, py = clamp_to_field(px, py)
    if hypot(px - robot[0], py - robot[1]) < 0.03:
        return control.turn_to(robot, math.atan2(ball[1] - robot[1], ball[0] - robot[0]))
    return control.go_to_point(robot, px, py, 1.0, 0.08)


@jit
def keeper_target_y(ball) -> float:
    """Where on the goal line the keeper stands: where the ball's predicted path meets the
    keeper's front face, else the ball's y, kept within the goal mouth."""
    y = crossing_y(ball, KEEPER_X_M + ROBOT_HALF_M)
    if y != y or abs(y) > GOAL_HALF_WIDTH_M + 0.15:  # NaN: no crossing
        y = ball[1]
    return clamp(y, -KEEPER_MAX_Y_M, KEEPER_MAX_Y_M)


@jit
def goalkeeper(robot, ball, wall_push_max_x_m: float) -> Wheels:
    """Guard the goal line; clear the ball out of the goal area toward the side and forward,
    going into the goal to get behind a ball that has slipped past the keeper's line."""
    rx, ry = robot[0], robot[1]
    bx, by = ball[0], ball[1]
    dx, dy = bx - rx, by - ry
    if dx > 0.02 and hypot(dx, dy) < 0.075 and abs(dy) > 0.015:
        return control.spin(-dy)  # the touching face sweeps the ball toward +x
    slow = hypot(ball[2], ball[3]) < 0.25 or ball[2] > 0.0
    behind_line = bx < KEEPER_X_M + 0.02 and abs(by) < GOAL_HALF_WIDTH_M + 0.03
    if behind_line or (dx > -0.01 and in_goal_area(bx, by) and slow):
        side = 1.0 if by >= 0.0 else -1.0
        return push_ball(robot, ball, -0.3, side * 0.6, True, wall_push_max_x_m)
    ty = keeper_target_y(ball)
    if abs(ty - ry) < 0.02 and abs(rx - KEEPER_X_M) < 0.03:
        return control.turn_to(robot, math.pi / 2)
    return control.go_to_point(robot, KEEPER_X_M, ty, 1.0, 0.05)
